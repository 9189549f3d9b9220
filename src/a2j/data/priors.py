"""Localisation priors: where in the frame the hand (a 3D centre) or the body (a 2D box) is.

Three sources, in the order a reader tries them:

* files people use: V2V/A2J centre files (``centre_pixel``, N x 1 x 3 as u, v, d), the A2J box
  files (``FRbndbox_test`` / ``bndbox``, N x 4 as x0, y0, x1, y1), plain text with one
  ``u v d`` or ``x0 y0 x1 y1`` line per frame, or ``.npy`` arrays;
* labels (training): the midpoint of the joints' extent (hands), the joints' extent plus a margin
  (bodies);
* the depth frame itself when nothing is given (``auto_center``, ``auto_box``).

A frame without a usable prior raises ``NoPriorError`` (a ValueError): a2j never crops at random.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from a2j.camera import Intrinsics
from a2j.data.readers.files import mat_array, parse_numbers
from a2j.data.specs import DatasetSpec
from a2j.data.types import Sample

__all__ = [
    "NoPriorError",
    "CENTER_KEYS",
    "BOX_KEYS",
    "read_centers",
    "read_boxes",
    "center_from_joints",
    "box_from_joints",
    "auto_center",
    "auto_box",
    "prior_for",
]

CENTER_KEYS = ("centre_pixel", "center_pixel")
BOX_KEYS = ("FRbndbox_test", "bndbox", "FRbndbox")


class NoPriorError(ValueError):
    """A frame has no usable localisation prior."""


# --------------------------------------------------------------------------- files
def _read_prior_file(path: str | Path, keys: tuple[str, ...], width: int, what: str, key: str | None) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} file not found")
    suffix = path.suffix.lower()
    if suffix == ".mat":
        field, values = mat_array(path, key or keys)
    elif suffix == ".npy":
        field, values = "array", np.load(path, allow_pickle=False)
    else:
        field = "lines"
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
        while lines and not lines[-1].strip():
            lines.pop()
        numbered = [(i, s) for i, s in enumerate(lines, start=1) if not s.lstrip().startswith("#")]
        values = parse_numbers(path, [s for _, s in numbered], [i for i, _ in numbered], width)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 3 and values.shape[1] == 1:  # V2V's N x 1 x 3
        values = values[:, 0]
    if values.ndim != 2 or values.shape[1] != width:
        raise ValueError(f"{path}: field '{field}' has shape {values.shape}, expected (N, {width}) {what}s")
    return values


def read_centers(path: str | Path, *, key: str | None = None) -> np.ndarray:
    """Centre priors (N, 3) as (u, v, d) from a ``.mat`` (``centre_pixel``), ``.npy`` or text file."""
    return _read_prior_file(path, CENTER_KEYS, 3, "centre", key)


def read_boxes(path: str | Path, *, key: str | None = None) -> np.ndarray:
    """Box priors (N, 4) as (x0, y0, x1, y1) from a ``.mat`` (``FRbndbox_test``/``bndbox``), ``.npy`` or text."""
    return _read_prior_file(path, BOX_KEYS, 4, "box", key)


# --------------------------------------------------------------------------- labels
def center_from_joints(joints_uvd: np.ndarray) -> np.ndarray:
    """(..., K, 3) joints -> (..., 3) midpoint of their extent in u, v and d.

    The midpoint (not the mean) keeps the centre in the middle of the hand whatever the number
    of joints per finger; on ICVL's test labels it lies within 0.5 px (median) of V2V's centres.
    """
    j = np.asarray(joints_uvd, dtype=np.float64)
    return (j.min(axis=-2) + j.max(axis=-2)) / 2.0


def box_from_joints(
    joints: np.ndarray, margin: float, image_size: tuple[int, int] | None = None
) -> np.ndarray:
    """(..., K, 2|3) joints -> (..., 4) box (x0, y0, x1, y1): their extent grown by ``margin`` px.

    With ``image_size`` (W, H) the box is clipped to ``[0, W] x [0, H]``.
    """
    uv = np.asarray(joints, dtype=np.float64)[..., :2]
    box = np.concatenate([uv.min(axis=-2) - margin, uv.max(axis=-2) + margin], axis=-1)
    if image_size is not None:
        W, H = image_size
        box = np.clip(box, 0.0, np.array([W, H, W, H], dtype=np.float64))
    return box


# --------------------------------------------------------------------------- depth frames
def _valid(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def auto_center(
    depth: np.ndarray,
    spec: DatasetSpec,
    intrinsics: Intrinsics | None = None,
    *,
    name: str = "frame",
    iterations: int = 10,
) -> np.ndarray:
    """(H, W) depth -> (3,) centre (u, v, d) of the nearest object (a hand held in front).

    1. The nearest depth is taken after a 5x5 median filter, so single flying pixels do not count.
    2. The object is the connected region within ``cube_depth`` behind that depth which contains
       the nearest pixel; its centre of mass starts the search.
    3. Refinement: the centre of mass of the valid pixels inside the crop cube around the current
       centre (``±cube_xy`` in-plane, ``±cube_depth`` in depth), repeated until it settles.
    """
    intr = intrinsics or spec.intrinsics
    if intr is None or spec.cube_xy is None or spec.cube_depth is None:
        raise ValueError(f"{spec.name}: automatic hand centres need intrinsics and the crop cube in the spec")
    depth = np.asarray(depth, dtype=np.float32)
    valid = _valid(depth)
    smooth = cv2.medianBlur(np.where(valid, depth, 0).astype(np.float32), 5)
    smooth_valid = valid & (smooth > 0)
    if not smooth_valid.any():
        raise NoPriorError(f"{name}: no valid depth pixel: cannot locate a hand (give a centre file)")
    masked = np.where(smooth_valid, smooth, np.inf)
    nearest = np.unravel_index(int(np.argmin(masked)), depth.shape)
    near = valid & (depth <= masked[nearest] + spec.cube_depth)
    _, labels = cv2.connectedComponents(near.astype(np.uint8), connectivity=8)
    region = labels == labels[nearest]
    if labels[nearest] == 0:  # its raw depth lies behind the slab (a spike the filter removed)
        region = near
    vs, us = np.nonzero(region)
    center = np.array([us.mean(), vs.mean(), depth[vs, us].astype(np.float64).mean()])
    H, W = depth.shape
    for _ in range(iterations):
        ru = spec.cube_xy * abs(intr.fx) / center[2]
        rv = spec.cube_xy * abs(intr.fy) / center[2]
        # Only the cube's image window is looked at: a slice, not a full-frame mask.
        u0, u1 = max(int(np.ceil(center[0] - ru)), 0), min(int(np.floor(center[0] + ru)) + 1, W)
        v0, v1 = max(int(np.ceil(center[1] - rv)), 0), min(int(np.floor(center[1] + rv)) + 1, H)
        if u0 >= u1 or v0 >= v1:
            break
        patch = depth[v0:v1, u0:u1]
        inside = valid[v0:v1, u0:u1] & (np.abs(patch - center[2]) <= spec.cube_depth)
        if not inside.any():
            break
        vs, us = np.nonzero(inside)
        new = np.array([us.mean() + u0, vs.mean() + v0, patch[inside].astype(np.float64).mean()])
        moved = np.abs(new - center)
        center = new
        if np.all(moved < 0.1):
            break
    return center


def auto_box(depth: np.ndarray, spec: DatasetSpec, *, margin: float | None = None, name: str = "frame") -> np.ndarray:
    """(H, W) depth -> (4,) box (x0, y0, x1, y1) of the foreground: a person in front of a background.

    The valid depths are split in two by Otsu's threshold (unit-free, so it serves metres and
    8-bit depth alike); the largest connected region of the nearer part is the foreground. Its
    pixel extent (x1, y1 exclusive) grows by ``margin`` (default ``spec.box_margin``) and is
    clipped to the frame. A frame with one depth layer only is all foreground.
    """
    depth = np.asarray(depth, dtype=np.float32)
    valid = _valid(depth)
    if not valid.any():
        raise NoPriorError(f"{name}: no valid depth pixel: cannot find a body (give a box file)")
    lo, hi = float(depth[valid].min()), float(depth[valid].max())
    if hi - lo > 1e-6 * max(abs(hi), 1.0):
        scaled = np.zeros(depth.shape, np.uint8)
        scaled[valid] = np.round((depth[valid] - lo) / (hi - lo) * 254 + 1).astype(np.uint8)
        level, _ = cv2.threshold(scaled[valid].reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        fg = valid & (scaled <= level)
    else:
        fg = valid
    count, labels, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    if count < 2:
        raise NoPriorError(f"{name}: no foreground found: cannot find a body (give a box file)")
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = (int(stats[best, k]) for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                               cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    m = (spec.box_margin or 0.0) if margin is None else margin
    H, W = depth.shape
    return np.array([max(x - m, 0.0), max(y - m, 0.0), min(x + w + m, W), min(y + h + m, H)], dtype=np.float64)


def prior_for(sample: Sample, depth: np.ndarray | None = None) -> np.ndarray:
    """The prior a crop of ``sample`` needs: hands the centre (3,), bodies the box (4,).

    The sample's own prior when it has one (it must be finite, with d > 0 for a centre and a
    non-empty box); otherwise one found in ``depth`` (loaded when not given).
    """
    spec = sample.spec
    given = sample.center if spec.kind == "hand" else sample.box
    if given is not None:
        p = np.asarray(given, dtype=np.float64)
        bad = not np.all(np.isfinite(p)) or (p[2] <= 0 if spec.kind == "hand" else (p[2] <= p[0] or p[3] <= p[1]))
        if bad:
            what = "centre (u, v, d)" if spec.kind == "hand" else "box (x0, y0, x1, y1)"
            raise NoPriorError(f"{sample.name}: unusable {what} prior {p.tolist()}")
        return p
    frame = sample.load_depth() if depth is None else depth
    if spec.kind == "hand":
        return auto_center(frame, spec, sample.intrinsics, name=sample.name)
    return auto_box(frame, spec, name=sample.name)
