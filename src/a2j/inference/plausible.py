"""Is a predicted pose a hand or a body in front of the camera at all?

A trained A2J puts every joint inside or near its crop: the anchors cover the crop and each joint
is a weighted mean of anchor positions plus small offsets. Damaged weights, a wrong model for the
data or a badly scaled input give joints thousands of pixels away or metres off the crop's depth.
Such a pose is flagged, never silently passed on as a result.
"""

from __future__ import annotations

import numpy as np

from a2j.data.crop import CropInfo
from a2j.data.specs import MM_PER_UNIT, DatasetSpec

__all__ = ["CROP_MARGIN", "implausibility"]

# A joint may lie up to half a crop beyond the crop box (a limb reaching out of a tight box).
CROP_MARGIN = 0.5
# Hands: a joint may lie up to two cube half-depths from the crop's centre depth.
CUBE_DEPTHS = 2.0
# Bodies: a depth sensor's range; no joint is at or behind the camera or beyond this (mm).
BODY_MAX_MM = 20000.0


def implausibility(joints_crop: np.ndarray, joints_uvd: np.ndarray, crop: CropInfo, spec: DatasetSpec) -> str | None:
    """Why one frame's pose is implausible, or None when it is plausible.

    ``joints_crop`` (K, 3|2): the network's joints in crop pixels (+ depth target);
    ``joints_uvd`` (K, 3|2): the same in image pixels (+ depth in ``spec.depth_unit``);
    ``crop``: the box the network saw (centre depth for hands).
    """
    s = float(crop.size)
    uv = np.asarray(joints_crop, np.float64)[:, :2]
    outside = np.maximum(-CROP_MARGIN * s - uv, uv - (1 + CROP_MARGIN) * s).max(axis=1)  # (K,) px beyond the margin
    if (outside > 0).any():
        j = int(np.argmax(outside))
        u, v = np.asarray(joints_uvd, np.float64)[j, :2]
        box = [round(x) for x in (crop.x0, crop.y0, crop.x1, crop.y1)]
        return (f"joint {spec.joint_names[j]!r} at u={u:.6g}, v={v:.6g} px is more than half a crop outside the "
                f"crop box {box}")
    if joints_uvd.shape[-1] < 3:
        return None
    d = np.asarray(joints_uvd, np.float64)[:, 2]
    if spec.kind == "hand" and spec.cube_depth:  # the cube is in the depth unit, as the crop applies it
        off = np.abs(d - crop.center_depth)
        j = int(np.argmax(off))
        if off[j] > CUBE_DEPTHS * spec.cube_depth:
            return (f"joint {spec.joint_names[j]!r} at depth {d[j]:.4g} {spec.depth_unit} is {off[j]:.4g} from the "
                    f"crop's centre depth {crop.center_depth:.4g} (the cube reaches ±{spec.cube_depth:g})")
        return None
    if spec.depth_unit not in MM_PER_UNIT:
        return None
    d_mm = d * MM_PER_UNIT[spec.depth_unit]
    bad = (d_mm <= 0) | (d_mm > BODY_MAX_MM)
    if bad.any():
        j = int(np.argmax(bad))
        return (f"joint {spec.joint_names[j]!r} at depth {d_mm[j]:.0f} mm is not in front of the camera within "
                f"{BODY_MAX_MM / 1000:g} m")
    return None
