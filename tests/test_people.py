"""Several people for body models: `a2j synth --two-people` renders a second person beside the first
(labels in a2j_people_<split>.json), the body detector finds each person's box, and the Predictor and
the Tracker give each person a pose and an id. The network is an oracle answering each crop with the
labels of the person whose box holds the crop's centre (encoded by the codec in the crop's
coordinates), so what is measured is how the crops are found and told apart."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.data.boxes import auto_box, auto_boxes, box_iou
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec
from a2j.data.synth import write_dataset
from a2j.inference.tracker import Tracker
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ITOP = get_spec("itop-side")
FRAMES = 32


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    root = tmp_path_factory.mktemp("people")
    write_dataset("itop-side", root / "two", FRAMES, seed=5, split="test", progress=False, second_fraction=1.0)
    write_dataset("itop-side", root / "one", FRAMES, seed=5, split="test", progress=False)
    return root


def _pairs(reader) -> list[int]:
    return [i for i in range(len(reader)) if reader.other_people[i]]


def test_the_second_person_is_labelled_and_the_first_keeps_the_labels(roots) -> None:
    two, one = open_dataset("itop-side", roots / "two", "test"), open_dataset("itop-side", roots / "one", "test")
    pairs = _pairs(two)
    assert len(pairs) >= 0.7 * len(two)  # a frame where no place beside the first fits shows one person
    assert all(not p for p in one.other_people) and not any(two.other_hands)
    np.testing.assert_array_equal(two.joints_uvd, one.joints_uvd)
    np.testing.assert_array_equal(two.boxes, one.boxes)
    for i in range(len(two)):
        if i not in pairs:  # the same bytes where the draw gave no second person
            np.testing.assert_array_equal(two.load_depth(i), one.load_depth(i))
    for i in pairs:
        other = two.other_people[i][0]
        # the box is measured on the pixels, the joints come from the model: its visible joints lie in it
        uv, box = other.joints_uvd[other.visible, :2], other.box
        lo, hi = box[:2] - 3, box[2:] + 3
        inside = ((uv >= lo) & (uv <= hi)).all(axis=1)
        assert inside.mean() >= 0.9, (i, uv, box)
        assert box_iou(box, two.boxes[i]) == 0.0  # the two stand apart in the image
        # its depth is that of its own pixels (metres), not of the first person
        u, v = np.clip(np.round(uv).astype(int), 0, [319, 239]).T
        near = np.abs(two.load_depth(i)[v, u] - other.joints_uvd[other.visible, 2]) < 0.3
        assert near.mean() >= 0.7
        assert not np.allclose(other.joints_uvd, two.joints_uvd[i])


def test_a_bad_people_file_names_the_file_the_frame_and_the_field(roots, tmp_path) -> None:
    import shutil

    root = tmp_path / "bad"
    shutil.copytree(roots / "two", root)
    path = root / "a2j_people_test.json"
    record = json.loads(path.read_text())
    name = next(iter(record["frames"]))
    record["frames"][name][0]["box"] = [10, 10, 5, 20]
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=rf"a2j_people_test.json: frames\['{name}'\]\[0\]: box .* non-empty"):
        open_dataset("itop-side", root, "test")
    del record["frames"][name][0]["box"]
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=rf"frames\['{name}'\]\[0\]: 'box'"):
        open_dataset("itop-side", root, "test")


def test_the_detector_gives_each_person_a_box_nearest_first() -> None:
    depth = np.full((240, 320), 4.0, np.float32)       # a wall
    depth[40:220, 200:260] = 3.0                        # a person at 3 m
    depth[30:200, 60:120] = 2.0                         # a nearer one at 2 m
    boxes = auto_boxes(depth, ITOP, max_people=3, margin=0)
    np.testing.assert_array_equal(np.array(boxes), [[60, 30, 120, 200], [200, 40, 260, 220]])
    np.testing.assert_array_equal(auto_boxes(depth, ITOP, max_people=1, margin=0), [[60, 30, 120, 200]])
    np.testing.assert_array_equal(auto_box(depth, ITOP, margin=0), [60, 30, 120, 200])
    # pixels that touch are one region, so one box, whatever their depths
    depth[40:220, 120:200] = 3.0
    np.testing.assert_array_equal(auto_boxes(depth, ITOP, max_people=2, margin=0), [[60, 30, 260, 220]])


def test_the_detector_finds_both_rendered_people(roots) -> None:
    reader = open_dataset("itop-side", roots / "two", "test")
    found = []
    for i in _pairs(reader):
        boxes = auto_boxes(reader.load_depth(i), reader.spec, max_people=2, margin=0)
        truths = [reader.boxes[i], reader.other_people[i][0].box]
        found.append(all(max(box_iou(t, b) for b in boxes) >= 0.5 for t in truths))
    assert np.mean(found) >= 0.9, found


def _truths(reader, i: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(reader.joints_uvd[i], reader.boxes[i])] + [(p.joints_uvd, p.box) for p in reader.other_people[i]]


def _on(pose: np.ndarray, truth: np.ndarray) -> bool:
    return float(np.abs(pose[:, :2] - truth[:, :2]).max()) < 1.0


def test_the_predictor_gives_each_person_a_pose(roots, body_oracle) -> None:
    predictor, state = body_oracle
    reader = open_dataset("itop-side", roots / "two", "test")
    both = []
    for i in _pairs(reader):
        state["truths"] = _truths(reader, i)
        people = predictor.predict_hands(reader.load_depth(i), max_hands=2, name=reader.names[i])
        both.append(len(people) == 2 and all(any(_on(p.joints_uvd, t) for p in people) for t, _ in state["truths"]))
        nearest = predictor.predict_hands(reader.load_depth(i), max_hands=1, name=reader.names[i])
        assert len(nearest) == 1
        # the same box twice is one person
        twice = predictor.predict_hands(reader.load_depth(i), max_hands=2, priors=[reader.boxes[i]] * 2)
        assert len(twice) == 1
    assert np.mean(both) >= 0.9, both


@pytest.mark.parametrize("track", [True, False])
def test_the_tracker_follows_two_people_each_with_its_own_id(roots, body_oracle, track) -> None:
    """A scene that slides 2 px a frame: both people are found once and then followed, ids kept; without
    tracking each frame is detected again, and a person found where one was keeps the id."""
    predictor, state = body_oracle
    reader = open_dataset("itop-side", roots / "two", "test")
    i = next(i for i in _pairs(reader) if max(b[2] for _, b in _truths(reader, i)) < 320 - 30)  # room to slide
    depth, truths = reader.load_depth(i), _truths(reader, i)
    tracker = Tracker(predictor, max_hands=2, smooth=False, track=track)
    ids: dict[int, set[int]] = {0: set(), 1: set()}
    for t in range(12):
        shift = np.array([2.0 * t, 0.0, 0.0])
        state["truths"] = [(j + shift, b + np.r_[shift[:2], shift[:2]]) for j, b in truths]
        # slid right, the columns that come in at the left edge repeat it (the wall and floor go on)
        frame = tracker.update(np.pad(depth, ((0, 0), (2 * t, 0)), mode="edge")[:, :depth.shape[1]], name=f"t{t}")
        assert len(frame.hands) == 2, t
        for k, (joints, _) in enumerate(state["truths"]):
            ids[k] |= {h.id for h in frame.hands if _on(h.joints_uvd, joints)}
        assert all(h.redetected != (track and t > 0) for h in frame.hands)
    assert ids[0] and ids[1] and len(ids[0]) == 1 and len(ids[1]) == 1 and ids[0] != ids[1], ids
    assert tracker.redetections == (1 if track else 12)


def test_a_person_who_comes_into_view_beside_a_followed_one_is_found(roots, body_oracle) -> None:
    """The whole-frame search tells a new person from the followed one by their boxes' overlap, however
    near the two stand: the pair that stands closest for its size is taken (the middles of the two boxes
    nearer than the first box is high)."""
    predictor, state = body_oracle
    two, one = open_dataset("itop-side", roots / "two", "test"), open_dataset("itop-side", roots / "one", "test")

    def closeness(i: int) -> float:
        a, b = two.boxes[i], two.other_people[i][0].box
        return float(np.linalg.norm((a[:2] + a[2:]) / 2 - (b[:2] + b[2:]) / 2) / (a[3] - a[1]))

    i = min(_pairs(two), key=closeness)
    assert closeness(i) < 0.7
    tracker = Tracker(predictor, max_hands=2, smooth=False)
    first_id, found_at = None, None
    for t in range(8):
        alone = t < 3  # the second person walks in at frame 3
        state["truths"] = _truths(one if alone else two, i)
        frame = tracker.update((one if alone else two).load_depth(i), name=f"t{t}")
        a = [h.id for h in frame.hands if _on(h.joints_uvd, two.joints_uvd[i])]
        assert len(a) == 1, t
        first_id = a[0] if first_id is None else first_id
        assert a[0] == first_id  # the first person keeps the id
        if not alone and found_at is None and any(_on(h.joints_uvd, two.other_people[i][0].joints_uvd)
                                                  for h in frame.hands):
            found_at = t
    assert found_at is not None and found_at - 3 <= 2, found_at


def test_benchmark_people_scores_an_exact_network_as_exact(roots, body_oracle, monkeypatch) -> None:
    """With the oracle as the network every person found gets the labels back: the figures must say
    so (errors of the codec's rounding only, every joint within 10 cm), alone and beside another."""
    import a2j.inference.people_benchmark as bench

    predictor, state = body_oracle
    two = open_dataset("itop-side", roots / "two", "test")
    load = type(two).load_depth  # the benchmark opens the splits again: the oracle learns each frame's people here

    def load_depth(reader, i):
        others = reader.other_people[i] if reader.root == two.root else []
        state["truths"] = [(reader.joints_uvd[i], reader.boxes[i])] + [(p.joints_uvd, p.box) for p in others]
        return load(reader, i)

    monkeypatch.setattr(type(two), "load_depth", load_depth)
    monkeypatch.setattr(bench, "Predictor", lambda *a, **k: predictor)
    row = bench.people_benchmark(bench.PeopleBenchmarkSettings(checkpoint="oracle", data_root=str(roots / "two"),
                                                               dataset="itop-side", alone=str(roots / "one")),
                                 log=lambda line: None)
    assert row["frames"] == len(_pairs(two))
    assert row["both_found"] >= 0.9 and row["boxes_found"] >= 0.9
    for who in ("first", "alone"):
        assert row[f"{who}_error_mm"] < 1.0 and row[f"{who}_map"] == 1.0, row
    assert row["second_error_mm"] < 1.0 and row["second_map"] >= 0.9 * row["both_found"], row
    text = bench.format_people(row)
    assert "both" in text.splitlines()[0] and f"{row['frames']}" in text.splitlines()[1]


def test_benchmark_people_refuses_a_split_without_two_people(roots, tmp_path, capsys) -> None:
    from a2j.cli import main

    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "itop.safetensors", a2j_resnet18(num_joints=ITOP.num_joints, input_size=64),
                           metadata_for(ITOP, "resnet18", input_size=64))
    assert main(["benchmark", "people", "--checkpoint", str(ckpt), "--data-root", str(roots / "one"),
                 "--dataset", "itop-side"]) == 2
    err = capsys.readouterr().err
    assert "no frame of itop-side 'test' shows a second person" in err and "Traceback" not in err


