"""``a2j.inference.Tracker``: a :class:`~a2j.inference.predictor.Predictor` with state, for a depth stream.

As the hand trackers people use (MediaPipe Hands: palm detection once, then each crop from the
previous landmarks), a hand is found once and then followed:

- **first frame, or after a loss:** the automatic prior of the whole frame
  (:meth:`Predictor.find`: the nearest hand, or the foreground box of a body); the frame is marked
  ``redetected``;
- **next frames:** the crop comes from the previous pose. Hands: the midpoint of its joints, carried
  on by its last step (constant velocity), then moved to the centre of the surface around it in this
  frame (:func:`a2j.data.priors.track_center`: the kind of centre the model was trained around).
  Bodies: the box of its joints, grown by the spec's margin;
- **lost:** nothing within reach of the previous pose, an implausible pose
  (:mod:`a2j.inference.plausible`), or — for a model with a presence head — a presence score under
  the threshold (``Prediction.present``): the same frame is detected again from scratch, and a
  detection that is not present either gives no hand;
- **checked:** every ``check_every`` tracked frames (default 10; every 2 in a track's first 30) the
  detector searches the whole frame again; where it finds the object elsewhere than the track, the
  track moves there (a track that went to the torso when the hand left the image would otherwise
  stay there where no presence score says it is not a hand);
- **smoothing:** a One Euro filter (:mod:`a2j.inference.smoothing`) on the 3D joints (image joints
  for 2D models or without intrinsics), reset with each new track.

A frame in which nothing is found gives ``hands == []``. ``track=False`` detects on every frame
(the paper's per-frame protocol), still as records.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from a2j.camera import Intrinsics, uvd_to_xyz, xyz_to_uvd
from a2j.data.priors import NoPriorError, box_from_joints, center_from_joints, track_center
from a2j.data.specs import MM_PER_UNIT
from a2j.inference.predictor import Prediction, Predictor
from a2j.inference.smoothing import SMOOTH_BETA, SMOOTH_MIN_CUTOFF, OneEuroFilter

__all__ = ["Tracker", "TrackedHand", "TrackFrame", "CHECK_EVERY"]

#: Tracked frames between two searches of the whole frame (the detector alone): a track that took the
#: wrong object comes back to the hand within this many frames.
CHECK_EVERY = 10
#: A track this many frames old or younger is checked every 2 frames.
YOUNG = 30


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

    @classmethod
    def of(cls, prediction: Prediction) -> TrackedHand:
        """A per-frame prediction as a hand of its frame (id 0, detected, unsmoothed)."""
        return cls(0, prediction, prediction.joints_uvd, prediction.joints_xyz, True)

    @property
    def plausible(self) -> bool:
        return self.prediction.plausible

    @property
    def score(self) -> float:
        presence = self.prediction.presence
        return (1.0 if self.plausible else 0.0) if presence is None else round(float(presence), 6)

    def to_record(self, depth_unit: str) -> dict[str, Any]:
        """JSON-ready: ``id``, ``score``, ``joints_uvd``, ``joints_xyz`` (mm where the unit is metric), ``plausible``,
        ``redetected``."""
        xyz = self.joints_xyz
        if xyz is not None and depth_unit in MM_PER_UNIT:
            xyz = xyz * MM_PER_UNIT[depth_unit]
        return {"id": self.id, "score": self.score, "joints_uvd": np.round(self.joints_uvd, 4).tolist(),
                "joints_xyz": None if xyz is None else np.round(xyz, 3).tolist(), "plausible": self.plausible,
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
        written as the frame's pose), or None when the frame has no hand."""
        if not self.hands:
            return None
        hand = self.hands[0]
        return dataclasses.replace(hand.prediction, joints_uvd=hand.joints_uvd, joints_xyz=hand.joints_xyz)

    def to_record(self, depth_unit: str) -> dict[str, Any]:
        """The JSON line of ``a2j live --jsonl``: ``frame``, ``index``, ``timestamp``, ``hands``."""
        return {"frame": self.name, "index": self.index, "timestamp": round(self.timestamp, 6),
                "hands": [h.to_record(depth_unit) for h in self.hands]}


