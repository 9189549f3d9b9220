"""Training presets: the paper's recipe per dataset (spec §4), as plain nested dicts.

Each preset only lists what differs from the defaults of ``TrainConfig`` (which are the
paper's NYU recipe: ResNet-50, Adam 3.5e-4, weight decay 1e-4, ×0.1 step decay,
rotation ±180°, scale [0.5, 1.5) in-plane and depth, box jitter ±5 px, Gaussian depth
noise with probability 0.5). Input sizes come from the dataset
spec (176 hands, 288 bodies) unless a preset says otherwise.
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["PRESETS", "preset_dict", "preset_names"]


def _schedule(epochs: int, every: int, factor: float = 0.1) -> dict[str, Any]:
    return {"epochs": epochs, "decay_every": every, "decay_factor": factor}


PRESETS: dict[str, dict[str, Any]] = {
    # Paper: NYU 34 epochs, decay every 10; batch 64 as in the authors' NYU code.
    "nyu": {"data": {"dataset": "nyu"}, "optim": _schedule(34, 10)},
    # The authors' released NYU training code: their loss variant, decay 0.2, random erasing.
    "nyu-authors": {
        "data": {"dataset": "nyu"},
        "loss": {"variant": "authors"},
        "optim": _schedule(34, 10, 0.2),
        "augment": {"noise": False, "erase_prob": 0.5, "erase_area": [0.02, 0.4], "erase_min_aspect": 0.3},
    },
    "icvl": {"data": {"dataset": "icvl"}, "optim": _schedule(17, 7)},
    # MSRA is not in the paper; it has ICVL's sensor and frame count, so ICVL's schedule.
    "msra": {"data": {"dataset": "msra"}, "optim": _schedule(17, 7)},
    "hands2017": {"data": {"dataset": "hands2017"}, "optim": _schedule(17, 7)},
    "itop-side": {"data": {"dataset": "itop-side"}, "optim": _schedule(26, 10)},
    "itop-top": {"data": {"dataset": "itop-top"}, "optim": _schedule(26, 10)},
    "k2hpd": {"data": {"dataset": "k2hpd"}, "optim": _schedule(26, 10)},
    # Synthetic data from `a2j synth` (NYU / ITOP layouts): a small model that trains on a
    # CPU in minutes; not a paper recipe.
    "synth-hand": {
        "data": {"dataset": "nyu", "root": "synth-hand", "input_size": 128, "batch_size": 32, "num_workers": 2},
        "model": {"architecture": "resnet18", "pretrained": False},
        "optim": {"lr": 1e-3, **_schedule(12, 5)},
        "augment": {"rotation": 30.0, "scale": [0.9, 1.1], "jitter": 3.0},
        "trainer": {"checkpoint_every_n_steps": 100},
    },
    "synth-body": {
        "data": {"dataset": "itop-side", "root": "synth-body", "input_size": 192, "batch_size": 16,
                 "num_workers": 2},
        "model": {"architecture": "resnet18", "pretrained": False},
        "optim": {"lr": 1e-3, **_schedule(12, 5)},
        "augment": {"rotation": 20.0, "scale": [0.9, 1.1], "jitter": 5.0},
        "trainer": {"checkpoint_every_n_steps": 100},
    },
}


def preset_names() -> list[str]:
    return list(PRESETS)


def preset_dict(name: str) -> dict[str, Any]:
    """A deep copy of a preset, with ``name`` and a default run dir filled in."""
    key = name.strip().lower().replace("_", "-")
    if key not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    values = copy.deepcopy(PRESETS[key])
    values["name"] = key
    values.setdefault("trainer", {}).setdefault("run_dir", f"runs/{key}")
    return values
