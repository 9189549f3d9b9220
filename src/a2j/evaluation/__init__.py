"""Evaluation: metrics (pure NumPy), prediction file formats, per-dataset protocols, reports.

``a2j.evaluation.tables`` (text results), ``a2j.evaluation.figures`` (matplotlib) and
``a2j.evaluation.report`` (``a2j compare``) are imported on demand, not here.
"""

from __future__ import annotations

from a2j.evaluation import metrics
from a2j.evaluation.predictions import (
    Keypoints,
    read_a2j_predictions,
    read_hands2017,
    read_keypoints,
    read_keypoints_mat,
    read_uvd_txt,
    write_a2j_predictions,
    write_hands2017,
    write_result_uvd_mat,
    write_uvd_txt,
)
from a2j.evaluation.protocol import evaluate, evaluate_files, load_uvd

__all__ = [
    "metrics",
    "Keypoints",
    "evaluate",
    "evaluate_files",
    "load_uvd",
    "read_keypoints",
    "read_uvd_txt",
    "write_uvd_txt",
    "read_hands2017",
    "write_hands2017",
    "read_keypoints_mat",
    "write_result_uvd_mat",
    "read_a2j_predictions",
    "write_a2j_predictions",
]
