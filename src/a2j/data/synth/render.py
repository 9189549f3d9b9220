"""Z-buffer depth renderer: exact ray casting of capsules, spheres and planes through pinhole
intrinsics, evaluated only inside each primitive's projected bounding box.

Camera coordinates follow :mod:`a2j.camera` (signed focal lengths), so the ray through
pixel (u, v) is ``t * ((u - cx) / fx, (v - cy) / fy, 1)`` and ``t`` *is* the depth z.
Pixel (u, v) = (column, row) has its centre at integer coordinates, as in the datasets'
labels. Depth is returned in the units of the scene (the synthetic scenes use mm).
"""

from __future__ import annotations

import numpy as np

from a2j.camera import Intrinsics
from a2j.data.synth.geometry import Capsules

__all__ = ["DepthCanvas", "ray_sphere_depth", "ray_capsule_depth"]

_NEAR = 1e-6  # primitives must lie in front of the camera


def ray_sphere_depth(dx: np.ndarray, dy: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Depth of the first hit of rays ``(dx, dy, 1)`` on a sphere; ``inf`` where they miss.

    ``dx``, ``dy`` broadcast to (h, w); ``centre`` (3,). Solves |t d - c|^2 = r^2 for t."""
    dd = dx * dx + dy * dy + 1.0
    dc = dx * centre[0] + dy * centre[1] + centre[2]
    cc = float(centre @ centre) - radius * radius
    disc = dc * dc - dd * cc
    hit = disc >= 0.0
    t = (dc - np.sqrt(np.where(hit, disc, 0.0))) / dd
    return np.where(hit & (t > 0.0), t, np.inf)


def ray_capsule_depth(dx: np.ndarray, dy: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """Depth of the first hit of rays ``(dx, dy, 1)`` on the capsule a–b of ``radius``; ``inf`` on a miss.

    The capsule is the union of the finite cylinder and its two end spheres, so its first hit
    is the nearest of the three first hits (the cylinder's counted only where its axial
    coordinate lies on the segment). ``dx``, ``dy`` broadcast to (h, w)."""
    t = np.minimum(ray_sphere_depth(dx, dy, a, radius), ray_sphere_depth(dx, dy, b, radius))
    ba = b - a
    length = float(np.linalg.norm(ba))
    if length < 1e-9:
        return t
    u = ba / length
    a_perp = a - (a @ u) * u                      # a's component orthogonal to the axis
    du = dx * u[0] + dy * u[1] + u[2]             # d . u
    dd_perp = dx * dx + dy * dy + 1.0 - du * du   # |d_perp|^2 (0 only for rays parallel to the axis)
    da = dx * a_perp[0] + dy * a_perp[1] + a_perp[2]  # d_perp . a_perp == d . a_perp
    c = float(a_perp @ a_perp) - radius * radius
    disc = da * da - dd_perp * c
    ok = (disc >= 0.0) & (dd_perp > 1e-12)
    safe = np.where(ok, dd_perp, 1.0)
    t_cyl = (da - np.sqrt(np.where(ok, disc, 0.0))) / safe
    s = (t_cyl * du - float(a @ u)) / length      # axial position of the hit, 0..1 on the segment
    ok &= (s >= 0.0) & (s <= 1.0) & (t_cyl > 0.0)
    return np.where(ok, np.minimum(t, t_cyl), t)


class DepthCanvas:
    """A z-buffer (H, W) with a label buffer; draw planes and capsules, then read ``depth``.

    ``depth`` holds ``inf`` where nothing was hit (turned into 0 = no measurement by the
    sensor model); ``label`` holds the label of the nearest primitive, ``background_label``
    elsewhere."""

    def __init__(self, intrinsics: Intrinsics, size: tuple[int, int], background_label: int = -1) -> None:
        self.intrinsics = intrinsics
        self.width, self.height = int(size[0]), int(size[1])
        # Per-column and per-row ray slopes; broadcasting them avoids (H, W) meshgrids.
        self.dx = (np.arange(self.width, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
        self.dy = (np.arange(self.height, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
        # float32 z-buffer: ample for mm-scale depth, and half the memory traffic of float64.
        self.depth = np.full((self.height, self.width), np.inf, dtype=np.float32)
        self.label = np.full((self.height, self.width), background_label, dtype=np.int16)

    def _write(self, v0: int, v1: int, u0: int, u1: int, t: np.ndarray, label: int) -> None:
        zb = self.depth[v0:v1, u0:u1]
        closer = t < zb
        zb[closer] = t[closer]
        self.label[v0:v1, u0:u1][closer] = label

    def draw_plane(self, point: np.ndarray, normal: np.ndarray, label: int, max_depth: float = np.inf) -> None:
        """The infinite plane through ``point`` (3,) with ``normal`` (3,), hits beyond ``max_depth`` dropped."""
        normal = np.asarray(normal, dtype=np.float64)
        h = float(normal @ np.asarray(point, dtype=np.float64))
        # A plane covers the whole frame: float32 keeps this full-frame pass cheap.
        dx = self.dx.astype(np.float32)[None, :]
        dy = self.dy.astype(np.float32)[:, None]
        nd = np.float32(normal[0]) * dx + np.float32(normal[1]) * dy + np.float32(normal[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32(h) / nd
        t[~((t > 0.0) & (t < max_depth))] = np.inf
        self._write(0, self.height, 0, self.width, t, label)

    def _bbox(self, a: np.ndarray, b: np.ndarray, r: float) -> tuple[int, int, int, int] | None:
        """Pixel box (u0, u1, v0, v1), end-exclusive, holding the projection of the capsule's
        3D bounding box; None when off-screen or crossing the camera plane."""
        lo = np.minimum(a, b) - r
        hi = np.maximum(a, b) + r
        if lo[2] <= _NEAR:
            return None
        intr = self.intrinsics
        # u = fx x / z + cx is monotone in x for fixed z and in z for fixed x: the extremes of
        # the box's projection are at its corners.
        xs = np.array([lo[0], hi[0]])[:, None]
        ys = np.array([lo[1], hi[1]])[:, None]
        zs = np.array([lo[2], hi[2]])[None, :]
        us = intr.fx * xs / zs + intr.cx
        vs = intr.fy * ys / zs + intr.cy
        u0 = max(int(np.floor(us.min())), 0)
        u1 = min(int(np.ceil(us.max())) + 1, self.width)
        v0 = max(int(np.floor(vs.min())), 0)
        v1 = min(int(np.ceil(vs.max())) + 1, self.height)
        if u0 >= u1 or v0 >= v1:
            return None
        return u0, u1, v0, v1

    def draw_capsules(self, capsules: Capsules, cull: bool = True) -> None:
        """Rasterise P capsules (one vectorised ray cast per primitive, inside its box).

        ``cull=False`` casts every primitive over the whole frame: the same image, slower (the
        benchmark's baseline and a check that the boxes are conservative)."""
        for a, b, r, lab in zip(capsules.a, capsules.b, capsules.radius, capsules.label, strict=True):
            box = self._bbox(a, b, float(r)) if cull else (0, self.width, 0, self.height)
            if box is None:
                continue
            u0, u1, v0, v1 = box
            dx = self.dx[None, u0:u1]
            dy = self.dy[v0:v1, None]
            t = ray_capsule_depth(dx, dy, a, b, float(r))
            self._write(v0, v1, u0, u1, t, int(lab))
