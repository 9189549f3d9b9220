"""How far a low-precision backend moves the joints of a trained model, and the budget it must keep.

A change is measured against the same network in float32 on the same crops: per joint, the 3D
distance in mm (joints mapped from crop coordinates to the camera through each crop's box) and
the in-plane distance in crop pixels. The budget (``AccuracyBudget``) bounds the mean over all
joints and frames and the largest single-joint change; ``AccuracyBudgetError`` (a ValueError:
the request cannot be met with this file) is raised by exports that refuse a file over budget.
For 2D models (no metric depth) the budget is read in crop pixels.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from a2j.camera import uvd_to_xyz
from a2j.data.crop import crop_to_image
from a2j.data.specs import MM_PER_UNIT, DatasetSpec
from a2j.inference.evalset import EvalSet, mean_error_mm

__all__ = ["AccuracyBudget", "JointChange", "AccuracyBudgetError", "joint_change", "camera_mm"]



class AccuracyBudgetError(ValueError):
    """A low-precision model moves the joints by more than the budget allows."""


@dataclass(frozen=True)
class AccuracyBudget:
    mean_mm: float = 0.3        # mean joint change over all joints and frames
    joint_mm: float = 2.0       # largest change of any single joint in any frame

    def __post_init__(self) -> None:
        if not (self.mean_mm >= 0 and self.joint_mm >= 0):
            raise ValueError(f"accuracy budget must be >= 0 mm, got mean {self.mean_mm}, joint {self.joint_mm}")


@dataclass(frozen=True)
class JointChange:
    """Change of a backend's joints against float32 on the same crops; ``*_mm`` None without metric depth."""

    mean_mm: float | None
    max_joint_mm: float | None
    mean_px: float
    max_joint_px: float
    mean_error_mm: float | None = None        # the backend's error against the labels
    mean_error_delta_mm: float | None = None  # ... minus float32's

    def within(self, budget: AccuracyBudget) -> bool:
        mean, worst = (self.mean_mm, self.max_joint_mm) if self.mean_mm is not None else (self.mean_px,
                                                                                             self.max_joint_px)
        return mean <= budget.mean_mm and worst <= budget.joint_mm

    def describe(self) -> str:
        if self.mean_mm is None:
            return f"mean joint change {self.mean_px:.3f} crop px, largest {self.max_joint_px:.3f} px"
        return (f"mean joint change {self.mean_mm:.3f} mm ({self.mean_px:.3f} crop px), largest single joint "
                f"{self.max_joint_mm:.3f} mm ({self.max_joint_px:.3f} px)")

    def to_dict(self) -> dict:
        return {k: (None if v is None else round(float(v), 4)) for k, v in dataclasses.asdict(self).items()}


def camera_mm(joints: np.ndarray, evalset: EvalSet, spec: DatasetSpec,
              rows: np.ndarray | None = None) -> np.ndarray | None:
    """(N, K, 3) camera coordinates in mm of crop-coordinate ``joints`` (N, K, 3) of ``evalset``'s
    crops ``rows`` (default all); None for 2D models or data without metric depth."""
    if joints.shape[-1] != 3 or evalset.intrinsics is None or spec.depth_unit not in MM_PER_UNIT:
        return None
    boxes = evalset.rows if rows is None else evalset.rows[np.asarray(rows)]
    uvd = crop_to_image(np.asarray(joints, dtype=np.float64), boxes, spec.input_size)
    return uvd_to_xyz(uvd, evalset.intrinsics) * MM_PER_UNIT[spec.depth_unit]


def joint_change(joints: np.ndarray, reference: np.ndarray, evalset: EvalSet, spec: DatasetSpec) -> JointChange:
    """Change of ``joints`` (N, K, C) against ``reference`` (N, K, C, float32), both in crop coordinates."""
    joints, reference = np.asarray(joints, np.float64), np.asarray(reference, np.float64)
    px = np.linalg.norm(joints[..., :2] - reference[..., :2], axis=-1)
    a, b = camera_mm(joints, evalset, spec), camera_mm(reference, evalset, spec)
    mm = None if a is None else np.linalg.norm(a - b, axis=-1)
    error = mean_error_mm(evalset, joints, spec)
    ref_error = mean_error_mm(evalset, reference, spec)
    return JointChange(
        mean_mm=None if mm is None else float(mm.mean()), max_joint_mm=None if mm is None else float(mm.max()),
        mean_px=float(px.mean()), max_joint_px=float(px.max()), mean_error_mm=error,
        mean_error_delta_mm=None if error is None else error - ref_error,
    )
