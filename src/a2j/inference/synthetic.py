"""Synthetic inputs for the benchmark, the int8 calibration and the tests: no dataset needed.

- :func:`synthetic_crops`: normalised crops (N, 1, S, S) with a blob and finger-like bumps;
- :func:`synthetic_frame`: a full frame in a dataset's native size and depth unit with one
  object (a palm with fingers for hands, an upright ellipse "person" for bodies) and its prior.
"""

from __future__ import annotations

import numpy as np

from a2j.data.specs import DatasetSpec

__all__ = ["synthetic_crops", "synthetic_frame"]


def synthetic_crops(n: int, size: int, *, seed: int = 0) -> np.ndarray:
    """(n, 1, S, S) float32 crops resembling normalised depth crops (a blob with finger-like bumps).

    Values stay within about ±4 (normalised depth); the background is 0 like the far-plane
    fill of the crop. Used to calibrate int8 ranges and to compare backends when no data is given.
    """
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float32) / size
    crops = np.zeros((n, 1, size, size), dtype=np.float32)
    for i in range(n):
        cy, cx = rng.uniform(0.35, 0.65, size=2)
        r = rng.uniform(0.15, 0.3)
        dist = ((ys - cy) ** 2 + (xs - cx) ** 2) / r**2
        body = dist < 1.0
        depth = -2.0 * np.sqrt(np.clip(1.0 - dist, 0.0, 1.0))  # a sphere cap: nearer = more negative
        for _ in range(rng.integers(2, 6)):
            angle = rng.uniform(0, 2 * np.pi)
            length = rng.uniform(1.2, 2.0) * r
            t = np.clip(((xs - cx) * np.cos(angle) + (ys - cy) * np.sin(angle)) / length, 0, 1)
            px, py = cx + t * length * np.cos(angle), cy + t * length * np.sin(angle)
            finger = (xs - px) ** 2 + (ys - py) ** 2 < (0.05 * r / 0.2) ** 2
            depth = np.where(finger & ~body, -1.0 - t, depth)
            body = body | finger
        noise = rng.normal(0.0, 0.05, size=(size, size)).astype(np.float32)
        crops[i, 0] = np.where(body, depth + noise + rng.uniform(-0.5, 0.5), 0.0)
    return crops



# Object distance and size per depth unit (the unit says whether it is a hand or a body dataset):
# (distance, object half-size along v, in-unit), in the spec's depth unit.
_SCENE = {"mm": (450.0, 90.0), "m": (3.0, 0.85), "uint8": (110.0, None)}


def synthetic_frame(spec: DatasetSpec, *, seed: int = 0, background: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One (H, W) float32 frame in ``spec.depth_unit`` with an object near the image centre.

    Returns ``(depth, center (3,) u, v, d, box (4,) x0, y0, x1, y1)``. ``background`` adds a
    far wall (hands: 400 mm behind the hand) so that priors must separate the object from it.
    """
    rng = np.random.default_rng(seed)
    w, h = spec.image_size
    distance, half = _SCENE[spec.depth_unit]
    distance *= rng.uniform(0.9, 1.1)
    fy = abs(spec.intrinsics.fy) if spec.intrinsics is not None else h  # 2D data: size in pixels
    half_px = (half * fy / distance) if half is not None else 0.3 * h
    cu = w / 2 + rng.uniform(-0.1, 0.1) * w
    cv = h / 2 + rng.uniform(-0.1, 0.1) * h
    vs, us = np.mgrid[0:h, 0:w].astype(np.float32)
    depth = np.zeros((h, w), dtype=np.float32)
    if spec.kind == "hand":
        palm = ((us - cu) / (0.6 * half_px)) ** 2 + ((vs - cv) / (0.6 * half_px)) ** 2
        mask = palm < 1.0
        for k in range(5):
            angle = np.deg2rad(-150 + 30 * k + rng.uniform(-8, 8))
            t = ((us - cu) * np.cos(angle) + (vs - cv) * np.sin(angle)) / half_px
            t = np.clip(t, 0.0, 1.0)
            px, py = cu + t * half_px * np.cos(angle), cv + t * half_px * np.sin(angle)
            mask |= (us - px) ** 2 + (vs - py) ** 2 < (0.09 * half_px) ** 2
        relief = 0.1 * (half if half is not None else 30.0)
        depth[mask] = distance - relief * np.sqrt(np.clip(1.0 - palm[mask], 0.0, 1.0))
        box_half = (half_px, half_px)
    else:
        ellipse = ((us - cu) / (0.35 * half_px)) ** 2 + ((vs - cv) / half_px) ** 2
        mask = ellipse < 1.0
        depth[mask] = distance - 0.05 * distance * np.sqrt(1.0 - ellipse[mask])
        box_half = (0.35 * half_px, half_px)
    if background and spec.kind == "hand":
        depth[~mask] = distance + 400.0  # hand datasets are in mm
    if spec.depth_unit == "uint8":
        depth = np.clip(np.round(depth), 0, 255)
    center = np.array([cu, cv, float(np.median(depth[mask]))], dtype=np.float64)
    box = np.array([cu - box_half[0], cv - box_half[1], cu + box_half[0], cv + box_half[1]], dtype=np.float64)
    return depth.astype(np.float32), center, box
