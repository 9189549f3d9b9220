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

import warnings
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from a2j.camera import Intrinsics, uvd_to_xyz, xyz_to_uvd
from a2j.data.boxes import auto_box, auto_boxes
from a2j.data.modes import boundary_length, mean_shift, settle
from a2j.data.planes import background_mask, smooth_depth
from a2j.data.specs import DatasetSpec
from a2j.data.types import Sample
from a2j.data.usable import NoPriorError, check_usable_frame, valid_depth

__all__ = [
    "NoPriorError",
    "center_from_joints",
    "box_from_joints",
    "auto_center",
    "auto_centers",
    "auto_box",
    "auto_boxes",
    "track_center",
    "detection_step",
    "detect_prior",
    "detect_priors",
    "detect_split",
    "prior_for",
]

# --------------------------------------------------------------------------- labels
def center_from_joints(joints_uvd: np.ndarray) -> np.ndarray:
    """(..., K, 3) joints -> (..., 3) midpoint of their extent in u, v and d.

    The midpoint (not the mean) keeps the centre in the middle of the hand whatever the number
    of joints per finger; on ICVL's test labels it lies within 0.5 px (median) of V2V's centres.
    """
    j = np.asarray(joints_uvd, dtype=np.float64)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN (unlabelled) joints are left out
        return (np.nanmin(j, axis=-2) + np.nanmax(j, axis=-2)) / 2.0


def box_from_joints(
    joints: np.ndarray, margin: float, image_size: tuple[int, int] | None = None
) -> np.ndarray:
    """(..., K, 2|3) joints -> (..., 4) box (x0, y0, x1, y1): their extent grown by ``margin`` px.

    With ``image_size`` (W, H) the box is clipped to ``[0, W] x [0, H]``.
    """
    uv = np.asarray(joints, dtype=np.float64)[..., :2]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN (unlabelled) joints are left out
        box = np.concatenate([np.nanmin(uv, axis=-2) - margin, np.nanmax(uv, axis=-2) + margin], axis=-1)
    if image_size is not None:
        W, H = image_size
        box = np.clip(box, 0.0, np.array([W, H, W, H], dtype=np.float64))
    return box


# --------------------------------------------------------------------------- depth frames
# Hand search, as fractions of the crop cube's half-size ``cube_xy``: the mean-shift kernel that
# finds the hand's densest blob, the window of its boundary-length score, the final window.
_MODE_RADIUS = 0.5
_SCORE_RADIUS = 1.0
_FINAL_RADIUS = 0.8
_MODE_SAMPLES = 2000  # region pixels the mode search looks at (a grid sample)


def _nearest_region(depth: np.ndarray, smooth: np.ndarray, usable: np.ndarray, slab: float, name: str) -> np.ndarray:
    """(H, W) bool: the connected pixels within ``slab`` behind the nearest usable depth that hold it.

    The nearest depth is taken from the 5x5 median, among pixels whose 5x5 neighbourhood is mostly
    usable: flying pixels and the specks a removed plane leaves behind do not count."""
    support = cv2.blur(usable.astype(np.float32), (5, 5))
    masked = np.where(usable & (smooth > 0) & (support > 0.5), smooth, np.inf)
    if not np.isfinite(masked).any():  # nothing but specks: take them
        masked = np.where(usable & (smooth > 0), smooth, np.inf)
    if not np.isfinite(masked).any():
        raise NoPriorError(f"{name}: no valid depth pixel: cannot locate a hand (give a centre file)")
    nearest = np.unravel_index(int(np.argmin(masked)), depth.shape)
    near = usable & (depth <= masked[nearest] + slab)
    _, labels = cv2.connectedComponents(near.astype(np.uint8), connectivity=8)
    if labels[nearest] == 0:  # its raw depth lies behind the slab (a spike the filter removed)
        return near
    return labels == labels[nearest]


