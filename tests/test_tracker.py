"""Rendered hand sequences (`a2j synth --motion`) and the Tracker that follows them.

The network is replaced by an oracle that answers each crop with the frame's labels (encoded in
that crop's coordinates by the codec), so what is measured is the tracker around it: where its
crops go, when it detects again, and what a frame without a hand gives. Everything else (the crop,
the object check, decoding, plausibility) is the real Predictor's.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from a2j.camera import uvd_to_xyz, xyz_to_uvd
from a2j.data.readers import open_dataset
from a2j.data.synth import write_dataset
from a2j.inference.tracker import Tracker
from conftest import random_icvl_predictor

pytestmark = pytest.mark.usefixtures("one_torch_thread")

N = 60  # frames per sequence; seed 0's test split: a fast, a still one whose hand leaves (frames 24-40), a slow


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    root = tmp_path_factory.mktemp("seq")
    write_dataset("icvl", root / "icvl", 3 * N, seed=0, split="test", progress=False, sequence_frames=N)
    return open_dataset("icvl", root / "icvl", "test")


@pytest.fixture(scope="module")
def oracle(tmp_path_factory):
    predictor = random_icvl_predictor(tmp_path_factory.mktemp("oracle"))
    state: dict = {}
    prepare = predictor.prepare

    def spy(depth, **kwargs):
        out = prepare(depth, **kwargs)
        state["crop"] = out[1]
        return out

    def run(crops: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        joints = predictor.codec.encode(state["truth"][None], state["crop"].to_array()[None]).astype(np.float32)
        k = joints.shape[1]
        # presence: NaN (a model without the head) unless a test sets state["presence"]
        presence = np.full(len(crops), state.get("presence", np.nan), np.float32)
        return (joints, np.full((len(crops), len(predictor.anchors), k), 1.0 / len(predictor.anchors), np.float32),
                presence, np.zeros((len(crops), k), np.float32))

    predictor.prepare, predictor._run = spy, run
    return predictor, state


def _inside(uvd: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(K,) which joints lie in the image."""
    return (uvd[:, 0] >= 0) & (uvd[:, 0] < size[0]) & (uvd[:, 1] >= 0) & (uvd[:, 1] < size[1])


def _follow(reader, oracle, presence=None, **options):
    predictor, state = oracle
    tracker = Tracker(predictor, **options)
    frames = []
    try:
        for i in range(len(reader)):
            state["truth"] = reader.joints_uvd[i]
            if presence is not None:  # the presence head's score of this frame's crops
                state["presence"] = presence[i]
            frames.append(tracker.update(reader.load_depth(i), name=reader.names[i]))
    finally:
        state.pop("presence", None)
    return tracker, frames


def test_a_presence_score_under_the_threshold_gives_no_hand_and_is_the_record_s_score(sequences, oracle):
    size = sequences.spec.image_size
    view = np.array([_inside(u, size).all() for u in sequences.joints_uvd])
    gone = np.array([not _inside(u, size).any() for u in sequences.joints_uvd])
    # a presence head that is right: high with the whole hand in view, low with none of it
    presence = np.where(view, 0.9, np.where(gone, 0.1, 0.6)).astype(np.float32)
    tracker, frames = _follow(sequences, oracle, presence=presence)
    assert all(frames[i].hands == [] for i in np.flatnonzero(gone))  # not "plausible: true" on the wall
    assert all(frames[i].hands for i in np.flatnonzero(view))
    hand = json.loads(json.dumps(frames[int(np.argmax(view))].to_record("mm")))["hands"][0]
    assert hand["score"] == pytest.approx(0.9)
    # found again within 2 frames of coming back
    back = next(i for i in range(N + 1, 2 * N) if view[i] and not view[i - 1])
    assert frames[back].hands or frames[back + 1].hands
    # and a presence threshold above every score: no hand anywhere
    predictor, _ = oracle
    predictor.presence_threshold = 0.95
    try:
        _, none = _follow(sequences, oracle, presence=presence)
    finally:
        predictor.presence_threshold = 0.5
    assert not any(f.hands for f in none)


def test_sequences_render_byte_identically_and_frame_by_frame(tmp_path, sequences):
    """Same arguments, same bytes; a sequence's frames do not depend on how many sequences are made."""
    def digests(folder):
        write_dataset("icvl", folder, N, seed=0, split="test", progress=False, sequence_frames=N)
        return {p.relative_to(folder): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*"))
                if p.is_file() and p.suffix != ".lock"}

    assert digests(tmp_path / "a") == digests(tmp_path / "b")
    alone = open_dataset("icvl", tmp_path / "a", "test")  # the first sequence, rendered on its own
    for i in range(0, N, 7):
        assert np.array_equal(alone.load_depth(i), sequences.load_depth(i))
    assert np.array_equal(alone.joints_uvd, sequences.joints_uvd[:N])
    # continuous: the labelled palm moves by at most a few centimetres from one frame to the next
    xyz = uvd_to_xyz(sequences.joints_uvd[:N], sequences.spec.intrinsics)
    steps = np.linalg.norm(np.diff(xyz.mean(axis=1), axis=0), axis=-1)
    assert steps.max() < 60.0 and steps.mean() > 1.0


