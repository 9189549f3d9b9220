"""Background planes of a depth frame: floors, walls and tables, found so that the automatic
priors (:mod:`a2j.data.priors`) can look past them.

A plane seen through a pinhole camera has an inverse depth that is linear in the pixel
coordinates, ``1/d = a u + b v + c``, whatever the intrinsics and the depth unit: the fit needs
neither, so it serves 8-bit 2D data (K2HPD) as well as millimetres and metres. Tolerances are
relative (a fraction of the depth) for the same reason.

Planes are found by a small, seeded (hence deterministic) RANSAC over a grid sample of the
valid pixels, evaluated for all hypotheses at once, and kept only when they look like the
background of a scene:

* large: at least ``min_share`` of the valid pixels lie on it;
* seen from the front: almost nothing lies behind it (an opaque surface hides what is behind
  it), while something does lie in front of it (the foreground the caller is looking for);
* reaching the frame's edge: its pixels cover at least a quarter of the band along one image
  side (floors, walls and tables run out of the frame; a person or a hand in it, or a forearm
  leaving it, does not).

Up to ``max_planes`` are peeled off one after the other.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["smooth_depth", "fit_background_planes", "plane_pixels", "background_mask"]

# Defaults, as fractions (unit-free): tolerance of "on the plane" relative to the depth; share of
# the valid pixels a background plane needs; share allowed behind it (sensor noise at long range);
# share that must lie in front of it; share of an image side's band it must cover.
PLANE_TOL = 0.03
MIN_SHARE = 0.03
MAX_BEHIND = 0.015
MIN_FRONT = 0.01
MIN_EDGE_COVER = 0.25


def smooth_depth(depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W) float32: the 5x5 median of the depth (holes counting as 0), the raw depth where the
    median falls in a hole. Used to decide which pixels lie on a plane: the median removes most
    sensor noise but keeps depth edges."""
    raw = np.where(valid, depth, 0).astype(np.float32)
    med = cv2.medianBlur(raw, 5)
    return np.where(valid & (med > 0), med, raw)


