"""How far from its crop box a training recipe can read a depth frame: the "reach".

A training item reads the frame only around its crop box. The box may move by the jitter; a
recipe that warps from the full frame (``"a2j"`` mode: jitter, resize, rotation and zoom in one
affine) also samples the rotated, zoomed-out square; a recipe whose rotation and scaling act on
the already resized crop (the authors' ``"authors"`` mode) reads the jittered box only.

For a box of half-size (w/2, h/2) about its centre, the jittered box has half-size at most
(w/2 + j) and its centre moves by at most j; a rotation by a (about the crop centre, in crop
pixels) and a zoom s map the crop square onto source points within ``(|cos a| + |sin a|) / s``
times the half-size on each axis. So every pixel read lies within

    j + margin * (w/2 + j)   (and the same with h),   margin = zoom_out * spread

of the box centre, plus a pixel for nearest rounding and integer slicing. ``Reach.region`` gives
that rectangle; ``Reach.exceeds`` says which recipe fields need more than a stored region holds.
It is used by ``a2j data pack`` (what to store) and by the training frame cache.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from a2j.data.crop import CropInfo

__all__ = ["Reach", "reach_for"]


def _spread(rotation: float) -> float:
    """max over |a| <= rotation of |cos a| + |sin a| (sqrt 2 from 45 degrees on)."""
    a = math.radians(min(abs(rotation), 45.0))
    return math.cos(a) + math.sin(a)


@dataclass(frozen=True)
class Reach:
    """The part of a frame a recipe can read, relative to the crop box (image pixels)."""

    jitter: float = 0.0       # each box edge moves by up to this many pixels
    zoom_out: float = 1.0     # 1 / smallest zoom of a full-frame warp (1: none, or the warp acts on the crop)
    rotation: float = 0.0     # largest angle (degrees) of a full-frame warp (0: none, or on the crop)
    mode: str = "a2j"         # crop mode of a2j.data.crop the recipe uses (informational)

    @property
    def margin(self) -> float:
        """Half-extent read around the (jittered) box, in units of its half-size."""
        return self.zoom_out * _spread(self.rotation)

    def region(self, crop: CropInfo, image_size: tuple[int, int]) -> tuple[int, int, int, int]:
        """Integer rectangle ``(x0, y0, x1, y1)`` (end exclusive) of the frame (W, H) that every
        augmented crop of ``crop`` reads from, clipped to the frame."""
        W, H = image_size
        cu, cv = (crop.x0 + crop.x1) / 2, (crop.y0 + crop.y1) / 2
        j, m = float(self.jitter), self.margin
        ex = j + m * (crop.width / 2 + j)
        ey = j + m * (crop.height / 2 + j)
        x0, y0 = max(0, math.floor(cu - ex) - 1), max(0, math.floor(cv - ey) - 1)
        x1, y1 = min(W, math.ceil(cu + ex) + 2), min(H, math.ceil(cv + ey) + 2)
        return x0, y0, max(x0, x1), max(y0, y1)

    def exceeds(self, stored: Reach) -> list[str]:
        """The fields of this (training) reach that need more than ``stored`` covers; empty if none."""
        out = []
        if self.jitter > stored.jitter + 1e-9:
            out.append(f"augment.jitter {self.jitter:g} px > {stored.jitter:g} px")
        if self.margin > stored.margin * (1 + 1e-9):
            out.append(f"rotation/zoom-out margin {self.margin:.3f} (rotation {self.rotation:g} deg, zoom-out "
                       f"{self.zoom_out:g}, mode {self.mode}) > {stored.margin:.3f} (rotation {stored.rotation:g} "
                       f"deg, zoom-out {stored.zoom_out:g}, mode {stored.mode})")
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def reach_for(augment, mode: str = "a2j") -> Reach:
    """The reach of an ``AugmentConfig`` (None: no augmentation) used with crop ``mode``.

    ``"a2j"`` warps from the full frame: rotation and zoom-out count. ``"authors"`` rotates and
    scales the resized crop (outside it reads 0), so only the box jitter reaches further.
    """
    if augment is None:
        return Reach(mode=mode)
    jitter = float(augment.jitter)
    if mode == "authors":
        return Reach(jitter=jitter, mode=mode)
    zoom_out = max(1.0, 1.0 / float(augment.scale[0]))
    return Reach(jitter=jitter, zoom_out=zoom_out, rotation=float(augment.rotation), mode=mode)
