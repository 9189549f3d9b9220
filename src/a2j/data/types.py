"""The record a dataset reader returns for one frame."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from a2j.camera import Intrinsics
from a2j.data.specs import DatasetSpec

__all__ = ["Sample"]


@dataclass
class Sample:
    """One depth frame with its labels and localisation prior.

    The depth map is loaded lazily (``load_depth()``) so that a reader over 70k frames
    costs nothing until a frame is used.
    """

    name: str                                  # frame id or path relative to the dataset root
    spec: DatasetSpec
    _loader: Callable[[], np.ndarray] = field(repr=False)
    joints_uvd: np.ndarray | None = None       # (K, 3) u, v px + d in spec.depth_unit; (K, 2) if 2D
    joints_xyz: np.ndarray | None = None       # (K, 3) camera coordinates, where known
    intrinsics: Intrinsics | None = None
    center: np.ndarray | None = None           # (3,) u, v, d: hand prior
    box: np.ndarray | None = None              # (4,) x0, y0, x1, y1: body prior
    extra: dict = field(default_factory=dict)  # reader-specific fields (e.g. ITOP visible_joints)
    present: bool = True                       # False: an empty frame, no hand (person) in view

    def load_depth(self) -> np.ndarray:
        """(H, W) float32 depth in ``spec.depth_unit``; 0 marks a missing measurement."""
        return self._loader()
