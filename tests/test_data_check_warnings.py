"""`a2j data check` names implausible custom data with its numbers (labels in metres, fx in the
wrong unit, a principal point off the image, PNGs in 0.1 mm, frames listed twice or in both
splits), raises no warning on any synthetic layout, and refuses unknown meta.json keys."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from a2j.cli import main
from a2j.data.check import check_dataset
from a2j.data.synth.generate import write_dataset

LAYOUTS = [("nyu", {}), ("icvl", {}), ("msra", {"test_subject": 0}), ("hands2017", {}), ("itop-side", {}),
           ("itop-top", {}), ("k2hpd", {})]


@pytest.fixture(scope="module")
def hand_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("custom") / "hands"
    write_dataset("custom", root, 4, split="both", test_frames=3, progress=False)
    return root


def _copy(hand_root, tmp_path):
    root = tmp_path / "hands"
    shutil.copytree(hand_root, root)
    return root


def _meta(root, **changes):
    meta = json.loads((root / "meta.json").read_text())
    meta.update(changes)
    (root / "meta.json").write_text(json.dumps(meta))
    return meta


def _label_lines(root, split="test"):
    return [line for line in (root / f"{split}.txt").read_text().splitlines() if not line.startswith("#")]


def _warnings(root, split="test"):
    report = check_dataset("custom", root, split, progress=False)
    assert report.ok, report.summary()  # warnings never make readable data a failure
    return [str(w) for w in report.warnings]


@pytest.mark.parametrize(("name", "options"), LAYOUTS + [("custom-body", {})])
def test_synthetic_layouts_raise_no_warning(name, options, tmp_path):
    kind = "body" if name == "custom-body" else "hand"
    dataset = "custom" if name == "custom-body" else name
    write_dataset(dataset, tmp_path, 3, split="both", kind=kind, progress=False)
    for split in ("train", "test"):
        report = check_dataset(dataset, tmp_path, split, progress=False, **options)
        assert report.ok and report.checked == report.frames > 0 and report.warnings == [], report.summary()


def test_clean_custom_hands_raise_no_warning(hand_root):
    assert _warnings(hand_root) == [] and _warnings(hand_root, "train") == []


def test_labels_in_metres(hand_root, tmp_path):
    root = _copy(hand_root, tmp_path)
    rows = [line.split() for line in _label_lines(root)]
    for row in rows:
        values = np.array(row[1:], float).reshape(-1, 3)
        values[:, 2] /= 1000.0
        row[1:] = [f"{v:.6f}" for v in values.reshape(-1)]
    (root / "test.txt").write_text("".join(" ".join(r) + "\n" for r in rows))
    found = [w for w in _warnings(root) if "label depths are" in w]
    assert len(found) == 1 and "0.001x" in found[0] and "depth_unit 'mm'" in found[0], found


def test_fx_in_another_unit_gives_tiny_crops(hand_root, tmp_path):
    root = _copy(hand_root, tmp_path)
    meta = json.loads((root / "meta.json").read_text())
    fx, fy, cx, cy = meta["intrinsics"]
    _meta(root, intrinsics=[fx / 10, fy / 10, cx, cy])
    labels = np.array([line.split()[1:] for line in _label_lines(root)], float)
    centre_d = np.median(labels.reshape(len(labels), -1, 3)[:, :, 2].mean(axis=1))
    expected = 2 * 100 * (fx / 10) / centre_d  # cube ±100 mm: a few pixels at the hand's depth
    found = [w for w in _warnings(root) if "hand crops are about" in w]
    assert len(found) == 1, _warnings(root)
    assert abs(float(found[0].split("about ")[1].split(" px")[0]) - expected) <= 0.15 * expected + 1


def test_principal_point_outside_the_image(hand_root, tmp_path):
    root = _copy(hand_root, tmp_path)
    fx, fy, _, cy = json.loads((root / "meta.json").read_text())["intrinsics"]
    _meta(root, intrinsics=[fx, fy, 900.0, cy])
    assert any("principal point (cx, cy) = (900," in w and "outside the 640x480 image" in w for w in _warnings(root))


def test_png_in_tenths_of_a_millimetre(hand_root, tmp_path):
    root = _copy(hand_root, tmp_path)
    for png in (root / "depth").glob("*.png"):
        depth = cv2.imread(str(png), cv2.IMREAD_UNCHANGED).astype(np.uint32) * 10
        cv2.imwrite(str(png), np.minimum(depth, 65535).astype(np.uint16))
    found = _warnings(root)
    assert any("label depths are 0.1" in w for w in found), found  # about 0.1x: a few joints off the hand
    assert any("nearest valid pixel" in w and "no hand within 2.5 m" in w for w in found), found


def test_duplicate_lines_and_test_frames_in_train(hand_root, tmp_path):
    root = _copy(hand_root, tmp_path)
    test_lines = _label_lines(root)
    (root / "test.txt").write_text((root / "test.txt").read_text() + test_lines[0] + "\n")
    centers = root / "centers_test.txt"  # one prior per listed line
    centers.write_text(centers.read_text() + _label_lines(root, "centers_test")[0] + "\n")
    (root / "train.txt").write_text((root / "train.txt").read_text() + "\n".join(test_lines[1:3]) + "\n")
    found = _warnings(root)
    first, second = test_lines[0].split()[0], test_lines[1].split()[0]
    assert any(f"frame {first} is listed 2 times in split 'test'" in w for w in found), found
    assert any(f"2 frame(s) of split 'test' are also listed in split 'train' (first: {second})" in w
               for w in found), found
    assert _warnings(hand_root) == []  # the control: the untouched copy


@pytest.mark.parametrize("typo", ["cube_xyz", "mean ", "depth_units"])
def test_unknown_meta_keys_are_refused(hand_root, tmp_path, typo, capsys):
    root = _copy(hand_root, tmp_path)
    _meta(root, **{typo: 1})
    assert main(["data", "stats", "--dataset", "custom", "--split", "train", "--data-root", str(root),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{root / 'meta.json'}: unknown field(s) {typo!r}" in err
    assert "known: name, kind, depth_unit" in err and "cube_xy" in err


def test_warnings_reach_the_command_line(hand_root, tmp_path, capsys):
    root = _copy(hand_root, tmp_path)
    fx, fy, _, cy = json.loads((root / "meta.json").read_text())["intrinsics"]
    _meta(root, intrinsics=[fx, fy, -5.0, cy])
    out = tmp_path / "check.json"
    assert main(["data", "check", "--dataset", "custom", "--split", "test", "--data-root", str(root),
                 "--no-progress", "--json", str(out)]) == 0
    assert "  warning: " in capsys.readouterr().out
    assert any("principal point" in w for w in json.loads(out.read_text())["warnings"])