def auto_center(
    depth: np.ndarray,
    spec: DatasetSpec,
    intrinsics: Intrinsics | None = None,
    *,
    name: str = "frame",
    iterations: int = 10,
    step: int = 1,
) -> np.ndarray:
    """(H, W) depth -> (3,) centre (u, v, d) of the hand nearest to the camera.

    ``step`` > 1: the search runs on every ``step``-th pixel in each direction (the intrinsics scaled
    alike) and the centre is scaled back: about ``step²`` times cheaper (:func:`detection_step`).

    1. Background planes (walls, tables: :mod:`a2j.data.planes`) are set aside.
    2. The object is the connected region within ``cube_depth`` behind the nearest depth (after a
       5x5 median, so single flying pixels do not count) that contains it: a hand, often with its
       forearm.
    3. Hand or forearm: a mean-shift in camera space (kernel ``0.5 cube_xy``, weighted by metric
       pixel area) runs from both ends of the region's main axis to the densest blob near each;
       the palm makes the hand denser than the forearm, and where both ends settle apart the one
       whose surroundings (``cube_xy``) have the longer outline -- fingers -- is the hand (a forearm
       ends in a smooth cap or leaves the frame along a straight cut).
    4. Refinement: the centre of mass of the region's pixels within ``0.8 cube_xy`` (3D) of the
       current centre, repeated (at most ``iterations`` times) until it settles. The result is the
       mean (u, v, d) of those pixels.
    """
    return auto_centers(depth, spec, intrinsics, name=name, iterations=iterations, step=step)[0]


#: A further hand's region (auto_centers) covers at least / at most these shares of the crop cube's
#: face, (2 cube_xy)², in camera space: a hand seen edge-on covers more than the first, a torso or
#: what a removed wall leaves more than the second.
_OTHER_AREA = (0.02, 1.0)
#: ... and pixels within this many cube_xy (3D) of a hand found are no further hand (what its region left).
_CLEAR_RADIUS = 0.6


def auto_centers(
    depth: np.ndarray,
    spec: DatasetSpec,
    intrinsics: Intrinsics | None = None,
    *,
    max_hands: int = 1,
    name: str = "frame",
    iterations: int = 10,
    step: int = 1,
) -> list[np.ndarray]:
    """(H, W) depth -> up to ``max_hands`` centres (3,) u, v, d, nearest hand first (:func:`auto_center`
    is the first of them).

    Each next hand is looked for as the first one was, among the pixels that are neither the regions
    found before nor within ``0.6 cube_xy`` (3D) of their centres; a region whose camera-space area is not
    that of a hand with its forearm (``_OTHER_AREA``: a torso, a wall's remains, specks) ends the search.
    Telling a hand from a hand-sized object is the presence head's job (``Predictor.find_all``)."""
    intr = intrinsics or spec.intrinsics
    if intr is None or spec.cube_xy is None or spec.cube_depth is None:
        raise ValueError(f"{spec.name}: automatic hand centres need intrinsics and the crop cube in the spec")
    depth = np.asarray(depth, dtype=np.float32)
    if step > 1:
        small = Intrinsics(intr.fx / step, intr.fy / step, intr.cx / step, intr.cy / step)
        found = auto_centers(depth[::step, ::step], spec, small, max_hands=max_hands, name=name,
                             iterations=iterations)
        return [np.array([u * step, v * step, d]) for u, v, d in found]  # small (i, j) is the frame's (i·step, j·step)
    valid = valid_depth(depth)
    check_usable_frame(depth, valid, name, "hand", "give a centre file")
    smooth = smooth_depth(depth, valid)
    background, planes = background_mask(depth, valid, smooth=smooth)
    usable = valid & ~background if planes and (valid & ~background).any() else valid
    cube = spec.cube_xy
    centers: list[np.ndarray] = []
    for k in range(max(int(max_hands), 1)):
        if k and not usable.any():
            break
        try:
            region = _nearest_region(depth, smooth, usable, spec.cube_depth, name)
        except NoPriorError:
            if k:
                break
            raise
        vs, us = np.nonzero(region)
        ds = depth[vs, us].astype(np.float64)
        if k:
            area = float((ds * ds).sum()) / abs(intr.fx * intr.fy) / (2.0 * cube) ** 2
            if not _OTHER_AREA[0] <= area <= _OTHER_AREA[1]:
                break
        xyz = uvd_to_xyz(np.stack([us, vs, ds], axis=1).astype(np.float64), intr)  # (N, 3)
        center = _hand_mode(xyz, us, vs, ds, cube, abs(intr.fx))
        inside = settle(xyz, center, _FINAL_RADIUS * cube, iterations)
        if inside is None:
            inside = np.ones(len(ds), dtype=bool)
        centers.append(np.array([us[inside].mean(), vs[inside].mean(), ds[inside].mean()]))
        if k + 1 < max_hands:  # set this hand aside: its region, and what lies within 0.6 cube of it
            usable = usable & ~region
            _clear_around(usable, depth, xyz[inside].mean(axis=0), _CLEAR_RADIUS * cube, intr)
    return centers