def _normalised_uv(u: np.ndarray, v: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N,) u, v -> (N, 3) design rows (u', v', 1) with u', v' in [-0.5, 0.5] (well conditioned)."""
    return np.stack([(u - width / 2) / width, (v - height / 2) / height, np.ones(len(u))], axis=1)


def fit_background_planes(
    smooth: np.ndarray,
    valid: np.ndarray,
    *,
    tol: float = PLANE_TOL,
    min_share: float = MIN_SHARE,
    max_planes: int = 3,
    samples: int = 2000,
    hypotheses: int = 64,
    seed: int = 0,
) -> np.ndarray:
    """(H, W) smoothed depth and valid mask -> (P, 3) planes (a, b, c), P <= ``max_planes``.

    A plane predicts ``1/d = a u' + b v' + c`` with ``u' = (u - W/2) / W``, ``v' = (v - H/2) / H``
    (see :func:`plane_pixels`). Each round draws ``hypotheses`` triples of the still unexplained
    sample pixels, keeps those that look like background (module docstring) and takes the one with
    most pixels, refined by least squares on them.
    """
    H, W = smooth.shape
    ok = valid & (smooth > 0)
    count = int(ok.sum())
    if count < 10:
        return np.zeros((0, 3))
    stride = max(1, int(np.sqrt(count / samples)))
    vs, us = np.nonzero(ok[::stride, ::stride])
    vs, us = vs * stride, us * stride
    d = smooth[vs, us].astype(np.float64)
    scale = float(np.median(d))
    d_rel = d / scale                                   # unit-free: planes fitted to scale / d
    X = _normalised_uv(us.astype(np.float64), vs.astype(np.float64), W, H)
    q = 1.0 / d_rel
    X32, d32 = X.astype(np.float32), d_rel.astype(np.float32)
    n = len(d)
    band = max(2 * stride, 0.03 * min(W, H))
    sides = np.stack([us < band, us >= W - band, vs < band, vs >= H - band], axis=1).astype(np.float32)  # (n, 4)
    # grid positions per band, valid or not: a hand alone in the frame (MSRA) does not cover a side
    gu, gv = np.arange(0, W, stride), np.arange(0, H, stride)
    side_counts = np.array([(gu < band).sum() * len(gv), (gu >= W - band).sum() * len(gv),
                            (gv < band).sum() * len(gu), (gv >= H - band).sum() * len(gu)], dtype=np.float32)
    side_counts = np.maximum(side_counts, 1.0)
    rng = np.random.default_rng(seed)
    alive = np.ones(n, dtype=bool)                      # not yet on an accepted plane
    planes = []
    for _ in range(max_planes):
        idx = np.flatnonzero(alive)
        if len(idx) < max(3, min_share * n):
            break
        tri = idx[rng.integers(0, len(idx), size=(hypotheses, 3))]
        A = X[tri]                                      # (M, 3, 3)
        solvable = np.abs(np.linalg.det(A)) > 1e-9
        if not solvable.any():
            break
        P = np.linalg.solve(A[solvable], q[tri[solvable]][..., None])[..., 0]  # (M, 3)
        # relative residual: > 0 nearer than the plane (also where the plane lies behind the camera);
        # float32 is ample for a 3 % tolerance, and twice as fast over M x n
        r = 1.0 - (P.astype(np.float32) @ X32.T) * d32[None]                   # (M, n)
        on = (np.abs(r) <= tol) & alive[None]
        n_on = np.count_nonzero(on, axis=1)
        front = np.count_nonzero(r > tol, axis=1)
        behind = np.count_nonzero(r < -tol, axis=1)
        cover = (on.astype(np.float32) @ sides) / side_counts                   # (M, 4)
        background = ((n_on >= min_share * n) & (front >= MIN_FRONT * n) & (behind <= MAX_BEHIND * n)
                      & (behind <= 0.1 * n_on) & (cover.max(axis=1) >= MIN_EDGE_COVER))
        if not background.any():
            break
        best = int(np.argmax(np.where(background, n_on, -1)))
        members = np.flatnonzero(on[best])
        coef, *_ = np.linalg.lstsq(X[members], q[members], rcond=None)
        alive &= np.abs(1.0 - (X @ coef) * d_rel) > tol
        planes.append(coef / scale)                     # back to 1 / depth unit
    return np.array(planes).reshape(-1, 3)


def plane_pixels(
    depth: np.ndarray, smooth: np.ndarray, valid: np.ndarray, planes: np.ndarray, *, tol: float = PLANE_TOL
) -> np.ndarray:
    """(H, W) bool: pixels on one of ``planes`` (P, 3).

    On a plane means: the smoothed or the raw depth within ``tol`` (relative) of it (the median
    removes noise, the raw depth keeps the plane's pixels next to an object, whose median the object
    pulls away), and the raw depth not clearly in front of it (more than 4 ``tol``) -- so the rim of
    an object in front of a wall, where the median already reads the wall, stays with the object.
    """
    H, W = depth.shape
    on = np.zeros((H, W), dtype=bool)
    u = ((np.arange(W, dtype=np.float32) - W / 2) / W)[None, :]
    v = ((np.arange(H, dtype=np.float32) - H / 2) / H)[:, None]
    for a, b, c in planes.astype(np.float32):           # P <= 3 full-frame passes, float32 (ample for 3 %)
        q = a * u + (b * v + c)
        raw, med = 1.0 - q * depth, 1.0 - q * smooth
        on |= ((np.abs(med) <= tol) & (raw <= 4.0 * tol)) | ((np.abs(raw) <= tol) & (med > tol))
    return on & valid


def background_mask(depth: np.ndarray, valid: np.ndarray, *, smooth: np.ndarray | None = None,
                    tol: float = PLANE_TOL) -> tuple[np.ndarray, int]:
    """(H, W) depth and valid mask -> ((H, W) bool pixels on background planes, number of planes).

    ``smooth``: :func:`smooth_depth` of the frame when the caller has it already."""
    smooth = smooth_depth(depth, valid) if smooth is None else smooth
    planes = fit_background_planes(smooth, valid, tol=tol)
    if len(planes) == 0:
        return np.zeros(depth.shape, dtype=bool), 0
    return plane_pixels(depth, smooth, valid, planes, tol=tol), len(planes)
