"""Whether a depth frame can hold an object at all, and the error a detector raises when it finds none."""

from __future__ import annotations

import numpy as np

__all__ = ["NoPriorError", "MIN_FRAME_SIDE", "valid_depth", "check_usable_frame"]

#: Smallest frame side in which an object is looked for: below it no hand or body fits.
MIN_FRAME_SIDE = 16


class NoPriorError(ValueError):
    """A frame has no usable localisation prior."""


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels with a measurement (finite and > 0)."""
    return np.isfinite(depth) & (depth > 0)


def check_usable_frame(depth: np.ndarray, valid: np.ndarray, name: str, what: str, give: str) -> None:
    """Refuse a frame that cannot show an object: too small, no depth, or one depth everywhere
    (``NoPriorError`` naming the frame, the ``what`` looked for and what to ``give`` instead)."""
    if depth.ndim != 2 or min(depth.shape) < MIN_FRAME_SIDE:
        shape = "x".join(map(str, depth.shape[::-1]))
        raise NoPriorError(f"{name}: frame {shape} is too small to hold a {what} (at least "
                           f"{MIN_FRAME_SIDE}x{MIN_FRAME_SIDE} pixels; {give})")
    if not valid.any():
        raise NoPriorError(f"{name}: no valid depth pixel: cannot locate a {what} ({give})")
    values = depth[valid]
    if valid.all() and float(values.max()) == float(values.min()):
        raise NoPriorError(f"{name}: every pixel has depth {float(values[0]):g}: a flat surface, no {what} in "
                           f"front of it ({give})")
