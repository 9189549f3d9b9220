"""Depth-sensor imperfections applied to a clean rendered depth map: range limits,
depth-dependent Gaussian noise, missing pixels at depth edges and random dropout/blobs.

Structured-light and time-of-flight cameras lose pixels where the surface jumps (edges,
shadows) and at random; their noise grows roughly with the square of the distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["SensorModel", "apply_sensor"]


@dataclass(frozen=True)
class SensorModel:
    """Noise sigma = ``noise_mm + noise_quad * (z / 1000 mm)^2`` (mm); pixels outside
    [``min_range_mm``, ``max_range_mm``] read 0."""

    min_range_mm: float = 150.0
    max_range_mm: float = 5000.0
    noise_mm: float = 0.6
    noise_quad: float = 1.5
    edge_jump_mm: float = 25.0      # neighbour difference that marks a depth edge
    edge_drop: float = 0.6          # probability an edge pixel reads 0
    dropout: float = 0.004          # probability any pixel reads 0
    blobs: int = 2                  # up to this many small elliptic holes per frame
    blob_radius_px: float = 6.0


def _edges(depth: np.ndarray, jump: float) -> np.ndarray:
    """Bool (H, W): pixels whose 3x3 neighbourhood spans more than ``jump`` in depth
    (no-hit pixels count as very far)."""
    d = np.where(np.isfinite(depth), depth, 1e6).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    return (cv2.dilate(d, kernel) - cv2.erode(d, kernel)) > jump


def apply_sensor(depth: np.ndarray, sensor: SensorModel, rng: np.random.Generator,
                 scale: float = 1.0) -> np.ndarray:
    """Noisy (H, W) float32 depth from a clean (H, W) depth (``inf`` = no hit), 0 = no measurement.

    ``scale`` converts the depth's units to mm (the sensor constants are in mm)."""
    z = depth.astype(np.float32) * np.float32(scale)
    valid = (z >= sensor.min_range_mm) & (z <= sensor.max_range_mm)  # False for inf
    zv = np.where(valid, z, np.float32(0.0))
    sigma = np.float32(sensor.noise_mm) + np.float32(sensor.noise_quad * 1e-6) * (zv * zv)
    noisy = zv + rng.standard_normal(zv.shape, dtype=np.float32) * sigma
    u = rng.random(zv.shape, dtype=np.float32)
    holes = u < sensor.dropout
    if sensor.edge_drop > 0:
        holes |= _edges(np.where(valid, z, np.inf), sensor.edge_jump_mm) & (u < sensor.dropout + sensor.edge_drop)
    n_blobs = int(rng.integers(0, sensor.blobs + 1)) if sensor.blobs > 0 else 0
    if n_blobs:
        mask = np.zeros(zv.shape, dtype=np.uint8)
        h, w = zv.shape
        for _ in range(n_blobs):
            cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
            ax = max(1, int(sensor.blob_radius_px * rng.uniform(0.3, 1.0)))
            ay = max(1, int(sensor.blob_radius_px * rng.uniform(0.3, 1.0)))
            cv2.ellipse(mask, (cx, cy), (ax, ay), float(rng.uniform(0, 180)), 0, 360, 1, -1)
        holes |= mask.astype(bool)
    out_of_range = (noisy < sensor.min_range_mm) | (noisy > sensor.max_range_mm)  # a sensor reports none
    noisy[holes | ~valid | out_of_range] = 0.0
    if scale != 1.0:
        noisy /= np.float32(scale)
    return noisy
