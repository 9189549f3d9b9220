"""The learning-rate schedules of ``optim.decay_schedule``."""

from __future__ import annotations

import math

__all__ = ["lr_factor"]


def lr_factor(epoch: int, every: int, factor: float, schedule: str = "step", epochs: int = 0) -> float:
    """The learning-rate multiplier of epoch ``epoch`` (0-based) for ``optim.decay_schedule``
    (``epochs``: the run's length, used by "cosine")."""
    if schedule == "cosine":
        if epochs < 1:
            raise ValueError("the cosine schedule needs the number of epochs")
        return 0.5 * (1.0 + math.cos(math.pi * min(epoch, epochs) / epochs))
    if schedule == "nyu-code":
        steps = (epoch - 1) // every if epoch >= 1 else 0
    elif schedule == "step":
        steps = epoch // every
    else:
        raise ValueError(f"unknown decay schedule {schedule!r}; expected 'step', 'nyu-code' or 'cosine'")
    return float(factor) ** steps
