"""Training: configs and presets, the Lightning module and data module, ``a2j train``.

>>> from a2j.training import load_config, train
>>> config = load_config("nyu", ["data.root=/data/nyu", "trainer.devices=2"])
>>> result = train(config)                     # or train(config, resume=True)
>>> result.exported["best"]                    # runs/nyu/best.safetensors

Heavy modules (Lightning) are imported on first use of ``train`` / ``A2JModule`` /
``A2JDataModule``, so ``a2j.training.config`` and ``a2j.training.loading`` stay cheap to import.
"""

from __future__ import annotations

from a2j.training.config import TrainConfig
from a2j.training.loading import apply_overrides, load_config
from a2j.training.presets import PRESETS, preset_names

__all__ = [
    "TrainConfig", "load_config", "apply_overrides", "PRESETS", "preset_names",
    "train", "A2JModule", "A2JDataModule", "TrainResult",
]


def __getattr__(name: str):
    if name in ("train", "TrainResult"):
        from a2j.training import run

        return getattr(run, name)
    if name == "A2JModule":
        from a2j.training.module import A2JModule

        return A2JModule
    if name == "A2JDataModule":
        from a2j.training.datamodule import A2JDataModule

        return A2JDataModule
    raise AttributeError(f"module 'a2j.training' has no attribute {name!r}")
