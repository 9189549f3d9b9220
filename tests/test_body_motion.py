"""Body sequences (`a2j synth --motion` on a body layout): continuous poses in one room, no gaps, the
same bytes again, a second person beside the first; and the Tracker following two people through
them, with an oracle network (tests/test_people.py) answering each crop with the labels of the person
whose box holds the crop's centre."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from a2j.camera import uvd_to_xyz
from a2j.data.readers import open_dataset
from a2j.data.synth import write_dataset
from a2j.data.synth.frames import synth_frame
from a2j.data.synth.scene import preset
from a2j.inference.tracker import Tracker

pytestmark = pytest.mark.usefixtures("one_torch_thread")

N = 40  # frames per sequence


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("bodyseq")
    write_dataset("itop-side", root / "two", 4 * N, seed=2, split="test", progress=False, sequence_frames=N,
                  second_fraction=1.0)
    return root


def test_a_body_sequence_moves_smoothly_in_one_room() -> None:
    p = replace(preset("itop-side"), sequence_frames=N)
    frames = [synth_frame(p, 4, "test", i) for i in range(2 * N)]
    xyz = np.stack([f.joints_xyz for f in frames]) * 1000.0  # mm
    step = np.linalg.norm(np.diff(xyz, axis=0), axis=-1).max(axis=1)  # (2N - 1,) the fastest joint
    within = np.delete(step, N - 1)
    assert within.max() < 300.0, within.max()          # nothing jumps inside a sequence
    assert step[N - 1] > 3 * np.median(within)          # the next sequence is another person
    assert all(f.valid for f in frames)                 # ITOP's invalid frames would be gaps
    for a, b in zip(frames[: N - 1], frames[1:N], strict=True):  # the room stands still: the same background
        both = (a.label < 0) & (b.label < 0) & (a.surface > 0) & (b.surface > 0)
        assert both.mean() > 0.3
        np.testing.assert_allclose(a.surface[both], b.surface[both], rtol=0, atol=1e-4)


def test_body_sequences_are_the_same_bytes_again_and_have_no_gaps(seq, tmp_path) -> None:
    write_dataset("itop-side", tmp_path / "again", 4 * N, seed=2, split="test", progress=False, sequence_frames=N,
                  second_fraction=1.0)
    for name in ("ITOP_side_test_depth_map.h5", "ITOP_side_test_labels.h5", "a2j_people_test.json"):
        assert (seq / "two" / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name
    reader = open_dataset("itop-side", seq / "two", "test")
    assert len(reader) == 4 * N
    # the second person is in every frame of the sequences that have one, beside the first
    assert all(len(p) == 1 for p in reader.other_people)
    intr = reader.spec.intrinsics
    first = uvd_to_xyz(reader.joints_uvd, intr).mean(axis=1)
    second = uvd_to_xyz(np.stack([p[0].joints_uvd for p in reader.other_people]), intr).mean(axis=1)
    apart = np.linalg.norm(first - second, axis=-1)   # metres
    assert np.median(apart) > 0.6


def _truths(reader, i):
    return [(reader.joints_uvd[i], reader.boxes[i])] + [(p.joints_uvd, p.box) for p in reader.other_people[i]]


def test_the_tracker_follows_two_people_through_sequences(seq, body_oracle) -> None:
    predictor, state = body_oracle
    reader = open_dataset("itop-side", seq / "two", "test")
    w, h = reader.spec.image_size
    tracker = Tracker(predictor, max_hands=2, smooth=False)
    both_in_view = both_found = swaps = 0
    seen, followed = [0, 0], [0, 0]  # per person: frames wholly in view and mostly visible, and followed there
    last: dict[int, int] = {}
    for i in range(len(reader)):
        truths = _truths(reader, i)
        state["truths"] = truths
        frame = tracker.update(reader.load_depth(i), name=reader.names[i])
        on = {}
        for k, (joints, _) in enumerate(truths):
            ids = [hand.id for hand in frame.hands if float(np.abs(hand.joints_uvd[:, :2] - joints[:, :2]).max()) < 1.0]
            if ids:
                on[k] = ids[0]
        apart = truths[0][1][2] + 8 <= truths[1][1][0] or truths[1][1][2] + 8 <= truths[0][1][0]
        if not apart:  # two people whose pixels touch are one region: one box, one pose, no identity
            last = {}
        for k, ident in on.items():
            swaps += last.get(1 - k) == ident  # an id that was the other person's
            last[k] = ident
        inside = [bool(((j[:, 0] >= 0) & (j[:, 0] < w) & (j[:, 1] >= 0) & (j[:, 1] < h)).all()) for j, _ in truths]
        visible = [reader.extra(i)["visible_joints"].mean(), reader.other_people[i][0].visible.mean()]
        for k in (0, 1):
            if inside[k] and visible[k] >= 0.8 and apart:
                seen[k] += 1
                followed[k] += k in on
        if all(inside) and apart and min(visible) >= 0.8:
            both_in_view += 1
            both_found += len(on) == 2
        if i % N == N - 1:
            tracker.reset()
            last = {}
    print(f"both in view and apart in {both_in_view} frames, both followed in {both_found}, {swaps} id swaps; "
          f"each person in view and apart {seen}, followed {followed}")
    assert both_in_view >= N // 2 and min(seen) >= N // 2
    assert both_found / both_in_view >= 0.95
    assert min(f / s for f, s in zip(followed, seen, strict=True)) >= 0.95
    assert swaps == 0


def test_the_filter_is_the_same_for_a_metre_model_as_for_a_millimetre_one(body_oracle) -> None:
    """``--smooth-beta`` is per mm/s whatever the depth unit: a pose in metres is filtered as the same
    pose in millimetres (the One Euro filter's cutoff rises with speed, and speed has the unit)."""
    from a2j.inference.smoothing import OneEuroFilter

    predictor, _ = body_oracle
    tracker = Tracker(predictor, min_cutoff=1.0, beta=0.05)
    assert predictor.spec.depth_unit == "m"
    metres = OneEuroFilter(*tracker._smooth)
    millimetres = OneEuroFilter(1.0, 0.05)
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.normal(0.0, 20.0, (30, 15, 3)), axis=0) + np.array([0.0, 0.0, 3000.0])  # mm
    for t, pose in enumerate(walk):
        np.testing.assert_allclose(metres(pose / 1000.0, t / 30.0) * 1000.0, millimetres(pose, t / 30.0),
                                   rtol=1e-9, atol=1e-6)


def test_benchmark_live_measures_people_on_body_sequences(seq, tmp_path, capsys) -> None:
    import json

    import torch

    from a2j.checkpoint import metadata_for, save_checkpoint
    from a2j.cli import main
    from a2j.data.specs import get_spec
    from a2j.models import a2j_resnet18

    spec = get_spec("itop-side")
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "itop.safetensors", a2j_resnet18(num_joints=spec.num_joints, input_size=64),
                           metadata_for(spec, "resnet18", input_size=64))
    out = tmp_path / "live.json"
    assert main(["benchmark", "live", "--checkpoint", str(ckpt), "--data-root", str(seq / "two"), "--frames", "12",
                 "--max-hands", "2", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["mode"] for r in rows] == ["network only", "per-frame detection", "tracking", "tracking + filter"]
    assert all("second_error_mm" in r and "handedness" not in r for r in rows[1:])
    assert "2nd mm" in capsys.readouterr().out