class Tracker:
    """Follow one hand (or body) through a stream of depth frames (module docstring).

    ``track``: take each crop from the previous pose (False: detect on every frame); ``smooth``:
    One Euro filter with ``min_cutoff`` (Hz) and ``beta`` (1 / depth unit); ``rate``: frames per
    second assumed when :meth:`update` gets no timestamp (a folder replay).
    """

    def __init__(self, predictor: Predictor, *, track: bool = True, smooth: bool = True,
                 min_cutoff: float = SMOOTH_MIN_CUTOFF, beta: float = SMOOTH_BETA, rate: float = 30.0,
                 check_every: int = CHECK_EVERY) -> None:
        if not rate > 0:
            raise ValueError(f"Tracker: rate must be > 0 frames per second, got {rate}")
        if check_every < 0:
            raise ValueError(f"Tracker: check_every must be >= 0 frames, got {check_every}")
        self.predictor, self.track, self.rate = predictor, bool(track), float(rate)
        self.check_every = int(check_every)
        self._since_check = 0
        self.filter = OneEuroFilter(min_cutoff, beta) if smooth else None
        self.frames = self.redetections = 0
        self.last_timing: dict[str, float] = {}
        self._track_ms = 0.0
        self._next_id = 0  # ids are never reused within a stream
        self._size: tuple[int, int] | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next frame is detected from scratch."""
        self._prior: np.ndarray | None = None
        self._last: np.ndarray | None = None  # the previous pose's centre (camera coordinates)
        self._age = 0                         # frames followed since the track began
        self._id = -1
        if self.filter is not None:
            self.filter.reset()

    def update(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None, name: str | None = None,
               timestamp: float | None = None) -> TrackFrame:
        """The result of the next frame (H, W) of the stream. A frame that is not depth in the model's
        unit raises ValueError naming it, as :meth:`Predictor.predict` does; a frame without a hand does not."""
        index = self.frames
        name = name if name is not None else f"frame_{index:06d}"
        t = float(timestamp) if timestamp is not None else index / self.rate
        self.frames += 1
        self._size = (int(np.shape(depth)[1]), int(np.shape(depth)[0])) if np.ndim(depth) == 2 else None
        t0 = time.perf_counter()
        prediction, redetected, lost_ms = None, False, 0.0
        self._track_ms = 0.0
        if self.track and self._prior is not None:
            prediction, lost_ms = self._follow(depth, intrinsics, name)
            self._since_check += 1
            self._age += 1
            # a young track (just found, perhaps on the wrong object while the hand is away) is checked
            # more often, so that a hand coming back is found within two frames
            every = min(2, self.check_every) if self._age < YOUNG else self.check_every
            if prediction is not None and every and self._since_check >= every:
                switched = self._check(depth, intrinsics, name, prediction)
                if switched is not None:
                    prediction, redetected = switched, True
                    self.redetections += 1
        if prediction is None:  # (re)detect on the whole frame
            if self.track or self._prior is None:  # a lost track (without tracking: a frame without a hand before)
                self.reset()
            try:
                prediction = self.predictor.predict(depth, intrinsics=intrinsics, name=name)
            except NoPriorError:  # nothing to see: no hand in this frame
                prediction = None
                self._prior = None  # the next hand is a new track
            if prediction is not None and not prediction.present:  # the presence head: no hand there
                prediction, self._prior = None, None
            redetected = prediction is not None
            self.redetections += redetected
            self._since_check = 0
        t1 = time.perf_counter()
        hands = [] if prediction is None else [self._hand(prediction, intrinsics, t, redetected)]
        timing = self.predictor.last_timing if prediction is not None else {}
        self.last_timing = {"find_ms": lost_ms + self._track_ms + timing.get("find_ms", 0.0),
                            "crop_ms": timing.get("crop_ms", 0.0),
                            "forward_decode_ms": timing.get("forward_decode_ms", 0.0),
                            "smooth_ms": 1000 * (time.perf_counter() - t1),
                            "total_ms": 1000 * (time.perf_counter() - t0)}
        return TrackFrame(name, index, t, hands)

    def _follow(self, depth: np.ndarray, intrinsics: Intrinsics | None, name: str) -> tuple[Prediction | None, float]:
        """The pose from a crop at the previous pose, else None (the track is lost: then also the ms
        spent finding that out, which the detection's own time does not count)."""
        spec = self.predictor.spec
        t0 = time.perf_counter()
        self._track_ms = 0.0
        try:
            if spec.kind == "hand":
                center = track_center(depth, self._prior, spec, intrinsics, name=name)
                self._track_ms = 1000 * (time.perf_counter() - t0)
                prediction = self.predictor.predict(depth, intrinsics=intrinsics, center=center, name=name)
            else:
                prediction = self.predictor.predict(depth, intrinsics=intrinsics, box=self._prior, name=name)
        except NoPriorError:
            prediction = None
        if prediction is not None and prediction.plausible and prediction.present:
            return prediction, 0.0
        self._track_ms = 0.0
        return None, 1000 * (time.perf_counter() - t0)

    def _check(self, depth: np.ndarray, intrinsics: Intrinsics | None, name: str,
               tracked: Prediction) -> Prediction | None:
        """Every ``check_every`` tracked frames the whole frame is searched again (the detector alone, no
        network): where it finds the object more than half a cube (bodies: half the box) from the one
        followed, the track moves there — a track that went to the torso or the wall when the hand left
        the image comes back to the hand. Returns the new pose, or None to go on as before."""
        spec = self.predictor.spec
        self._since_check = 0
        t0 = time.perf_counter()
        try:
            found = self.predictor.find(depth, intrinsics=intrinsics, name=name)
        except NoPriorError:
            return None
        finally:
            self._track_ms += 1000 * (time.perf_counter() - t0)
        if spec.kind == "hand":
            intr = intrinsics or spec.intrinsics
            apart = float(np.linalg.norm(uvd_to_xyz(found, intr) - uvd_to_xyz(tracked.prior, intr)))
            if apart <= spec.cube_xy / 2:
                return None
        else:
            box = np.asarray(tracked.prior, np.float64)
            middle = lambda b: np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2])  # noqa: E731
            if np.linalg.norm(middle(found) - middle(box)) <= max(box[2] - box[0], box[3] - box[1]) / 2:
                return None
        try:
            prediction = self.predictor.predict(depth, intrinsics=intrinsics, name=name,
                                                **({"center": found} if spec.kind == "hand" else {"box": found}))
        except NoPriorError:
            return None
        if not prediction.present:  # the presence head says what it found there is no hand: keep the track
            return None
        self.reset()  # a new track: new id, the filter starts again
        return prediction

    def _hand(self, prediction: Prediction, intrinsics: Intrinsics | None, t: float, redetected: bool) -> TrackedHand:
        spec = self.predictor.spec
        if self._id < 0:
            self._id, self._next_id = self._next_id, self._next_id + 1
        # the next crop: from this pose, unsmoothed (the filter lags; the crop should not)
        if not prediction.plausible:
            self._prior = None
        elif spec.kind == "hand":
            # where the hand will be: this pose's centre moved on by its last step (constant velocity), so
            # that a fast hand is not cropped where it was
            intr = intrinsics or spec.intrinsics
            here = uvd_to_xyz(center_from_joints(prediction.joints_uvd), intr)
            ahead = here if self._last is None else 2.0 * here - self._last
            self._last = here
            self._prior = xyz_to_uvd(ahead, intr)
        else:
            self._prior = box_from_joints(prediction.joints_uvd, spec.box_margin or 0.0, image_size=self._size)
        uvd, xyz = prediction.joints_uvd, prediction.joints_xyz
        if self.filter is not None:
            if xyz is not None:
                xyz = self.filter(xyz, t)
                intr = intrinsics or spec.intrinsics
                uvd = xyz_to_uvd(xyz, intr)
            else:
                uvd = self.filter(uvd, t)
        elif xyz is None and uvd.shape[-1] == 3 and (intrinsics or spec.intrinsics) is not None:
            xyz = uvd_to_xyz(uvd, intrinsics or spec.intrinsics)
        return TrackedHand(self._id, prediction, np.asarray(uvd), None if xyz is None else np.asarray(xyz),
                           redetected)
