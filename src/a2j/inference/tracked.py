"""What a :class:`~a2j.inference.tracker.Tracker` gives per frame: :class:`TrackFrame`, its
:class:`TrackedHand` records, and the handedness of a pose."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from a2j.data.specs import MM_PER_UNIT, DatasetSpec
from a2j.inference.handedness import handedness
from a2j.inference.prediction import Prediction

__all__ = ["TrackedHand", "TrackFrame", "side_of"]


def side_of(joints_xyz: np.ndarray | None, spec: DatasetSpec) -> str | None:
    """The handedness of a pose (:func:`a2j.inference.handedness.handedness`), None for bodies and 2D."""
    if joints_xyz is None or spec.kind != "hand" or spec.intrinsics is None:
        return None
    return handedness(joints_xyz, spec.joint_names, mm_per_unit=MM_PER_UNIT.get(spec.depth_unit, 1.0),
                      mirrored=spec.intrinsics.fx * spec.intrinsics.fy < 0)



@dataclass
class TrackedHand:
    """One hand (or body) of a frame. ``joints_uvd`` (K, 3|2) image px + depth unit and ``joints_xyz``
    (K, 3) camera coordinates (None without intrinsics / in 2D) are the smoothed joints;
    ``prediction`` the network's own, unsmoothed. ``score``: the presence head's probability of a hand
    in the crop; for a model without that head 1.0 for a plausible pose, 0.0 otherwise.
    ``redetected``: its crop came from detection on the whole frame."""

    id: int
    prediction: Prediction
    joints_uvd: np.ndarray
    joints_xyz: np.ndarray | None
    redetected: bool
    handedness: str | None = None

    @classmethod
    def of(cls, prediction: Prediction, spec: DatasetSpec | None = None, id: int = 0) -> TrackedHand:
        """A per-frame prediction as hand ``id`` of its frame (detected, unsmoothed; its handedness from
        the pose when ``spec`` is given)."""
        side = None if spec is None else side_of(prediction.joints_xyz, spec)
        return cls(id, prediction, prediction.joints_uvd, prediction.joints_xyz, True, side)

    @property
    def plausible(self) -> bool:
        return self.prediction.plausible

    @property
    def score(self) -> float:
        presence = self.prediction.presence
        return (1.0 if self.plausible else 0.0) if presence is None else round(float(presence), 6)

    def to_record(self, depth_unit: str) -> dict[str, Any]:
        """JSON-ready: ``id``, ``score``, ``handedness`` ("left", "right" or null), ``joints_uvd``, ``joints_xyz`` (mm
        where the unit is metric), ``joint_confidence`` (K values in (0, 1]), ``plausible``, ``redetected``."""
        xyz, confidence = self.joints_xyz, self.prediction.joint_confidence
        if xyz is not None and depth_unit in MM_PER_UNIT:
            xyz = xyz * MM_PER_UNIT[depth_unit]
        return {"id": self.id, "score": self.score, "handedness": self.handedness,
                "joints_uvd": np.round(self.joints_uvd, 4).tolist(),
                "joints_xyz": None if xyz is None else np.round(xyz, 3).tolist(),
                "joint_confidence": None if confidence is None else np.round(confidence, 4).tolist(),
                "plausible": self.plausible,
                "redetected": self.redetected}


@dataclass
class TrackFrame:
    """One frame's result: its ``name``, ``index`` in the stream, ``timestamp`` (s) and ``hands``."""

    name: str
    index: int
    timestamp: float
    hands: list[TrackedHand]

    def pose(self) -> Prediction | None:
        """The first hand as a :class:`Prediction` holding its smoothed joints (what is drawn, logged and
        written as the frame's pose), or None when the frame has no hand. Its ``extra["hands"]`` holds
        every hand's ``id`` and ``joints_uvd`` (the overlay draws them)."""
        if not self.hands:
            return None
        hand = self.hands[0]
        extra = {**hand.prediction.extra, "hands": [{"id": h.id, "joints_uvd": h.joints_uvd} for h in self.hands]}
        return dataclasses.replace(hand.prediction, joints_uvd=hand.joints_uvd, joints_xyz=hand.joints_xyz,
                                   extra=extra)

    def to_record(self, depth_unit: str) -> dict[str, Any]:
        """The JSON line of ``a2j live --jsonl``: ``frame``, ``index``, ``timestamp``, ``hands``."""
        return {"frame": self.name, "index": self.index, "timestamp": round(self.timestamp, 6),
                "hands": [h.to_record(depth_unit) for h in self.hands]}
