"""Pose-estimation metrics as pure NumPy functions (no files, no dataset lookups).

Shapes: N frames, K joints, C coordinates (2 or 3), T thresholds, R PDJ ratios.
Every function works in float64 so that published numbers reproduce to the last digit.

``mask`` (N, K) bool (mmpose's convention): False marks a joint without ground truth; it is
left out of every average. A frame without any valid joint counts for nothing (the success rate
skips it), and a per-joint value without any valid frame is NaN. No mask: every joint counts.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "SUCCESS_THRESHOLDS_MM",
    "PDJ_RATIOS",
    "joint_errors",
    "mean_error",
    "per_joint_error",
    "success_rate",
    "joint_accuracy",
    "itop_map",
    "group_mean",
    "torso_diameter",
    "pdj",
]

# Fig. 8 of the paper: success rate for maximum-joint-error thresholds 0..80 mm.
SUCCESS_THRESHOLDS_MM = np.arange(0.0, 81.0, 1.0)
# Table 5 of the paper (K2HPD).
PDJ_RATIOS = (0.05, 0.10, 0.15, 0.20)


def joint_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean distance per joint. ``pred``, ``gt`` (N, K, C) -> (N, K), in the inputs' unit."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction shape {pred.shape} does not match ground-truth shape {gt.shape}")
    if pred.ndim != 3:
        raise ValueError(f"expected (N, K, C) joint arrays, got shape {pred.shape}")
    return np.linalg.norm(pred - gt, axis=-1)


def _mask(errors: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    if mask is None:
        return np.ones(np.shape(errors), bool)
    m = np.asarray(mask, dtype=bool)
    if m.shape != np.shape(errors):
        raise ValueError(f"mask shape {m.shape} does not match errors {np.shape(errors)} (expected (N, K))")
    return m


def _masked_mean(values: np.ndarray, m: np.ndarray, axis: int | tuple[int, ...] | None) -> np.ndarray:
    count = m.sum(axis=axis)
    total = np.where(m, values, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def mean_error(errors: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean over all (valid) joints of all frames. ``errors`` (N, K) -> scalar."""
    errors = np.asarray(errors, dtype=np.float64)
    return float(_masked_mean(errors, _mask(errors, mask), None))


def per_joint_error(errors: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Mean over the frames where the joint is valid. ``errors`` (N, K) -> (K,)."""
    errors = np.asarray(errors, dtype=np.float64)
    return _masked_mean(errors, _mask(errors, mask), 0)


def success_rate(errors: np.ndarray, thresholds: Sequence[float] | np.ndarray = SUCCESS_THRESHOLDS_MM,
                 mask: np.ndarray | None = None) -> np.ndarray:
    """Fraction of frames whose *maximum* (valid) joint error is <= t. ``errors`` (N, K) -> (T,) in [0, 1]."""
    errors = np.asarray(errors, dtype=np.float64)
    m = _mask(errors, mask)
    used = m.any(axis=1)
    worst = np.where(m, errors, -np.inf).max(axis=1)[used]  # (N_used,)
    t = np.asarray(thresholds, dtype=np.float64)
    if worst.size == 0:
        return np.full(t.shape, np.nan)
    return np.mean(worst[None, :] <= t[:, None], axis=1)


def joint_accuracy(errors: np.ndarray, threshold: float, mask: np.ndarray | None = None) -> np.ndarray:
    """Fraction of (valid) frames in which each joint's error is strictly below ``threshold``. (N, K) -> (K,)."""
    errors = np.asarray(errors, dtype=np.float64)
    return _masked_mean((errors < threshold).astype(np.float64), _mask(errors, mask), 0)


def itop_map(errors: np.ndarray, threshold: float, mask: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """ITOP's 10 cm rule. ``errors`` (N, K) in the unit of ``threshold`` (e.g. mm and 100).

    Returns the per-joint average precision (K,) and their mean (the paper's "mAP"), as fractions;
    joints without any valid frame are left out of the mean.
    """
    per_joint = joint_accuracy(errors, threshold, mask)
    finite = per_joint[np.isfinite(per_joint)]
    return per_joint, float(np.mean(finite)) if finite.size else float("nan")


def group_mean(values: np.ndarray, groups: Sequence[tuple[str, Sequence[int]]]) -> dict[str, float]:
    """Average per-joint ``values`` (K,) over named joint groups, e.g. ITOP's left/right pairs."""
    values = np.asarray(values, dtype=np.float64)
    return {name: float(np.mean(values[list(idx)])) for name, idx in groups}


def torso_diameter(gt: np.ndarray, first: Sequence[int], second: Sequence[int]) -> np.ndarray:
    """Distance between the mean of joints ``first`` and the mean of joints ``second``.

    ``gt`` (N, K, C) -> (N,). K2HPD: first = (1,), second = (9, 12).
    """
    gt = np.asarray(gt, dtype=np.float64)
    a = gt[:, list(first)].mean(axis=1)
    b = gt[:, list(second)].mean(axis=1)
    return np.linalg.norm(a - b, axis=-1)


def pdj(
    errors: np.ndarray, torso: np.ndarray, ratios: Sequence[float] = PDJ_RATIOS, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Percentage of Detected Joints: a joint counts when its error <= ratio x the frame's torso diameter.

    ``errors`` (N, K), ``torso`` (N,) in the same unit. Returns per-joint (R, K) and overall (R,)
    fractions; the overall value pools all (valid) joints of all frames.
    """
    errors = np.asarray(errors, dtype=np.float64)
    torso = np.asarray(torso, dtype=np.float64)
    if torso.shape != errors.shape[:1]:
        raise ValueError(f"torso diameters {torso.shape} do not match {errors.shape[0]} frames")
    r = np.asarray(ratios, dtype=np.float64)
    hit = (errors[None, :, :] <= r[:, None, None] * torso[None, :, None]).astype(np.float64)  # (R, N, K)
    m = np.broadcast_to(_mask(errors, mask)[None], hit.shape)
    return _masked_mean(hit, m, 1), _masked_mean(hit, m, (1, 2))
