"""The accuracy rule a low-precision file must keep, and how far it moves a trained model's joints.

A low-precision copy (bf16, int8, mixed int8/float) is judged against the float32 network it came
from, on the same crops:

- **with labels** (metric ground truth): its mean 3D error may grow by at most
  ``AccuracyRule.mean_increase_mm`` (0.3 mm) and the 95th percentile of its per-joint errors (all
  joints of all frames) by at most ``p95_increase_mm`` (1 mm). This is what a user feels: the
  error distribution against the truth. One joint of one frame moving by centimetres, which every
  int8 file does somewhere (peaked anchor weights flip between neighbours), is not a refusal;
- **without labels** (2D models, unlabelled data): the joint change against float32 itself, its
  mean within ``mean_change`` and its 95th percentile within ``p95_change`` (mm, or crop pixels
  for 2D models). Never the single largest joint.

Judge on at least ``a2j.runtime.registry.RULE_FRAMES`` (400) frames: on 200 the p95 moves by about ±0.5 mm from small
changes. ``AccuracyRuleError`` (a ValueError: this file cannot meet the rule) is raised by exports
that refuse a file; its message names the figure that refused it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from a2j.camera import uvd_to_xyz
from a2j.codec import A2JCodec
from a2j.data.specs import MM_PER_UNIT, DatasetSpec
from a2j.runtime.evalset import EvalSet

__all__ = ["AccuracyRule", "JointChange", "AccuracyRuleError", "joint_change", "camera_mm"]



class AccuracyRuleError(ValueError):
    """A low-precision model breaks the accuracy rule."""


@dataclass(frozen=True)
class AccuracyRule:
    """Limits in mm (crop px for 2D models). ``*_increase_mm`` apply with labels (error against the
    truth, minus float32's), ``*_change`` without (joint change against float32)."""

    mean_increase_mm: float = 0.3
    p95_increase_mm: float = 1.0
    # Without labels the change itself is judged. On the demo's model (29 mm error) int8 files that
    # keep the labelled limits move joints by 2.7-3.4 mm mean, 9 mm p95: the change grows the error
    # only in quadrature, so a change budget as tight as the error budget would refuse them all.
    mean_change: float = 3.0
    p95_change: float = 10.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and value >= 0 and np.isfinite(value)):
                raise ValueError(f"accuracy rule: {f.name} must be a finite number >= 0, got {value!r}")

    def refusal(self, change: JointChange) -> str | None:
        """None when ``change`` keeps the rule, else the figure that breaks it, e.g.
        ``"p95 joint error +1.44 mm > +1 mm"``."""
        if change.mean_error_delta_mm is not None and change.p95_error_delta_mm is not None:
            checks = (("mean 3D error", change.mean_error_delta_mm, self.mean_increase_mm, "+"),
                      ("p95 joint error", change.p95_error_delta_mm, self.p95_increase_mm, "+"))
            unit = "mm"
        else:
            metric = change.mean_mm is not None
            unit = "mm" if metric else "crop px"
            checks = (("mean joint change", change.mean_mm if metric else change.mean_px, self.mean_change, ""),
                      ("p95 joint change", change.p95_mm if metric else change.p95_px, self.p95_change, ""))
        for name, value, limit, sign in checks:
            if not value <= limit:  # NaN too
                return f"{name} {value:{sign}.3f} {unit} > {sign}{limit:g} {unit}"
        return None

    def within(self, change: JointChange) -> bool:
        return self.refusal(change) is None

    def describe(self, labelled: bool) -> str:
        if labelled:
            return (f"mean 3D error +{self.mean_increase_mm:g} mm, p95 joint error +{self.p95_increase_mm:g} mm "
                    "against the labels, vs float32")
        return f"mean joint change {self.mean_change:g}, p95 {self.p95_change:g} (mm; crop px in 2D), vs float32"


