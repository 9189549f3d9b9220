"""``a2j.inference.Tracker``: a :class:`~a2j.inference.predictor.Predictor` with state, for a depth stream.

As the hand trackers people use (MediaPipe Hands: palm detection once, then each crop from the
previous landmarks), a hand is found once and then followed:

- **first frame, or after a loss:** the automatic prior of the whole frame
  (:meth:`Predictor.predict_hands`: the nearest hands, or the people's foreground boxes); the frame is marked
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
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from a2j.camera import Intrinsics, uvd_to_xyz, xyz_to_uvd
from a2j.data.boxes import box_iou
from a2j.data.priors import NoPriorError, box_from_joints, detect_priors, track_center
from a2j.data.specs import MM_PER_UNIT
from a2j.inference.prediction import SAME_PERSON_IOU, Prediction, one_object, pose_centre
from a2j.inference.predictor import Predictor, candidates
from a2j.inference.smoothing import SMOOTH_BETA, SMOOTH_MIN_CUTOFF, OneEuroFilter
from a2j.inference.tracked import TrackedHand, TrackFrame, side_of

__all__ = ["Tracker", "TrackedHand", "TrackFrame", "CHECK_EVERY", "default_max_hands", "side_of"]

#: Tracked frames between two searches of the whole frame (the detector alone): a track that took the
#: wrong object comes back to the hand within this many frames.
CHECK_EVERY = 10
#: A track this many frames old or younger is checked every 2 frames.
YOUNG = 30
#: The whole-frame searches of every tracker run here, beside the network (``Tracker.update``).
_SEARCH = ThreadPoolExecutor(max_workers=1, thread_name_prefix="a2j-search")
#: A tracked crop whose centre moved more than this many cube_xy (beyond the pose's own last step)
#: from the last one left its hand: the track is lost.
_JUMP = 0.5


def default_max_hands(predictor: Predictor) -> int:
    """Hands a tracker follows unless told: 2 for a hand model with a presence head, else 1. Without the
    head a second candidate cannot be told from a forearm, a ball or a box (the detector offers one in
    about a quarter of rendered one-hand frames: docs/benchmarks.md); bodies: 1."""
    return 2 if predictor.spec.kind == "hand" and predictor.has_presence else 1


@dataclass
class _Track:
    """One followed hand: its ``id``, the next crop's ``prior``, the previous pose's centre ``last``
    (camera coordinates), frames followed (``age``) and since the last whole-frame search, its filter,
    and where its last crop was and how far its pose moved then (a crop that jumps is a loss)."""

    id: int
    filter: OneEuroFilter | None
    prior: np.ndarray | None = None
    last: np.ndarray | None = None
    age: int = 0
    since_check: int = 0
    crop: np.ndarray | None = None       # the centre (u, v, d) its last crop took
    box: np.ndarray | None = None        # a body's: its last pose's joints' box (image px)
    sides: dict[str, int] = dataclasses.field(default_factory=dict)  # handedness votes of its poses
    mirror: bool = False                 # its crops go through the network mirrored (a left hand)
    step: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # the pose's last move (camera)


class Tracker:
    """Follow up to ``max_hands`` hands (people, for a body model) through a stream of depth frames
    (module docstring).

    ``track``: take each crop from the previous pose (False: detect on every frame); ``smooth``:
    One Euro filter with ``min_cutoff`` (Hz) and ``beta`` (per mm/s of the 3D joints whatever the depth
    unit, so one value serves mm hands and metre bodies; per px/s for image joints); ``rate``: frames per
    second assumed when :meth:`update` gets no timestamp (a folder replay); ``max_hands``: hands
    followed at once, each with its own crop, id and filter (further hands are looked for at the
    whole-frame searches).
    """

    def __init__(self, predictor: Predictor, *, track: bool = True, smooth: bool = True,
                 min_cutoff: float = SMOOTH_MIN_CUTOFF, beta: float = SMOOTH_BETA, rate: float = 30.0,
                 check_every: int = CHECK_EVERY, max_hands: int = 1) -> None:
        if not rate > 0:
            raise ValueError(f"Tracker: rate must be > 0 frames per second, got {rate}")
        if check_every < 0:
            raise ValueError(f"Tracker: check_every must be >= 0 frames, got {check_every}")
        if int(max_hands) < 1:
            raise ValueError(f"Tracker: max_hands must be >= 1, got {max_hands}")
        self.predictor, self.track, self.rate = predictor, bool(track), float(rate)
        self.check_every = int(check_every)
        self.max_hands = int(max_hands)
        spec = predictor.spec
        # the filter runs on joints in the depth unit: beta per mm, as given, becomes per unit
        per_unit = MM_PER_UNIT.get(spec.depth_unit, 1.0) if spec.intrinsics is not None and not spec.is_2d else 1.0
        self._smooth = (float(min_cutoff), float(beta) * per_unit) if smooth else None
        self.frames = self.redetections = 0
        self.last_timing: dict[str, float] = {}
        self._track_ms = 0.0
        self._next_id = 0  # ids are never reused within a stream
        self._size: tuple[int, int] | None = None
        self.tracks: list[_Track] = []

    def reset(self) -> None:
        """Forget every track: the next frame is detected from scratch."""
        self.tracks = []

    def _new_track(self) -> _Track:
        track = _Track(self._next_id, OneEuroFilter(*self._smooth) if self._smooth else None)
        self._next_id += 1
        return track

    def update(self, depth: np.ndarray, *, intrinsics: Intrinsics | None = None, name: str | None = None,
               timestamp: float | None = None) -> TrackFrame:
        """The result of the next frame (H, W) of the stream. A frame that is not depth in the model's
        unit raises ValueError naming it, as :meth:`Predictor.predict` does; a frame without a hand does not."""
        index = self.frames
        name = name if name is not None else f"frame_{index:06d}"
        t = float(timestamp) if timestamp is not None else index / self.rate
        self.frames += 1
        t0 = time.perf_counter()
        depth = self.predictor.check_frame(depth, intrinsics=intrinsics, name=name)  # once for all its crops
        check_ms = 1000 * (time.perf_counter() - t0)
        self._size = (depth.shape[1], depth.shape[0])
        lost_ms, timing = 0.0, {}
        self._track_ms = 0.0
        found: list[tuple[_Track, Prediction, bool]] = []
        # a whole-frame search due this frame needs only the frame: it runs on a thread of its own while
        # the network runs on the tracked crops (the runtimes release the GIL), and its answer is the same
        search = None
        if self.track and self.tracks and self._check_due(self.tracks[0].age + 1, self.tracks[0].since_check + 1,
                                                          len(self.tracks)):
            search = _SEARCH.submit(self._search, depth, intrinsics, name)
        if self.track and self.tracks:
            for track in list(self.tracks):
                others = [t.prior for t in self.tracks if t is not track and t.prior is not None]
                prediction, ms = self._follow(track, depth, intrinsics, name, others)
                lost_ms += ms
                if prediction is None:
                    self.tracks.remove(track)
                    continue
                timing = _added(timing, self.predictor.last_timing)
                track.since_check += 1
                track.age += 1
                found.append((track, prediction, False))
            found = self._distinct(found, intrinsics)
            if found and self._check_due(found[0][0].age, found[0][0].since_check, len(found)):
                found, checked = self._check(depth, intrinsics, name, found, self._searched(search, depth,
                                                                                            intrinsics, name))
                timing = _added(timing, checked)
                search = None
        if not found:  # (re)detect on the whole frame
            previous = [] if self.track else self.tracks
            self.tracks = []
            priors = None if search is None else self._searched(search, depth, intrinsics, name)
            search = None
            try:
                predictions = self.predictor.predict_hands(depth, intrinsics=intrinsics, max_hands=self.max_hands,
                                                           name=name, checked=True, priors=priors)
            except NoPriorError:  # nothing to see: no hand in this frame
                predictions = []
            timing = _added(timing, self.predictor.last_timing) if predictions else timing
            for track, prediction in self._assign(previous, predictions, intrinsics):
                track.since_check = 0
                found.append((track, prediction, True))
            self.redetections += bool(found)
        if search is not None:  # searched for a check that the frame did not need after all
            search.cancel()
        t1 = time.perf_counter()
        hands = [self._hand(track, prediction, intrinsics, t, redetected) for track, prediction, redetected in found]
        self.tracks = [track for track, prediction, _ in found if prediction.plausible]
        self.last_timing = {"find_ms": lost_ms + self._track_ms + timing.get("find_ms", 0.0),
                            "crop_ms": check_ms + timing.get("crop_ms", 0.0),
                            "forward_decode_ms": timing.get("forward_decode_ms", 0.0),
                            "smooth_ms": 1000 * (time.perf_counter() - t1),
                            "total_ms": 1000 * (time.perf_counter() - t0)}
        return TrackFrame(name, index, t, hands)

    def _check_due(self, age: int, since_check: int, followed: int) -> bool:
        """Whether the lead track (``age`` frames old, ``since_check`` since the last search, with
        ``followed`` tracks in all) gets a whole-frame search: a young track (just found, perhaps on the
        wrong object while the hand is away) every 2 frames, so that a hand coming back is found within
        two; so does a frame with fewer hands than asked for (a second hand coming into view is found
        soon); else every ``check_every``."""
        every = min(2, self.check_every) if age < YOUNG or followed < self.max_hands else self.check_every
        return bool(every) and since_check >= every

    def _search(self, depth: np.ndarray, intrinsics: Intrinsics | None, name: str) -> tuple[list[np.ndarray], float]:
        """The whole-frame candidates of a checked frame (those :meth:`Predictor.predict_hands` would take)
        and the ms the search took. Pure: it may run on another thread."""
        t0 = time.perf_counter()
        try:
            priors = detect_priors(depth, self.predictor.spec, intrinsics, max_objects=candidates(self.max_hands),
                                   name=name)
        except NoPriorError:
            priors = []
        return priors, 1000 * (time.perf_counter() - t0)

    def _searched(self, search: Future | None, depth: np.ndarray, intrinsics: Intrinsics | None,
                  name: str) -> list[np.ndarray]:
        """The candidates of this frame: from the search started beside the network, else searched now;
        the ms the frame waited for them count as finding."""
        t0 = time.perf_counter()
        priors = (search.result() if search is not None else self._search(depth, intrinsics, name))[0]
        self._track_ms += 1000 * (time.perf_counter() - t0)
        return priors

    def _distinct(self, found: list, intrinsics: Intrinsics | None) -> list:
        """Two tracks that came onto one hand or person (:func:`one_object`): the older one stays."""
        spec = self.predictor.spec
        if len(found) < 2:
            return found
        intr = intrinsics or spec.intrinsics
        kept: list = []
        for item in sorted(found, key=lambda f: f[0].id):
            if not any(one_object(item[1], k[1], spec, intr) for k in kept):
                kept.append(item)
        return kept

    def _assign(self, previous: list[_Track], predictions: list[Prediction],
                intrinsics: Intrinsics | None) -> list[tuple[_Track, Prediction]]:
        """Detections of a frame to tracks: without tracking, a hand found where one was (within a cube;
        a person whose joints' box overlaps the one's last box by ``SAME_PERSON_IOU``; for one hand or
        person anywhere) keeps its id and filter; every other detection is a new track."""
        spec = self.predictor.spec
        pairs, free = [], list(previous)
        for prediction in predictions:
            match = None
            if free and self.max_hands == 1:
                match = free[0]
            elif spec.kind != "hand" and (boxed := [t for t in free if t.box is not None]):
                here = box_from_joints(prediction.joints_uvd, 0.0)
                overlap = [box_iou(here, t.box) for t in boxed]
                if max(overlap) >= SAME_PERSON_IOU:
                    match = boxed[int(np.argmax(overlap))]
            elif spec.kind == "hand" and (placed := [t for t in free if t.last is not None]):
                here = pose_centre(prediction, intrinsics or spec.intrinsics)
                apart = [float(np.linalg.norm(here - t.last)) for t in placed]
                if min(apart) <= spec.cube_xy:
                    match = placed[int(np.argmin(apart))]
            if match is not None:
                free.remove(match)
            pairs.append((match or self._new_track(), prediction))
        return pairs

    def _follow(self, track: _Track, depth: np.ndarray, intrinsics: Intrinsics | None, name: str,
                others: list[np.ndarray]) -> tuple[Prediction | None, float]:
        """The pose from a crop at ``track``'s previous pose (a hand's: the pixels nearer to the ``others``'
        priors left to them), else None (the track is lost: then also the ms spent finding that out,
        which the detection's own time does not count)."""
        spec = self.predictor.spec
        t0 = time.perf_counter()
        centre_ms = 0.0
        try:
            if spec.kind == "hand":
                center = track_center(depth, track.prior, spec, intrinsics, name=name, others=others)
                centre_ms = 1000 * (time.perf_counter() - t0)
                prediction = self.predictor.predict(depth, intrinsics=intrinsics, center=center, name=name,
                                                    mirror=track.mirror, checked=True)
            else:
                prediction = self.predictor.predict(depth, intrinsics=intrinsics, box=track.prior, name=name,
                                                    checked=True)
        except NoPriorError:
            prediction = None
        if prediction is not None and spec.kind == "hand" and track.crop is not None:
            # a crop that jumped (it left a hand going out of view for the hand beside it) is a loss
            intr = intrinsics or spec.intrinsics
            moved = np.linalg.norm(uvd_to_xyz(np.asarray(prediction.prior), intr) - uvd_to_xyz(track.crop, intr))
            if moved > _JUMP * spec.cube_xy + np.linalg.norm(track.step):
                prediction = None
        if prediction is not None and prediction.plausible and prediction.present:
            self._track_ms += centre_ms
            return prediction, 0.0
        return None, 1000 * (time.perf_counter() - t0)

    def _check(self, depth: np.ndarray, intrinsics: Intrinsics | None, name: str, found: list,
               priors: list[np.ndarray]) -> tuple[list, dict[str, float]]:
        """Every ``check_every`` tracked frames the whole frame is searched again (the detector alone): a
        hand found more than half a cube from every track (a person's box that no track claims: each
        claims the box it overlaps most) is run through the
        network; it becomes a new track while fewer than ``max_hands`` are followed, else it takes the
        place of a track that the search did not find again -- a track that went to the torso or the wall
        when the hand left the image comes back to the hand. Returns the frame's hands and the timing of
        the poses it added."""
        for track, _, _ in found:
            track.since_check = 0
        new, unseen = self._new_and_unseen(found, priors, intrinsics)
        timing: dict[str, float] = {}
        for prior in new:
            if len(found) >= self.max_hands and not unseen:
                break
            try:  # as a detection: both views with a presence head, kept only where it says a hand is
                kept = self.predictor.predict_hands(depth, intrinsics=intrinsics, max_hands=1, name=name,
                                                    priors=[prior], checked=True)
            except NoPriorError:
                continue
            timing = _added(timing, self.predictor.last_timing)
            if not kept:  # the presence head says what it found there is no hand
                continue
            prediction = kept[0]
            if len(found) >= self.max_hands:  # the place of a track the search did not see
                gone = unseen.pop(0)
                found.remove(gone)
            elif found and not prediction.plausible:
                continue
            found.append((self._new_track(), prediction, True))
            self.redetections += 1
        return self._distinct(found, intrinsics), timing

    def _new_and_unseen(self, found: list, priors: list[np.ndarray], intrinsics: Intrinsics | None
                        ) -> tuple[list[np.ndarray], list]:
        """The whole-frame priors that no followed object is at (new), and the followed ones no prior is
        at (unseen). Hands: a prior within half a cube (3D) of the centre the track's crop took (both
        of the surface). People: their boxes overlap when they stand close, so each track claims the
        one box it overlaps most, by ``SAME_PERSON_IOU`` or more."""
        spec = self.predictor.spec
        if spec.kind == "hand":
            intr = intrinsics or spec.intrinsics

            def near(prior: np.ndarray, prediction: Prediction) -> bool:
                apart = uvd_to_xyz(prior, intr) - uvd_to_xyz(np.asarray(prediction.prior), intr)
                return float(np.linalg.norm(apart)) <= spec.cube_xy / 2

            return ([p for p in priors if not any(near(p, item[1]) for item in found)],
                    [item for item in found if not any(near(p, item[1]) for p in priors)])
        unseen, claimed = [], set()
        for item in found:
            overlap = [-1.0 if k in claimed else box_iou(np.asarray(p, np.float64), np.asarray(item[1].prior))
                       for k, p in enumerate(priors)]
            if overlap and max(overlap) >= SAME_PERSON_IOU:
                claimed.add(int(np.argmax(overlap)))
            else:
                unseen.append(item)
        return [p for k, p in enumerate(priors) if k not in claimed], unseen

    def _hand(self, track: _Track, prediction: Prediction, intrinsics: Intrinsics | None, t: float,
              redetected: bool) -> TrackedHand:
        spec = self.predictor.spec
        # the next crop: from this pose, unsmoothed (the filter lags; the crop should not)
        if not prediction.plausible:
            track.prior = None
        elif spec.kind == "hand":
            # where the hand will be: this pose's centre moved on by its last step (constant velocity), so
            # that a fast hand is not cropped where it was
            intr = intrinsics or spec.intrinsics
            here = pose_centre(prediction, intr)
            ahead = here if track.last is None else 2.0 * here - track.last
            track.step = np.zeros(3) if track.last is None else here - track.last
            track.last, track.crop = here, np.asarray(prediction.prior, np.float64)
            track.prior = xyz_to_uvd(ahead, intr)
        else:
            track.prior = box_from_joints(prediction.joints_uvd, spec.box_margin or 0.0, image_size=self._size)
            track.box = box_from_joints(prediction.joints_uvd, 0.0)
        uvd, xyz = prediction.joints_uvd, prediction.joints_xyz
        if track.filter is not None:
            if xyz is not None:
                xyz = track.filter(xyz, t)
                uvd = xyz_to_uvd(xyz, intrinsics or spec.intrinsics)
            else:
                uvd = track.filter(uvd, t)
        elif xyz is None and uvd.shape[-1] == 3 and (intrinsics or spec.intrinsics) is not None:
            xyz = uvd_to_xyz(uvd, intrinsics or spec.intrinsics)
        track.mirror = prediction.mirrored
        # one hand stays one hand: the side most of its poses so far show (ties: the latest)
        side = side_of(prediction.joints_xyz, spec)
        if side is not None:
            track.sides[side] = track.sides.get(side, 0) + 1
        if track.sides:
            side = max(track.sides, key=lambda k: (track.sides[k], k == side))
        return TrackedHand(track.id, prediction, np.asarray(uvd), None if xyz is None else np.asarray(xyz),
                           redetected, side)


def _added(total: dict[str, float], more: dict[str, float]) -> dict[str, float]:
    """Per-stage ms of two pieces of one frame's work, summed."""
    return {k: total.get(k, 0.0) + more.get(k, 0.0) for k in set(total) | set(more)}
