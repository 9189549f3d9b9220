"""Pure metrics of a presence score: how well it tells frames with a hand (person) from frames without.

``score`` (N,) higher = more likely a hand; ``label`` (N,) bool, True where there is one. Ties count
half (the Mann-Whitney form of the ROC AUC), so a constant score gives 0.5, not a lucky 1.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata

__all__ = ["roc_auc", "fpr_at_recall", "threshold_at_recall"]


def _check(score: np.ndarray, label: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    score, label = np.asarray(score, dtype=np.float64).reshape(-1), np.asarray(label, dtype=bool).reshape(-1)
    if score.shape != label.shape:
        raise ValueError(f"presence: {score.shape[0]} scores for {label.shape[0]} labels")
    if not np.isfinite(score).all():
        raise ValueError("presence: the scores must be finite (a model without a presence head has none)")
    if label.all() or not label.any():
        raise ValueError("presence: the frames must hold both kinds, with and without a hand")
    return score, label


def roc_auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve: the chance that a frame with a hand scores above one without."""
    score, label = _check(score, label)
    ranks = rankdata(score)  # average ranks: ties count half
    pos = int(label.sum())
    neg = label.size - pos
    return float((ranks[label].sum() - pos * (pos + 1) / 2.0) / (pos * neg))


def threshold_at_recall(score: np.ndarray, label: np.ndarray, recall: float = 0.99) -> float:
    """The highest threshold t with at least ``recall`` of the hand frames at ``score >= t``."""
    score, label = _check(score, label)
    if not 0.0 < recall <= 1.0:
        raise ValueError(f"presence: recall must lie in (0, 1], got {recall}")
    positives = np.sort(score[label])[::-1]
    keep = int(np.ceil(recall * len(positives) - 1e-9))  # hand frames that must pass
    return float(positives[max(keep, 1) - 1])


def fpr_at_recall(score: np.ndarray, label: np.ndarray, recall: float = 0.99) -> float:
    """The share of frames without a hand that pass the threshold keeping ``recall`` of the hand frames."""
    t = threshold_at_recall(score, label, recall)
    score, label = _check(score, label)
    return float((score[~label] >= t).mean())