def _clear_around(usable: np.ndarray, depth: np.ndarray, center: np.ndarray, radius: float, intr: Intrinsics) -> None:
    """Set ``usable`` (H, W) False, in place, at the pixels within ``radius`` (3D) of ``center`` (3,):
    only the window the sphere can project into is looked at."""
    u, v, d = (float(x) for x in xyz_to_uvd(center, intr))
    reach = radius * max(abs(intr.fx), abs(intr.fy)) / max(d - radius, 1e-6 * radius)
    H, W = usable.shape
    u0, u1 = max(int(u - reach), 0), min(int(u + reach) + 1, W)
    v0, v1 = max(int(v - reach), 0), min(int(v + reach) + 1, H)
    if u0 >= u1 or v0 >= v1:
        return
    vv, uu = np.nonzero(usable[v0:v1, u0:u1])
    vv, uu = vv + v0, uu + u0
    pts = uvd_to_xyz(np.stack([uu, vv, depth[vv, uu]], axis=1).astype(np.float64), intr)
    near = np.einsum("ij,ij->i", pts - center, pts - center) < radius * radius
    usable[vv[near], uu[near]] = False


def _hand_mode(xyz: np.ndarray, us: np.ndarray, vs: np.ndarray, ds: np.ndarray, cube: float, focal: float
               ) -> np.ndarray:
    """(N, 3) region points (and their pixels (N,) us, vs, depths ds) -> (3,) a start inside the hand:
    step 3 of :func:`auto_center`."""
    step = max(1, int(np.sqrt(len(ds) / _MODE_SAMPLES)))
    pick = (us % step == 0) & (vs % step == 0)
    pts, weights = xyz[pick], ds[pick] ** 2              # metric area of a pixel ~ d^2
    if len(pts) < 3:
        return xyz.mean(axis=0)
    mean = (weights @ pts) / weights.sum()
    centred = pts - mean
    # the main axis: the top eigenvector of the weighted scatter (np.cov's, up to its scale)
    axis = np.linalg.eigh((centred * weights[:, None]).T @ centred)[1][:, -1]
    s = centred @ axis
    modes = [mean_shift(pts, weights, pts[i], _MODE_RADIUS * cube) for i in (int(np.argmin(s)), int(np.argmax(s)))]
    if np.linalg.norm(modes[0] - modes[1]) < _MODE_RADIUS * cube:
        return (modes[0] + modes[1]) / 2.0
    scores = []
    for m in modes:
        near = np.einsum("ij,ij->i", xyz - m, xyz - m) <= (_SCORE_RADIUS * cube) ** 2
        scores.append(boundary_length(us[near], vs[near]) * m[2] / focal)  # px -> mm at the mode's depth
    return modes[int(np.argmax(scores))]


