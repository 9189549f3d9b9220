"""The body detector: the box of each person in front of a background, nearest first."""

from __future__ import annotations

import cv2
import numpy as np

from a2j.data.planes import background_mask
from a2j.data.specs import DatasetSpec
from a2j.data.usable import NoPriorError, check_usable_frame, valid_depth

__all__ = ["auto_box", "auto_boxes", "box_iou"]

#: A foreground region counts as a person when it is at least this share of the largest one.
_PERSON_AREA = 0.1


def auto_boxes(depth: np.ndarray, spec: DatasetSpec, *, max_people: int = 1, margin: float | None = None,
               name: str = "frame") -> list[np.ndarray]:
    """(H, W) depth -> up to ``max_people`` boxes (4,) (x0, y0, x1, y1) of the people in front of a
    background, nearest first.

    1. Background planes (floor, walls: :mod:`a2j.data.planes`) are removed; what is left is the
       foreground. A frame without such planes is split in two by Otsu's threshold on depth
       (unit-free, so it serves metres and 8-bit depth alike) and the nearer part is the foreground.
    2. Each connected foreground region at least a tenth the size of the largest is a person, taken
       nearest (mean depth) first -- so that a far wall left over at the sensor's range limit does not
       win by size. Regions of 3 px or more within 2 px of it, not more than 10 % behind it and not yet
       given to a nearer person join it (limbs broken off by missing pixels; an arm reaching towards
       the camera is nearer).
    3. Each one's pixel extent (x1, y1 exclusive) grows by ``margin`` (default ``spec.box_margin``) and
       is clipped to the frame.

    Two people whose pixels touch in the image are one region, so one box. ``NoPriorError`` when the
    frame has no foreground.
    """
    depth = np.asarray(depth, dtype=np.float32)
    valid = valid_depth(depth)
    check_usable_frame(depth, valid, name, "body", "give a box file")
    background, planes = background_mask(depth, valid)
    fg = valid & ~background if planes else _otsu_foreground(depth, valid)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    if count < 2:
        raise NoPriorError(f"{name}: no foreground found: cannot find a body (give a box file)")
    area = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    area[0] = 0.0
    mean_depth = np.bincount(labels[fg], weights=depth[fg], minlength=count) / np.maximum(area, 1.0)
    rank = np.where(area >= _PERSON_AREA * area.max(), mean_depth, np.inf)
    taken = np.zeros(count, dtype=bool)
    taken[0] = True
    m = (spec.box_margin or 0.0) if margin is None else margin
    H, W = depth.shape
    boxes: list[np.ndarray] = []
    for best in np.argsort(rank, kind="stable"):
        if len(boxes) >= max_people or not np.isfinite(rank[best]):
            break
        if taken[best]:
            continue
        near = cv2.dilate((labels == best).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & fg
        touching = np.unique(labels[near])
        join = touching[(area[touching] >= 3) & (mean_depth[touching] <= 1.1 * mean_depth[best]) & ~taken[touching]]
        taken[join] = True
        vs, us = np.nonzero(np.isin(labels, join))
        boxes.append(np.array([max(us.min() - m, 0.0), max(vs.min() - m, 0.0),
                               min(us.max() + 1 + m, W), min(vs.max() + 1 + m, H)], dtype=np.float64))
    return boxes


def auto_box(depth: np.ndarray, spec: DatasetSpec, *, margin: float | None = None, name: str = "frame") -> np.ndarray:
    """(H, W) depth -> (4,) box (x0, y0, x1, y1) of the nearest person (:func:`auto_boxes`)."""
    return auto_boxes(depth, spec, max_people=1, margin=margin, name=name)[0]


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boxes (4,) x0, y0, x1, y1; 0 when either is empty."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    inter = max(w, 0.0) * max(h, 0.0)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def _otsu_foreground(depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W) bool: the valid pixels nearer than Otsu's threshold; all valid pixels of a one-layer frame."""
    lo, hi = float(depth[valid].min()), float(depth[valid].max())
    if hi - lo <= 1e-6 * max(abs(hi), 1.0):
        return valid
    scaled = np.zeros(depth.shape, np.uint8)
    scaled[valid] = np.round((depth[valid] - lo) / (hi - lo) * 254 + 1).astype(np.uint8)
    level, _ = cv2.threshold(scaled[valid].reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return valid & (scaled <= level)
