"""Two hands: `a2j synth --two-hands` renders a mirrored left hand beside the right one (labels in
a2j_hands_<split>.json), the detector finds up to N hands, and the Tracker follows each with its own
id. The network is an oracle answering each crop with the labels of the hand nearest to that crop
(encoded by the codec in the crop's coordinates), so what is measured is what lies around it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from a2j.camera import uvd_to_xyz, xyz_to_uvd
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.data.priors import detect_priors
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec
from a2j.data.synth import write_dataset
from a2j.inference.tracker import Tracker, side_of
from a2j.models import a2j_resnet18
from conftest import install_oracle, random_icvl_predictor

pytestmark = pytest.mark.usefixtures("one_torch_thread")

N = 50  # frames per sequence


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    root = tmp_path_factory.mktemp("two")
    write_dataset("icvl", root / "seq", 4 * N, seed=0, split="test", progress=False, sequence_frames=N,
                  second_fraction=1.0)
    write_dataset("icvl", root / "one", 4 * N, seed=0, split="test", progress=False, sequence_frames=N)
    write_dataset("nyu", root / "frames", 60, seed=3, split="test", progress=False, second_fraction=0.5)
    return root


def _xyz(reader, uvd):
    return uvd_to_xyz(np.asarray(uvd, np.float64), reader.spec.intrinsics)


def test_the_left_hand_is_labelled_and_the_right_hand_keeps_its_labels(roots) -> None:
    two, one = open_dataset("icvl", roots / "seq", "test"), open_dataset("icvl", roots / "one", "test")
    assert two.labelled_hand == "right"
    assert all(len(h) == 1 and h[0].handedness == "left" for h in two.other_hands)
    assert all(not h for h in one.other_hands)
    # the right hand is the same hand with or without the left one beside it
    np.testing.assert_array_equal(two.joints_uvd, one.joints_uvd)
    # the left hand is a hand: the same bone lengths as a mirror image keeps them, beside the right one
    left = np.stack([_xyz(two, h[0].joints_uvd) for h in two.other_hands])
    right = _xyz(two, two.joints_uvd)
    bones = lambda x: np.linalg.norm(x[:, 1:] - x[:, :1], axis=-1)  # noqa: E731 - palm to every joint
    assert np.abs(bones(left).mean() - bones(right).mean()) < 0.15 * bones(right).mean()
    apart = np.linalg.norm(left.mean(axis=1) - right.mean(axis=1), axis=-1)
    assert np.median(apart) > 150.0
    # a mirror image: the thumb is on the other side of the palm's middle-finger axis
    spec = two.spec
    thumb, palm, middle, pinky = (spec.joint_names.index(n) for n in ("thumb tip", "palm", "middle root", "pinky root"))

    def side(x):
        up = x[:, middle] - x[:, palm]
        across = x[:, pinky] - x[:, palm]
        return np.sign(np.einsum("ij,ij->i", np.cross(up, across), x[:, thumb] - x[:, palm]))

    assert (side(right) != side(left)).mean() > 0.9


@pytest.mark.parametrize("dataset", ["nyu", "icvl", "msra", "hands2017", "custom"])
def test_handedness_of_the_labels(dataset, tmp_path) -> None:
    """Every hand layout: the right hands' labels read "right", the mirrored left hands' "left" (NYU and
    MSRA keep a negative focal length: their camera coordinates are a mirror image)."""
    options = {"test_subject": 0} if dataset == "msra" else {}
    write_dataset(dataset, tmp_path, 120 if dataset == "msra" else 2, seed=1, split="both" if dataset == "msra" else
                  "test", test_frames=40, progress=False, second_fraction=1.0)
    reader = open_dataset(dataset, tmp_path, "test", **options)
    spec = reader.spec
    said = {"right": [side_of(_xyz(reader, j), spec) for j in reader.joints_uvd],
            "left": [side_of(_xyz(reader, h.joints_uvd), spec) for hands in reader.other_hands for h in hands]}
    for side, answers in said.items():
        decided = [a for a in answers if a is not None]
        assert answers and len(decided) >= 0.75 * len(answers), (side, answers)  # a flat open hand: None
        assert all(a == side for a in decided), (side, answers)


def test_a_hands_file_that_does_not_fit_is_named(roots, tmp_path) -> None:
    import shutil

    root = tmp_path / "bad"
    shutil.copytree(roots / "frames", root)
    path = root / "a2j_hands_test.json"
    record = json.loads(path.read_text())
    name = next(iter(record["frames"]))
    record["frames"][name][0]["joints_uvd"] = [[1.0, 2.0, 3.0]]
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=r"a2j_hands_test.json: frames\[.*\]\[0\]: joints_uvd must be \(14, 3\)"):
        open_dataset("nyu", root, "test")


def test_the_detector_finds_both_hands(roots) -> None:
    reader = open_dataset("nyu", roots / "frames", "test")
    two = [i for i in range(len(reader)) if reader.other_hands[i]]
    assert len(two) >= 10
    both = 0
    for i in two:
        found = [_xyz(reader, c) for c in detect_priors(reader.load_depth(i), reader.spec, max_objects=2)]
        truths = [_xyz(reader, reader.centers[i]), _xyz(reader, reader.other_hands[i][0].center)]
        both += len(found) == 2 and all(min(np.linalg.norm(f - t) for f in found) < 60.0 for t in truths)
        # one hand asked for: the nearest of them, as auto_center always gave
        first = detect_priors(reader.load_depth(i), reader.spec, max_objects=1)
        assert len(first) == 1 and np.allclose(first[0], detect_priors(reader.load_depth(i), reader.spec,
                                                                        max_objects=2)[0])
    assert both / len(two) >= 0.8


@pytest.fixture(scope="module")
def oracle(tmp_path_factory):
    spec = get_spec("icvl")
    predictor = random_icvl_predictor(tmp_path_factory.mktemp("oracle"))
    state: dict = {}

    def answer(crop):
        # the labels of the hand on which this crop is centred; a crop beside every hand (a forearm) gets
        # a hand's shape around its centre: a plausible pose where there is no hand, as a network gives
        here = uvd_to_xyz(np.array([(crop.x0 + crop.x1) / 2, (crop.y0 + crop.y1) / 2, crop.center_depth]),
                          spec.intrinsics)
        joints, centre = min(((uvd_to_xyz(j, spec.intrinsics), uvd_to_xyz(c, spec.intrinsics))
                              for j, c in state["truths"]), key=lambda t: np.linalg.norm(t[1] - here))
        on_hand = np.linalg.norm(centre - here) <= spec.cube_xy / 2  # as the tracker tells crops apart
        xyz = joints if on_hand else joints - joints.mean(0) + here
        return xyz_to_uvd(xyz, spec.intrinsics), (float(on_hand) if state.get("presence_head") else np.nan)

    install_oracle(predictor, state, answer)
    return predictor, state


def test_the_tracker_follows_two_hands_each_with_its_own_id(roots, oracle) -> None:
    """With a presence head (the oracle's score: 1 on a hand, 0 on a forearm or a ball), as the
    default of two hands asks for."""
    predictor, state = oracle
    state["presence_head"] = True
    reader = open_dataset("icvl", roots / "seq", "test")
    tracker = Tracker(predictor, max_hands=2, smooth=False)
    w, h = reader.spec.image_size
    inside = lambda uvd: ((uvd[:, 0] >= 0) & (uvd[:, 0] < w) & (uvd[:, 1] >= 0) & (uvd[:, 1] < h)).all()  # noqa: E731
    both_in_view = both_found = swaps = 0
    sides = []  # (the hand's side, what the tracker says)
    last: dict[str, int] = {}
    for i in range(len(reader)):
        truths = {"right": reader.joints_uvd[i], "left": reader.other_hands[i][0].joints_uvd}
        state["truths"] = [(reader.joints_uvd[i], reader.centers[i]),
                           (reader.other_hands[i][0].joints_uvd, reader.other_hands[i][0].center)]
        frame = tracker.update(reader.load_depth(i), name=reader.names[i])
        on: dict[str, int] = {}
        for hand in frame.hands:
            for side, truth in truths.items():
                if np.linalg.norm(_xyz(reader, hand.joints_uvd) - _xyz(reader, truth), axis=-1).mean() < 20.0:
                    on[side] = hand.id
                    sides.append((side, hand.handedness))
        for side, ident in on.items():
            other = "left" if side == "right" else "right"
            swaps += last.get(other) == ident  # an id that was the other hand's
            last[side] = ident
        # both wholly in the image, and the left one not mostly hidden behind the right one
        if all(inside(t) for t in truths.values()) and reader.other_hands[i][0].visible.mean() >= 0.6:
            both_in_view += 1
            both_found += len(on) == 2
        if i % N == N - 1:
            tracker.reset()
            last = {}
    state["presence_head"] = False
    print(f"both hands in view in {both_in_view} frames, both followed in {both_found}, {swaps} id swaps")
    assert both_in_view >= N
    assert both_found / both_in_view >= 0.95
    assert swaps == 0
    assert np.mean([said == side for side, said in sides]) >= 0.95


def test_one_hand_is_followed_as_before_when_one_is_asked_for(roots, oracle) -> None:
    predictor, state = oracle
    reader = open_dataset("icvl", roots / "seq", "test")
    tracker = Tracker(predictor, max_hands=1, smooth=False)
    counts = []
    for i in range(N):
        state["truths"] = [(reader.joints_uvd[i], reader.centers[i]),
                           (reader.other_hands[i][0].joints_uvd, reader.other_hands[i][0].center)]
        counts.append(len(tracker.update(reader.load_depth(i)).hands))
    assert max(counts) == 1


def test_predict_max_hands_writes_every_hand_of_a_frame(roots, tmp_path) -> None:
    """`a2j predict --max-hands 2` (no --track): each frame's hands on their own, ids 0, 1 from the
    nearest; the first is the frame's pose; explicit centres and several hands do not go together."""
    from a2j.cli import main

    torch.manual_seed(0)
    spec = get_spec("nyu")
    ckpt = save_checkpoint(tmp_path / "m.safetensors", a2j_resnet18(num_joints=14, input_size=64),
                           metadata_for(spec, "resnet18", input_size=64))
    reader = open_dataset("nyu", roots / "frames", "test")
    two = [i for i in range(len(reader)) if reader.other_hands[i]][:4]
    frames = [str(reader.path(i)) for i in two]
    out = tmp_path / "out"
    assert main(["predict", str(ckpt), *frames, "--out", str(out), "--max-hands", "2", "--no-overlay"]) == 0
    counts = []
    for i in two:
        record = json.loads((out / f"{reader.path(i).stem}.json").read_text())
        hands = record["hands"]
        assert [h["id"] for h in hands] == list(range(len(hands))) and 1 <= len(hands) <= 2
        np.testing.assert_allclose(np.asarray(hands[0]["joints_uvd"]), np.asarray(record["joints_uvd"]), atol=1e-3)
        counts.append(len(hands))
    assert max(counts) == 2
    assert main(["predict", str(ckpt), frames[0], "--out", str(tmp_path / "x"), "--max-hands", "2",
                 "--center", "320,240,600"]) == 2
