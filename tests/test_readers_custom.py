"""Custom layout (docs/datasets.md): meta.json, depth frames, <split>.txt, optional prior files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from a2j.data.readers import open_dataset
from a2j.data.readers.custom import spec_from_meta
from a2j.data.synth import write_dataset

W, H = 160, 120
INTR = [200.0, -210.0, 80.0, 60.0]


def _meta(root, **fields) -> None:
    meta = {"kind": "hand", "depth_unit": "mm", "intrinsics": INTR, "joint_names": ["a", "b"],
            "skeleton": [[0, 1]]} | fields
    (root / "meta.json").write_text(json.dumps(meta))


@pytest.fixture()
def hand_root(tmp_path):
    (tmp_path / "depth").mkdir()
    for i in range(3):
        d = np.zeros((H, W), np.uint16)
        d[30, 40] = 600 + i
        cv2.imwrite(str(tmp_path / "depth" / f"f{i}.png"), d)
    _meta(tmp_path, mean=1.5, std=20.0, cube_xy=90)
    (tmp_path / "train.txt").write_text(
        "# frame u1 v1 d1 u2 v2 d2\n"
        "depth/f0.png 10 20 600 30 40 650\n"
        "depth/f1.png 11 21 601 31 41 651\n"
        "depth/f2.png 12 22 602 32 42 652\n")
    return tmp_path


def test_hand_frames_labels_and_spec(hand_root):
    reader = open_dataset("custom", hand_root, "train")
    assert len(reader) == 3 and reader.names[1] == "depth/f1.png"
    spec = reader.spec
    assert (spec.kind, spec.joint_names, spec.image_size, spec.cube_xy, spec.mean, spec.std) == \
        ("hand", ("a", "b"), (W, H), 90.0, 1.5, 20.0)
    s = reader[2]
    assert s.load_depth()[30, 40] == 602
    np.testing.assert_array_equal(s.joints_uvd, [[12, 22, 602], [32, 42, 652]])
    u, v, d = s.joints_uvd.T
    np.testing.assert_allclose(s.joints_xyz, np.stack([(u - 80) * d / 200, (v - 60) * d / -210, d], -1))
    np.testing.assert_allclose(s.center, [22, 32, 627])


def test_centre_file_and_unlabelled_list(hand_root):
    (hand_root / "test.txt").write_text("depth/f2.png\ndepth/f0.png\n")
    (hand_root / "centers_test.txt").write_text("# u v d\n50 60 700\n51 61 701\n")
    reader = open_dataset("custom", hand_root, "test")
    assert reader.joints_uvd is None
    np.testing.assert_array_equal(reader[1].center, [51, 61, 701])


def test_body_in_metres_from_npy(tmp_path):
    (tmp_path / "depth").mkdir()
    frame = np.full((H, W), 2.25, np.float32)
    np.save(tmp_path / "depth" / "a.npy", frame)
    cv2.imwrite(str(tmp_path / "depth" / "b.png"), np.full((H, W), 1500, np.uint16))
    _meta(tmp_path, kind="body", depth_unit="m")
    (tmp_path / "test.txt").write_text("depth/a.npy 10 10 2.0 50 60 2.5\ndepth/b.png 20 20 1.5 40 40 1.5\n")
    reader = open_dataset("custom", tmp_path, "test")
    assert reader.spec.depth_scale == 50.0 and reader.spec.input_size == 288
    assert reader[0].load_depth()[5, 5] == np.float32(2.25)
    assert reader[1].load_depth()[5, 5] == np.float32(1.5)  # PNG mm -> m
    np.testing.assert_array_equal(reader[0].box, [0, 0, 65, 75])


@pytest.mark.parametrize(("fields", "message"), [
    ({"kind": "paw"}, "field 'kind' must be 'hand' or 'body'"),
    ({"intrinsics": [1, 0, 2, 3]}, "field 'intrinsics' must be"),
    ({"joint_names": []}, "field 'joint_names' must be a non-empty list"),
    ({"skeleton": [[0, 5]]}, "field 'skeleton' must be a list of"),
    ({"std": -1}, "field 'std' must be positive"),
    ({"input_size": 100}, "field 'input_size' must be a positive multiple of 16"),
    ({"depth_unit": "m"}, "field 'depth_unit' must be 'mm' for hands"),
    ({"image_size": 5}, "field 'image_size' must be \\[W, H\\]"),
])
def test_bad_meta_names_the_field(hand_root, fields, message):
    _meta(hand_root, **fields)
    with pytest.raises(ValueError, match=r"meta\.json: " + message):
        open_dataset("custom", hand_root, "train")


def test_wrong_number_of_label_values(hand_root):
    with open(hand_root / "train.txt", "a") as f:
        f.write("depth/f0.png 1 2 3\n")
    with pytest.raises(ValueError, match=r"train\.txt, line 5: expected a name and 6 numbers, got 4 fields"):
        open_dataset("custom", hand_root, "train")


def test_unknown_option_and_dataset(hand_root):
    with pytest.raises(ValueError, match="unknown reader option"):
        open_dataset("custom", hand_root, "train", kinect=2)
    with pytest.raises(ValueError, match="unknown dataset 'mnist'"):
        open_dataset("mnist", hand_root)


def test_sequence_protocol_and_copies(hand_root):
    reader = open_dataset("custom", hand_root, "train")
    assert reader[-1].name == "depth/f2.png" and [s.name for s in reader[0:2]] == ["depth/f0.png", "depth/f1.png"]
    assert [s.name for s in reader] == reader.names
    with pytest.raises(IndexError):
        reader[3]
    s = reader[0]
    s.joints_uvd[:] = 0  # editing a sample leaves the reader's labels alone
    assert reader.joints_uvd[0, 0, 2] == 600


@pytest.mark.parametrize(("field", "value", "unit"), [("cube_depth", 0.15, "mm"), ("cube_xy", 0.1, "mm"),
                                                      ("cube_depth", 5000.0, "mm")])
def test_a_cube_in_the_wrong_unit_is_refused_by_name(tmp_path, capsys, field, value, unit) -> None:
    """cube_depth: 0.15 (metres in a mm field) is named, not turned into a near-zero std by data stats."""
    from a2j.cli import main

    write_dataset("custom", tmp_path / "c", 2, split="test", progress=False)
    meta_path = tmp_path / "c" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta.update({field: value, "depth_unit": unit})
    meta_path.write_text(json.dumps(meta))
    for argv, status in ((["data", "check"], 1), (["data", "stats"], 2)):  # check: "found problems"
        assert main([*argv, "--dataset", "custom", "--data-root", str(tmp_path / "c"), "--split", "test",
                     "--no-progress"]) == status
        said = capsys.readouterr()
        assert field in said.out + said.err
    with pytest.raises(ValueError, match=rf"meta.json.*{field}.*{value:g}"):
        spec_from_meta(meta_path, meta)