@dataclass(frozen=True)
class JointChange:
    """A backend's joints against float32's on the same crops: the change (``*_mm`` None without metric
    depth; ``max_*`` for information, never judged) and, with labels, its error and error growth."""

    frames: int
    mean_mm: float | None
    p95_mm: float | None
    max_joint_mm: float | None
    mean_px: float
    p95_px: float
    max_joint_px: float
    mean_error_mm: float | None = None        # the backend's mean 3D error against the labels
    mean_error_delta_mm: float | None = None  # ... minus float32's
    p95_error_mm: float | None = None         # 95th percentile of its per-joint errors
    p95_error_delta_mm: float | None = None   # ... minus float32's

    @property
    def labelled(self) -> bool:
        return self.mean_error_delta_mm is not None

    def describe(self) -> str:
        if self.mean_mm is None:
            return (f"joint change mean {self.mean_px:.3f} crop px, p95 {self.p95_px:.3f} px, largest "
                    f"{self.max_joint_px:.3f} px, {self.frames} frames")
        text = (f"joint change mean {self.mean_mm:.3f} mm, p95 {self.p95_mm:.3f} mm, largest {self.max_joint_mm:.1f}"
                f" mm")
        if self.labelled:
            text += (f"; error vs labels {self.mean_error_mm:.2f} mm ({self.mean_error_delta_mm:+.3f}), p95 "
                     f"{self.p95_error_mm:.2f} mm ({self.p95_error_delta_mm:+.3f})")
        return text + f", {self.frames} frames"

    def to_dict(self) -> dict:
        return {k: (v if v is None or isinstance(v, int) else round(float(v), 4))
                for k, v in dataclasses.asdict(self).items()}


def camera_mm(joints: np.ndarray, evalset: EvalSet, spec: DatasetSpec,
              rows: np.ndarray | None = None) -> np.ndarray | None:
    """(N, K, 3) camera coordinates in mm of crop-coordinate ``joints`` (N, K, 3) of ``evalset``'s
    crops ``rows`` (default all); None for 2D models or data without metric depth."""
    if joints.shape[-1] != 3 or evalset.intrinsics is None or spec.depth_unit not in MM_PER_UNIT:
        return None
    boxes = evalset.rows if rows is None else evalset.rows[np.asarray(rows)]
    uvd = A2JCodec(spec.input_size).decode(joints, boxes)
    return uvd_to_xyz(uvd, evalset.intrinsics) * MM_PER_UNIT[spec.depth_unit]


def _errors_mm(xyz_mm: np.ndarray | None, evalset: EvalSet, spec: DatasetSpec) -> np.ndarray | None:
    """(N, K) per-joint 3D errors (mm) against the labels, over the labelled joints (NaN elsewhere)."""
    if xyz_mm is None or evalset.joints_xyz is None:
        return None
    return np.linalg.norm(xyz_mm - evalset.joints_xyz * MM_PER_UNIT[spec.depth_unit], axis=-1)


def joint_change(joints: np.ndarray, reference: np.ndarray, evalset: EvalSet, spec: DatasetSpec) -> JointChange:
    """Change of ``joints`` (N, K, C) against ``reference`` (N, K, C, float32), both in crop coordinates
    of ``evalset``'s crops, and (with labels) the growth of the error against them."""
    joints, reference = np.asarray(joints, np.float64), np.asarray(reference, np.float64)
    px = np.linalg.norm(joints[..., :2] - reference[..., :2], axis=-1)
    a, b = camera_mm(joints, evalset, spec), camera_mm(reference, evalset, spec)
    mm = None if a is None else np.linalg.norm(a - b, axis=-1)
    err, ref_err = _errors_mm(a, evalset, spec), _errors_mm(b, evalset, spec)
    stats: dict[str, float | None] = {}
    if err is not None:
        mean, ref_mean = float(np.nanmean(err)), float(np.nanmean(ref_err))
        p95, ref_p95 = float(np.nanpercentile(err, 95)), float(np.nanpercentile(ref_err, 95))
        stats = {"mean_error_mm": mean, "mean_error_delta_mm": mean - ref_mean,
                 "p95_error_mm": p95, "p95_error_delta_mm": p95 - ref_p95}
    return JointChange(
        frames=int(len(joints)),
        mean_mm=None if mm is None else float(mm.mean()), p95_mm=None if mm is None else float(np.percentile(mm, 95)),
        max_joint_mm=None if mm is None else float(mm.max()),
        mean_px=float(px.mean()), p95_px=float(np.percentile(px, 95)), max_joint_px=float(px.max()), **stats,
    )
