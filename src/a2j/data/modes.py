"""Density modes of point sets, for the automatic priors (:mod:`a2j.data.priors`): a flat-kernel
mean-shift to a local mode, the mean of the points near a centre iterated until it settles, and the
outline length of a pixel set.

Shapes: N points; camera-space points (N, 3) in the depth unit.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["mean_shift", "settle", "boundary_length"]


def mean_shift(points: np.ndarray, weights: np.ndarray, start: np.ndarray, radius: float) -> np.ndarray:
    """(N, 3) points, (N,) weights, (3,) start -> (3,) the weighted mean of the points within ``radius``,
    iterated from ``start`` to a fixed point (a local mode of the point density)."""
    c = start
    # |p - c|² = |p|² - 2 p·c + |c|²: one matrix-vector product per step instead of a difference array
    # (-2 c: the same values as -2 (p·c), a power of two scales exactly)
    norms = np.einsum("ij,ij->i", points, points)
    r2 = radius * radius
    for _ in range(30):
        w = weights * (norms + points @ (-2.0 * c) + c @ c <= r2)
        total = w.sum()
        if total <= 0:
            break
        new = (w @ points) / total
        step = new - c
        c = new
        if math.sqrt(step @ step) < 0.5:
            break
    return c


def settle(xyz: np.ndarray, center: np.ndarray, radius: float, iterations: int) -> np.ndarray | None:
    """(N,) bool: the points of ``xyz`` (N, 3) within ``radius`` of the centre, after moving the centre
    (3,) to their mean until it settles (by < 0.1) or ``iterations`` times; None when none is near."""
    inside = None
    norms = np.einsum("ij,ij->i", xyz, xyz)  # |p - c|² = |p|² - 2 p·c + |c|², as in mean_shift
    for _ in range(max(iterations, 1)):
        near = norms - 2.0 * (xyz @ center) + center @ center <= radius * radius
        if not near.any():
            break
        inside = near
        new = (near @ xyz) / np.count_nonzero(near)  # a product, not a copy of the points: 15x faster
        moved = float(np.linalg.norm(new - center))
        center = new
        if moved < 0.1:
            break
    return inside


def boundary_length(us: np.ndarray, vs: np.ndarray) -> float:
    """Outer boundary length (px) of the pixel set (us, vs) (N,): contour lengths of its parts."""
    u0, v0 = int(us.min()), int(vs.min())
    mask = np.zeros((int(vs.max()) - v0 + 3, int(us.max()) - u0 + 3), np.uint8)
    mask[vs - v0 + 1, us - u0 + 1] = 1
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return float(sum(cv2.arcLength(c, True) for c in contours))
