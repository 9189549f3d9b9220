"""What ``a2j demo`` does: its settings (light to import: the command line reads the defaults)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["DemoSettings"]


@dataclass
class DemoSettings:
    out: Path = Path("a2j-demo")
    # About 10 minutes on 2 idle AVX2 cores (430 steps of about 1.05 s); the longer recipe
    # (--frames 3000 --epochs 20: 1,680 steps, about 22 mm) takes 35-40 (docs/benchmarks.md).
    frames: int = 1500           # synthetic training frames (10 % become the validation split)
    test_frames: int = 200       # held-out synthetic test frames
    input_size: int = 64         # crop side (multiple of 16); the paper uses 176
    epochs: int = 10             # fixed: the figure must not depend on the machine's speed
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
