"""``Prediction``: one frame's result of :class:`a2j.inference.predictor.Predictor` (one hand or body)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from a2j.camera import Intrinsics, uvd_to_xyz
from a2j.data.boxes import box_iou
from a2j.data.crop import CropInfo
from a2j.data.priors import box_from_joints, center_from_joints
from a2j.data.specs import DatasetSpec

__all__ = ["Prediction", "PRESENCE_THRESHOLD", "SAME_PERSON_IOU", "pose_centre", "one_object"]

#: The presence score at or above which a crop holds a hand (person); ``--presence-threshold``.
PRESENCE_THRESHOLD = 0.5
#: Two body poses (or boxes) whose image boxes overlap by this IoU or more are of one person.
SAME_PERSON_IOU = 0.3


@dataclass
class Prediction:
    """One frame's result.

    joints_uvd (K, 3): u, v image pixels + d in the model's depth unit ((K, 2) for 2D models);
    joints_xyz (K, 3) camera coordinates in the depth unit, None without intrinsics / in 2D;
    joints_crop (K, 3|2): the network's output in crop pixels + depth target;
    crop: the image box fed to the network; prior: the centre (3,) or box (4,) it came from;
    anchor_joint (M,), anchor_uv (M, 2) image px, anchor_weight (M,): the informative anchors of
    all joints (weight > threshold), M <= K / threshold; implausible: why the pose cannot be a
    hand/body in its crop (:mod:`a2j.inference.plausible`), None when it is plausible;
    presence: the presence head's probability that the crop holds a hand (person), None for a model
    without one (the authors' checkpoints: no score, never a made-up one); ``present`` compares it
    with ``presence_threshold``; mirrored: the network saw the crop mirrored left to right (a left
    hand, for a model of right hands: :meth:`Predictor.predict_hands`), the joints are mapped back;
    joint_confidence (K,): each joint's confidence in (0, 1], from how closely the anchors' votes for it
    agree (:func:`a2j.codec.joint_confidence`); None for a file exported before a2j gave it.
    """

    name: str
    joints_uvd: np.ndarray
    joints_xyz: np.ndarray | None
    joints_crop: np.ndarray
    crop: CropInfo
    prior: np.ndarray
    anchor_joint: np.ndarray
    anchor_uv: np.ndarray
    anchor_weight: np.ndarray
    threshold: float = 0.02
    implausible: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    presence: float | None = None
    presence_threshold: float = PRESENCE_THRESHOLD
    mirrored: bool = False
    joint_confidence: np.ndarray | None = None

    @property
    def plausible(self) -> bool:
        return self.implausible is None

    @property
    def present(self) -> bool:
        """Whether a hand (person) is in the crop: the presence score at or above its threshold; True for
        a model without a presence head, which cannot tell (its pose's ``plausible`` is a separate check)."""
        return self.presence is None or self.presence >= self.presence_threshold

    def anchors_of(self, joint: int) -> tuple[np.ndarray, np.ndarray]:
        """Informative anchors of ``joint``: positions (M, 2) image px and weights (M,)."""
        keep = self.anchor_joint == joint
        return self.anchor_uv[keep], self.anchor_weight[keep]

    def to_dict(self, joint_names: Sequence[str] | None = None) -> dict[str, Any]:
        """JSON-ready record (lists of floats)."""
        k = len(self.joints_uvd)
        names = list(joint_names) if joint_names is not None else [str(j) for j in range(k)]
        anchors = []
        for j in range(k):
            uv, w = self.anchors_of(j)
            anchors.append({"joint": names[j], "anchors_uvw": np.column_stack([uv, w]).round(4).tolist()})
        prior_key = "center" if len(self.prior) == 3 else "box"
        return {
            "name": self.name,
            "joint_names": names,
            "joints_uvd": self.joints_uvd.round(4).tolist(),
            "joints_xyz": None if self.joints_xyz is None else self.joints_xyz.round(4).tolist(),
            "crop": {"box": [self.crop.x0, self.crop.y0, self.crop.x1, self.crop.y1], "size": self.crop.size,
                     "center_depth": self.crop.center_depth, "depth_scale": self.crop.depth_scale},
            "prior": {prior_key: self.prior.tolist()},
            "informative_anchors": {"threshold": self.threshold, "joints": anchors},
            "plausible": self.plausible,
            **({} if self.plausible else {"implausible": self.implausible}),
            "presence": None if self.presence is None else round(float(self.presence), 6),
            "joint_confidence": None if self.joint_confidence is None else self.joint_confidence.round(4).tolist(),
            **self.extra,
        }


def pose_centre(prediction: Prediction, intrinsics: Intrinsics) -> np.ndarray:
    """Where a hand's pose is: the midpoint of its joints (3,), camera coordinates in the depth unit."""
    return uvd_to_xyz(center_from_joints(prediction.joints_uvd), intrinsics)


def one_object(a: Prediction, b: Prediction, spec: DatasetSpec, intrinsics: Intrinsics | None) -> bool:
    """Whether two poses are of one hand (person). Hands: their midpoints lie within half a cube (3D);
    a hand spans about half its cube, so two hands side by side are farther apart; False without
    intrinsics. Bodies: the boxes of their joints overlap by ``SAME_PERSON_IOU`` or more in the image
    (two people side by side hardly overlap; two poses of one person do)."""
    if spec.kind != "hand":
        return box_iou(box_from_joints(a.joints_uvd, 0.0), box_from_joints(b.joints_uvd, 0.0)) >= SAME_PERSON_IOU
    if intrinsics is None:
        return False
    return float(np.linalg.norm(pose_centre(a, intrinsics) - pose_centre(b, intrinsics))) <= spec.cube_xy / 2
