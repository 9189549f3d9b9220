"""What ``a2j demo`` does: its settings (light to import: the command line reads the defaults)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["DemoSettings", "PRESENCE_EMPTY"]

PRESENCE_EMPTY = 0.25


@dataclass
class DemoSettings:
    out: Path = Path("a2j-demo")
    # About 9 minutes on 2 idle AVX2 cores (render 1.2-1.5 min, 1,360 steps of about 0.32 s); the
    # longer recipe (``DemoSettings.long()``, ``--long``: 1,700 steps at 64² with the paper's heads,
    # 22 mm) takes about 20 (docs/benchmarks.md).
    frames: int = 3000           # synthetic training frames (10 % become the validation split)
    test_frames: int = 200       # held-out synthetic test frames
    input_size: int = 48         # crop side (multiple of 16); the paper uses 176
    # Width of each head's four 3x3 convolutions (the paper: 256). At 48² the step with 64 is 1.2x
    # cheaper than with 128 (1.5x than with 256) and learns as much per step: more steps fit the minutes.
    head_channels: int = 64
    epochs: int = 16             # fixed: the figure must not depend on the machine's speed
    batch_size: int = 32
    # "cosine": the rate falls smoothly to 0 over the run; "step": one x0.1 decay after decay_at
    schedule: str = "cosine"
    decay_at: float = 0.8
    lr: float = 1e-3
    # Two torch threads (+ one data-loader process) for the 2 cores of the target machine. When other
    # processes share the cores, OpenMP threads wait for each other at every barrier and one thread is
    # faster: pass --threads 1 there (same figure up to float rounding, which differs with the thread count).
    threads: int = 2
    backbone: str = "resnet18"
    # True: the trunk starts from torchvision's ImageNet weights, as in the paper (downloaded once into
    # torch's hub cache, 45 MB for R-18). False: from scratch, so the demo needs no download.
    pretrained: bool = False
    # "auto": bfloat16 autocast where the CPU computes it natively (AVX-512 BF16 / AMX), else float32.
    precision: str = "auto"
    seed: int = 0
    progress: bool = True
    # True (--presence): a quarter more frames, rendered without a hand (a2j synth --empty-frames), and
    # the presence head trained on them; the test then reports its ROC AUC and false positives.
    presence: bool = False

    @property
    def empty_fraction(self) -> float:
        """The share of rendered frames without a hand: with ``presence``, 1/4, so that about ``frames``
        of them still hold one."""
        return PRESENCE_EMPTY if self.presence else 0.0

    def rendered(self, frames: int) -> int:
        """How many frames to render for ``frames`` with a hand."""
        return round(frames / (1.0 - self.empty_fraction))

    @classmethod
    def long(cls, **changes: Any) -> DemoSettings:
        """The longer recipe (``a2j demo --long``): 3,000 frames, 20 epochs (1,700 steps) at 64² with
        the paper's 256-channel heads; ``changes`` override its fields."""
        return cls(**{"frames": 3000, "epochs": 20, "input_size": 64, "head_channels": 256, **changes})
