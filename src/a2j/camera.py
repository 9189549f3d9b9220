"""Pinhole camera conversions shared by the data pipeline and the evaluation.

One signed-focal-length convention serves every dataset:

    x = (u - cx) * z / fx,   y = (v - cy) * z / fy,   z = d

A dataset whose world y axis points up (NYU, ITOP) simply has a negative ``fy``;
ICVL and HANDS2017 have a positive one. Units of x, y follow the units of d
(millimetres for hands, metres for ITOP).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Intrinsics", "uvd_to_xyz", "xyz_to_uvd"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``fy < 0`` means world y points up."""

    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def parse(cls, text: str) -> Intrinsics:
        """Parse ``"fx,fy,cx,cy"`` (as typed on the command line)."""
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError as err:
            raise ValueError(f"intrinsics must be 'fx,fy,cx,cy' numbers, got {text!r}") from err
        if len(values) != 4 or values[0] == 0 or values[1] == 0:
            raise ValueError(f"intrinsics must be four numbers 'fx,fy,cx,cy' with fx, fy != 0, got {text!r}")
        return cls(*values)

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.fx, self.fy, self.cx, self.cy)


def uvd_to_xyz(uvd: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Lift pixels to camera coordinates. ``uvd`` (..., 3) as (u, v, d) -> (..., 3) as (x, y, z)."""
    uvd = np.asarray(uvd, dtype=np.float64)
    if uvd.shape[-1] != 3:
        raise ValueError(f"uvd_to_xyz expects (..., 3) points, got shape {uvd.shape}")
    u, v, d = uvd[..., 0], uvd[..., 1], uvd[..., 2]
    x = (u - intrinsics.cx) * d / intrinsics.fx
    y = (v - intrinsics.cy) * d / intrinsics.fy
    return np.stack([x, y, d], axis=-1)


def xyz_to_uvd(xyz: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Project camera coordinates to pixels. ``xyz`` (..., 3) -> (..., 3) as (u, v, d)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.shape[-1] != 3:
        raise ValueError(f"xyz_to_uvd expects (..., 3) points, got shape {xyz.shape}")
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = x * intrinsics.fx / z + intrinsics.cx
        v = y * intrinsics.fy / z + intrinsics.cy
    return np.stack([u, v, z], axis=-1)
