"""Pure metrics of a per-joint confidence: does a less confident joint err more?

``confidence`` (N, K) higher = more trusted; ``error`` (N, K) the joint's error (mm, or px in 2D);
``mask`` (N, K) bool, the joints that count (labelled, in frames with a hand); None: all.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

__all__ = ["confidence_figures", "LEAST_CONFIDENT"]

#: The share of joints, least confident first, whose error is compared with the rest's.
LEAST_CONFIDENT = 0.1


def _flat(confidence: np.ndarray, error: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    confidence, error = np.asarray(confidence, np.float64), np.asarray(error, np.float64)
    if confidence.shape != error.shape:
        raise ValueError(f"confidence: shape {confidence.shape} does not match the errors' {error.shape}")
    keep = np.ones(error.shape, bool) if mask is None else np.asarray(mask, bool)
    if keep.shape != error.shape:
        raise ValueError(f"confidence: mask shape {keep.shape} does not match the errors' {error.shape}")
    c, e = confidence[keep], error[keep]
    if not (np.isfinite(c).all() and np.isfinite(e).all()):
        raise ValueError("confidence: the confidences and errors must be finite where the mask keeps them")
    if c.size < 10:
        raise ValueError(f"confidence: {c.size} joints are too few to judge a confidence (at least 10)")
    return c, e


def confidence_figures(confidence: np.ndarray, error: np.ndarray, *, mask: np.ndarray | None = None,
                       share: float = LEAST_CONFIDENT) -> dict[str, float]:
    """``spearman``: the rank correlation of confidence and error over every kept joint (negative when
    a less confident joint errs more; 0 for a confidence that says nothing); ``spearman_within_joint``:
    its mean over the joint indices (how well it ranks one joint's frames, apart from some joints
    being harder than others); ``least_confident_error`` and ``rest_error``: the mean error of the
    ``share`` least confident joints and of the others (ties broken by position, so a constant
    confidence gives two equal-on-average halves, not a lucky split)."""
    if not 0.0 < share < 1.0:
        raise ValueError(f"confidence: share must lie in (0, 1), got {share}")
    c, e = _flat(confidence, error, mask)
    rho = spearmanr(c, e).statistic if np.ptp(c) > 0 and np.ptp(e) > 0 else 0.0  # a constant says nothing
    order = np.argsort(c, kind="stable")
    low = max(1, int(round(share * c.size)))
    per_joint = []
    full_c, full_e = np.asarray(confidence, np.float64), np.asarray(error, np.float64)
    keep = np.ones(full_e.shape, bool) if mask is None else np.asarray(mask, bool)
    for j in range(full_e.shape[1]):
        cj, ej = full_c[keep[:, j], j], full_e[keep[:, j], j]
        if cj.size >= 3 and np.ptp(cj) > 0 and np.ptp(ej) > 0:
            per_joint.append(spearmanr(cj, ej).statistic)
    return {"spearman": float(rho),
            "spearman_within_joint": float(np.mean(per_joint)) if per_joint else 0.0,
            "least_confident_error": float(e[order[:low]].mean()), "rest_error": float(e[order[low:]].mean()),
            "share": float(share), "joints": int(c.size)}
