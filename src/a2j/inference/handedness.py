"""Which hand a pose is, from its 3D joints: the thumb's side of the palm.

A right hand's radial direction (pinky → index), crossed with its up direction (palm → middle
finger), points out of the palm; a left hand's points out of its back, since a mirror image turns
the frame around. Fingers and thumb bend towards the palm, so the side the fingertips and the thumb
tip lie on tells the two apart: in front of the palm plane along that normal for a right hand,
behind it for a left one. A hand held flat and open shows no side: the answer is then None.

The joints are found by name: the radial direction from the index and pinky bases (``index mcp`` /
``index root``), or across the wrist where a layout labels both its sides (NYU: ``wrist`` on the
thumb's side, ``wrist back`` on the other); up from the palm or wrist to the middle finger's base
(NYU: wrist to palm); the tips. Every hand layout a2j reads has them (NYU, ICVL, MSRA, HANDS2017, the
custom layout); bodies have no handedness. Camera coordinates with one negative focal length (NYU's
and MSRA's, as a2j keeps them) are a mirror image: ``mirrored`` turns the answer back.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["handedness", "handedness_joints", "FLAT_MM"]

#: Fingertips within this many mm (on average) of the palm plane: a flat hand, no answer.
FLAT_MM = 4.0
_BASES = ("root", "mcp", "0")
_FINGERS = (("index",), ("middle",), ("pinky", "little"))


def _index(names: Sequence[str], *candidates: str) -> int | None:
    for name in candidates:
        if name in names:
            return list(names).index(name)
    return None


def handedness_joints(names: Sequence[str]) -> dict[str, object] | None:
    """The joints :func:`handedness` reads, by index into ``names``: ``radial`` and ``up`` as (from,
    to) pairs, ``origin``, ``tips``; None where the layout lacks them (a body)."""
    tips = [i for i in (_index(names, f"{f} tip") for f in ("index", "middle", "ring", "pinky", "little", "thumb"))
            if i is not None]
    if "wrist back" in names and _index(names, "wrist") is not None and _index(names, "palm") is not None:
        wrist, back, palm = _index(names, "wrist"), _index(names, "wrist back"), _index(names, "palm")
        return {"radial": (back, wrist), "up": (wrist, palm), "origin": wrist, "tips": tips} if len(tips) >= 3 else None
    origin = _index(names, "palm", "wrist")
    index, middle, pinky = (_index(names, *(f"{f} {b}" for f in finger for b in _BASES)) for finger in _FINGERS)
    if origin is None or None in (index, middle, pinky) or len(tips) < 3:
        return None
    return {"radial": (pinky, index), "up": (origin, middle), "origin": origin, "tips": tips}


def handedness(joints_xyz: np.ndarray, names: Sequence[str], *, mm_per_unit: float = 1.0,
               mirrored: bool = False) -> str | None:
    """``"right"``, ``"left"`` or None (a flat hand, or a layout without fingers) for a pose's camera
    coordinates ``joints_xyz`` (K, 3) in a unit of ``mm_per_unit`` mm; ``mirrored``: the coordinates come
    from intrinsics with ``fx * fy < 0``."""
    where = handedness_joints(names)
    if where is None:
        return None
    x = np.asarray(joints_xyz, np.float64) * mm_per_unit
    if x.ndim != 2 or x.shape[1] != 3 or not np.isfinite(x).all():
        return None
    origin = x[where["origin"]]
    radial = x[where["radial"][1]] - x[where["radial"][0]]
    up = x[where["up"][1]] - x[where["up"][0]]
    normal = np.cross(radial, up)
    size = float(np.linalg.norm(normal))
    if size == 0.0:
        return None
    normal /= size
    side = float(np.mean((x[where["tips"]] - origin) @ normal))
    if abs(side) < FLAT_MM:
        return None
    return "right" if (side > 0) != bool(mirrored) else "left"