def test_tracker_follows_the_hand_and_finds_it_again_after_it_leaves(sequences, oracle):
    spec, size = sequences.spec, sequences.spec.image_size
    tracker, frames = _follow(sequences, oracle)
    view = np.array([_inside(u, size).all() for u in sequences.joints_uvd])
    gone = np.array([not _inside(u, size).any() for u in sequences.joints_uvd])
    assert 10 < int(gone.sum()) < 20 and not gone[:N].any()  # the second sequence's hand is away for a while
    # crops of frames with the hand in view: the centre within half a cube of the labelled centre
    off = []
    for i in np.flatnonzero(view):
        hands = [h for h in frames[i].hands if h.plausible]
        assert hands, f"frame {i}: the hand in view was not found"
        prior = uvd_to_xyz(hands[0].prediction.prior, spec.intrinsics)
        off.append(float(np.linalg.norm(prior - uvd_to_xyz(sequences.centers[i], spec.intrinsics))))
    assert np.mean(np.array(off) > spec.cube_xy / 2) <= 0.01
    # no pose is passed off as plausible while the hand is out of the image
    assert not any(h.plausible for i in np.flatnonzero(gone) for h in frames[i].hands)
    # found again within 2 frames of coming back into view
    back = next(i for i in range(N + 1, 2 * N) if view[i] and not view[i - 1])
    assert any(h.plausible for i in (back, back + 1) for h in frames[i].hands)
    # followed, not detected again on every frame: detection runs on frame 0, at the two sequence starts, on
    # every frame without the hand, and on its return
    assert frames[0].hands[0].redetected and tracker.redetections <= int(gone.sum()) + 8
    followed = [i for i in np.flatnonzero(view) if not frames[i].hands[0].redetected]
    assert len(followed) >= 0.95 * view.sum()
    assert sum(h.redetected for f in frames for h in f.hands) == tracker.redetections
    # one id per track: the hand of the first sequence keeps its id until that sequence ends
    assert len({f.hands[0].id for f in frames[: N - 1]}) == 1


def test_without_tracking_every_frame_is_detected_and_records_parse_back(sequences, oracle):
    import a2j.inference

    assert a2j.inference.Tracker is Tracker  # the public name
    tracker, frames = _follow(sequences, oracle, track=False, smooth=False)
    found = [f for f in frames if f.hands]
    assert tracker.redetections == len(found) and all(f.hands[0].redetected for f in found)
    record = json.loads(json.dumps(frames[5].to_record("mm")))
    assert record["frame"] == sequences.names[5] and record["index"] == 5
    assert record["timestamp"] == pytest.approx(5 / 30, abs=1e-6)
    hand = record["hands"][0]
    assert set(hand) == {"id", "score", "handedness", "joints_uvd", "joints_xyz", "joint_confidence", "plausible",
                         "redetected"}
    assert hand["joint_confidence"] == [1.0] * len(hand["joints_uvd"])  # the oracle's votes agree: spread 0
    assert np.allclose(hand["joints_uvd"], sequences.joints_uvd[5], atol=1e-3)  # the oracle, unsmoothed
    assert np.allclose(hand["joints_xyz"], uvd_to_xyz(sequences.joints_uvd[5], sequences.spec.intrinsics), atol=1e-2)


def test_smoothing_lowers_the_jitter_of_a_still_hand(sequences, oracle):
    """The oracle plus noise of 3 mm: on the still sequence's frames in view, the filter cuts the jitter."""
    predictor, state = oracle
    rng = np.random.default_rng(1)
    out = {}
    for smooth in (False, True):
        tracker, joints = Tracker(predictor, smooth=smooth), []
        for i in range(N, N + 19):  # held still, before the hand starts to leave (frame 20)
            noisy = uvd_to_xyz(sequences.joints_uvd[i], sequences.spec.intrinsics) + rng.normal(0, 3.0, (16, 3))
            state["truth"] = xyz_to_uvd(noisy, sequences.spec.intrinsics)
            joints.append(tracker.update(sequences.load_depth(i)).hands[0].joints_xyz)
        out[smooth] = np.sqrt(np.mean(np.sum(np.diff(np.stack(joints), n=2, axis=0) ** 2, axis=-1)))
    assert out[True] < 0.5 * out[False]