def test_a_missed_person_counts_against_the_map_and_not_in_the_error() -> None:
    from a2j.inference.people_benchmark import _figures

    assert _figures([np.array([50.0, 150.0]), None]) == (100.0, 0.25)
    assert _figures([None, None]) == (None, 0.0)


def test_each_followed_person_claims_one_box_so_an_overlapping_one_is_new(body_oracle) -> None:
    """Hand-computed: the followed person's box A = [100, 40, 200, 220]; the search finds A again
    (IoU 0.92) and a second person's box overlapping A by IoU 9000 / 27000 = 0.33, over the 0.3 that
    says "one person". A claims its own box only, so the second is new and nobody is unseen."""
    from types import SimpleNamespace

    predictor, _ = body_oracle
    tracker = Tracker(predictor, max_hands=2)
    followed = [(None, SimpleNamespace(prior=np.array([100.0, 40.0, 200.0, 220.0])), False)]
    again, other = np.array([102.0, 42.0, 198.0, 218.0]), np.array([150.0, 40.0, 250.0, 220.0])
    assert box_iou(followed[0][1].prior, other) == pytest.approx(1 / 3)
    new, unseen = tracker._new_and_unseen(followed, [other, again], None)
    assert [list(b) for b in new] == [list(other)] and unseen == []
    new, unseen = tracker._new_and_unseen(followed, [other], None)  # only the other one: it is taken as A's
    assert new == [] and unseen == []


def test_benchmark_people_refuses_an_alone_split_of_other_frames(roots, tmp_path, capsys) -> None:
    from a2j.cli import main

    other = tmp_path / "other"
    write_dataset("itop-side", other, FRAMES, seed=6, split="test", progress=False)  # another seed: other people
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "itop.safetensors", a2j_resnet18(num_joints=ITOP.num_joints, input_size=64),
                           metadata_for(ITOP, "resnet18", input_size=64))
    assert main(["benchmark", "people", "--checkpoint", str(ckpt), "--data-root", str(roots / "two"),
                 "--dataset", "itop-side", "--alone", str(other)]) == 2
    err = capsys.readouterr().err
    assert f"--alone {other}: not the same frames" in err and "Traceback" not in err