def detection_step(shape: tuple[int, ...]) -> int:
    """The ``step`` of :func:`auto_center` for a frame of ``shape`` (H, W): the search keeps at least
    240 pixels on the shorter side (640x480 -> every 2nd pixel; 320x240 -> every one)."""
    return max(1, min(int(shape[0]), int(shape[1])) // 240)


# track_center looks at about this many pixels (a regular sample of the window around the start).
_TRACK_SAMPLES = 6000


def track_center(depth: np.ndarray, start: np.ndarray, spec: DatasetSpec, intrinsics: Intrinsics | None = None, *,
                 name: str = "frame", iterations: int = 3, others: Sequence[np.ndarray] = ()) -> np.ndarray:
    """(H, W) depth, (3,) a centre (u, v, d) near the hand (the previous frame's pose) -> (3,) the centre
    a crop of this frame takes: step 4 of :func:`auto_center` started at ``start``.

    The pixels with depth in a window around ``start`` (the cube's reach, a regular sample of at most
    about 6,000) are lifted to camera space once; the centre is then moved to the mean of those within
    ``0.8 cube_xy`` of it until it settles, at most ``iterations`` times (few: a forearm beside the hand
    would pull it along, frame after frame). ``others``: the centres (u, v, d) of other hands followed in
    this frame; a pixel nearer (3D) to one of them than to ``start`` is theirs, so that a hand beside
    another does not pull its crop over. ``NoPriorError`` when nothing lies within reach: the track is lost.
    """
    intr = intrinsics or spec.intrinsics
    if intr is None or spec.cube_xy is None or spec.cube_depth is None:
        raise ValueError(f"{spec.name}: tracked hand centres need intrinsics and the crop cube in the spec")
    u0, v0, d0 = (float(x) for x in np.asarray(start, np.float64)[:3])
    if not (np.isfinite([u0, v0, d0]).all() and d0 > 0):
        raise NoPriorError(f"{name}: no usable centre to track from ({u0:g}, {v0:g}, {d0:g})")
    radius = _FINAL_RADIUS * spec.cube_xy
    reach = 1.5 * radius  # the centre may move by half a radius and still see a whole neighbourhood
    half = reach * max(abs(intr.fx), abs(intr.fy)) / max(d0 - reach, 0.25 * d0)
    h, w = depth.shape
    x0, x1 = max(int(u0 - half), 0), min(int(u0 + half) + 1, w)
    y0, y1 = max(int(v0 - half), 0), min(int(v0 + half) + 1, h)
    if x0 >= x1 or y0 >= y1:
        raise NoPriorError(f"{name}: the tracked centre ({u0:.0f}, {v0:.0f}) left the frame")
    step = max(1, int(np.sqrt((x1 - x0) * (y1 - y0) / _TRACK_SAMPLES)))
    patch = np.asarray(depth[y0:y1:step, x0:x1:step], np.float64)
    vs, us = np.nonzero((patch > 0) & (np.abs(patch - d0) <= spec.cube_depth + reach))
    if not len(vs):
        raise NoPriorError(f"{name}: nothing within reach of the tracked centre ({u0:.0f}, {v0:.0f}, {d0:.0f})")
    uvd = np.stack([us * step + x0, vs * step + y0, patch[vs, us]], axis=1).astype(np.float64)
    xyz, here = uvd_to_xyz(uvd, intr), uvd_to_xyz(np.array([u0, v0, d0]), intr)
    if len(others):
        near = np.einsum("ij,ij->i", xyz - here, xyz - here)
        mine = np.ones(len(xyz), dtype=bool)
        for other in others:
            there = uvd_to_xyz(np.asarray(other, np.float64)[:3], intr)
            mine &= near <= np.einsum("ij,ij->i", xyz - there, xyz - there)
        uvd, xyz = uvd[mine], xyz[mine]
    inside = settle(xyz, here, radius, iterations)
    if inside is None:
        raise NoPriorError(f"{name}: nothing within {radius:g} of the tracked centre ({u0:.0f}, {v0:.0f}, {d0:.0f})")
    return uvd[inside].mean(axis=0)


def detect_priors(depth: np.ndarray, spec: DatasetSpec, intrinsics: Intrinsics | None = None, *,
                  max_objects: int = 1, name: str = "frame") -> list[np.ndarray]:
    """:func:`detect_prior` for up to ``max_objects`` objects, nearest first: hands
    (:func:`auto_centers`) or people (:func:`a2j.data.boxes.auto_boxes`)."""
    if spec.kind == "hand":
        return auto_centers(depth, spec, intrinsics or spec.intrinsics, max_hands=max_objects, name=name,
                            step=detection_step(depth.shape))
    return auto_boxes(depth, spec, max_people=max_objects, name=name)


def detect_prior(depth: np.ndarray, spec: DatasetSpec, intrinsics: Intrinsics | None = None, *,
                 name: str = "frame") -> np.ndarray:
    """The automatic detector of a whole frame (H, W), as ``a2j predict`` runs it: hands the centre (3,)
    of the nearest hand, searched on every :func:`detection_step`-th pixel; bodies the foreground box
    (4,). ``NoPriorError`` when there is none."""
    if spec.kind == "hand":
        return auto_center(depth, spec, intrinsics or spec.intrinsics, name=name, step=detection_step(depth.shape))
    return auto_box(depth, spec, name=name)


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


def detect_split(reader: Any, *, progress: bool = False) -> tuple[np.ndarray, list[str]]:
    """The automatic prior of every frame of ``reader``, as ``a2j predict`` finds it: (N, 3) centres
    (u, v, d) for hands, (N, 4) boxes for bodies. Training on them (``data.centers=``) gives the model
    the crops that per-frame detection will give it. A frame where nothing is found keeps the reader's
    own prior; their names are returned. Without one, NoPriorError naming the frame."""
    from tqdm import tqdm

    spec = reader.spec
    own = reader.centers if spec.kind == "hand" else reader.boxes
    rows, kept = [], []
    for i in tqdm(range(len(reader)), desc=f"priors {spec.name}", unit="frame", disable=not progress):
        try:
            rows.append(detect_prior(reader.load_depth(i), spec, name=reader.names[i]))
        except NoPriorError:
            if own is None:
                raise
            rows.append(np.asarray(own[i], np.float64))
            kept.append(reader.names[i])
    return np.array(rows, dtype=np.float64).reshape(len(reader), 3 if spec.kind == "hand" else 4), kept
