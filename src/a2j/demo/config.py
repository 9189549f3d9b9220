"""The demo's training configuration: the ``synth-hand`` preset and the demo's settings, as a ``TrainConfig``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from a2j.data.specs import get_spec
from a2j.demo.settings import DemoSettings
from a2j.training.config import LossConfig, TrainConfig
from a2j.training.loading import load_config, with_values
from a2j.training.run import cpu_precision

__all__ = ["demo_alpha", "demo_values", "demo_config"]


def demo_alpha(input_size: int, dataset: str = "nyu") -> float:
    """The in-plane loss factor α for a crop of ``input_size`` pixels: the paper's α = 0.5 per crop
    pixel at the dataset's own crop (176² for hands) scaled by the pixel's size, so that a millimetre
    of in-plane error weighs what it weighs in the paper against a millimetre of depth error.

    Kept at 0.5 per pixel, a 64² crop (3.4 mm pixels on NYU, against 1.25 mm at 176²) weighs the
    in-plane error 2.75x less per mm: measured at 5 demo epochs, 28.76 mm with 0.5 against 27.28 mm
    with 1.375; the in-plane error is most of the demo's (fingertips)."""
    return LossConfig().alpha * get_spec(dataset).input_size / input_size  # LossConfig: the paper's 0.5


def demo_values(s: DemoSettings, root: Path, run_dir: Path, precision: str) -> dict[str, Any]:
    """The demo's training configuration: the ``synth-hand`` preset with these dotted keys set
    (the one place that names training-config keys)."""
    if s.schedule not in ("cosine", "step"):
        raise ValueError(f"demo: schedule must be cosine or step, got {s.schedule!r}")
    decay = max(1, int(round(s.decay_at * s.epochs)))  # step: one decay late in the run
    return {
        "loss.alpha": demo_alpha(s.input_size),
        "data.root": root, "model.input_size": s.input_size, "data.batch_size": s.batch_size,
        # one loader process (it measured as fast as none); the draws are a function of (seed, epoch,
        # frame) whatever the workers, so the figure is reproducible
        "data.num_workers": 1, "data.cache_frames": True, "data.val_fraction": 0.1, "data.val_seed": s.seed,
        "model.backbone": s.backbone, "model.pretrained": s.pretrained, "model.head_channels": s.head_channels,
        "optim.lr": s.lr, "optim.epochs": s.epochs, "optim.decay_schedule": s.schedule,
        "optim.decay_every": decay, "optim.decay_factor": 0.1,
        "trainer.run_dir": run_dir, "trainer.accelerator": "cpu", "trainer.devices": 1, "trainer.seed": s.seed,
        "trainer.progress_bar": False, "trainer.log_every_n_steps": 10, "trainer.precision": precision,
        "trainer.tensorboard": False,
        # channels-last by precision, as measured: float32 steps 3-5 % faster on an AVX2 EPYC
        # (docs/benchmarks.md), bf16-mixed ones 15 % slower on a Zen 5 with native bf16 (issue 39). No
        # checkpoint inside an epoch: the demo always trains afresh, so it would never be resumed from
        "trainer.channels_last": precision == "32-true", "trainer.checkpoint_every_n_steps": 0,
        "model.presence": s.presence,
    }


def demo_config(s: DemoSettings, root: Path, run_dir: Path) -> TrainConfig:
    """The ``TrainConfig`` the demo trains with (``cpu_precision`` resolves ``precision="auto"``)."""
    return with_values(load_config("synth-hand"), demo_values(s, root, run_dir, cpu_precision(s.precision)))
