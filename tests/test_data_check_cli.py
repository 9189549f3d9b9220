"""`a2j data check` on a small ICVL test split with known faults: it reports each with its file
and field, never crashes, and exits non-zero; a clean split passes."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from a2j.cli import main
from a2j.data.check import check_dataset
from a2j.data.readers import open_dataset

W, H, K = 320, 240, 16


def _line(path: str, uvd: np.ndarray) -> str:
    return path + " " + " ".join(f"{x:.3f}" for x in uvd.reshape(-1)) + "\n"


@pytest.fixture()
def icvl_root(tmp_path):
    folder = tmp_path / "Testing" / "Depth" / "test_seq_1"
    folder.mkdir(parents=True)
    (tmp_path / "Testing" / "Depth" / "test_seq_2").mkdir()
    labels = np.tile([100.0, 100.0, 400.0], (3, K, 1))
    for i in range(3):
        d = np.zeros((H, W), np.uint16)
        d[100:140, 80:120] = 300 + 100 * i
        cv2.imwrite(str(folder / f"image_{i:04d}.png"), d)
    (tmp_path / "Testing" / "test_seq_1.txt").write_text(
        "".join(_line(f"test_seq_1/image_{i:04d}.png", labels[i]) for i in range(3)))
    (tmp_path / "Testing" / "test_seq_2.txt").write_text("")
    return tmp_path, labels


def test_clean_split_passes(icvl_root, capsys):
    root, _ = icvl_root
    report = check_dataset("icvl", root, "test", progress=False)
    assert report.ok and report.frames == 3 and report.checked == 3
    assert (report.depth_min, report.depth_max) == (300, 500)
    assert main(["data", "check", "--dataset", "icvl", "--split", "test", "--no-progress",
                 "--data-root", str(root)]) == 0
    assert "OK" in capsys.readouterr().out


def test_faults_are_reported_with_file_and_field(icvl_root, tmp_path, capsys):
    root, labels = icvl_root
    folder = root / "Testing" / "Depth" / "test_seq_1"
    (folder / "image_0001.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")  # corrupt
    labels[2, 4, 0] = 400.0                                                         # u beyond 319
    text = "".join(_line(f"test_seq_1/image_{i:04d}.png", labels[i]) for i in range(3))
    text += _line("test_seq_1/image_0009.png", labels[0])                          # missing file
    (root / "Testing" / "test_seq_1.txt").write_text(text)
    report = check_dataset("icvl", root, "test", progress=False)
    assert report.frames == 4 and report.checked == 2 and not report.ok
    messages = [str(p) for p in report.problems]
    assert any("image_0001.png: not a readable image" in m for m in messages)
    assert any("image_0009.png: file not found" in m for m in messages)
    assert any(m.startswith("test_seq_1/image_0002.png: joints_uvd: joint 4 (index root) at u=400.0")
               for m in messages)
    out_json = tmp_path / "report.json"
    code = main(["data", "check", "--dataset", "icvl", "--split", "test", "--no-progress",
                 "--json", str(out_json), "--data-root", str(root)])
    assert code == 1
    assert "3 problem(s) found" in capsys.readouterr().out
    saved = json.loads(out_json.read_text())
    assert saved["ok"] is False and len(saved["problems"]) == 3


def test_unreadable_labels_are_a_problem_not_a_crash(icvl_root):
    root, _ = icvl_root
    (root / "Testing" / "test_seq_2.txt").write_text("test_seq_2/image_0000.png 1 2\n")
    report = check_dataset("icvl", root, "test", progress=False)
    assert not report.ok and report.problems[0].field == "open"
    assert "test_seq_2.txt, line 1" in str(report.problems[0])
    assert main(["data", "check", "--dataset", "icvl", "--split", "test", "--no-progress",
                 "--data-root", str(root)]) == 1


def test_unknown_dataset_is_a_usage_error(icvl_root, capsys):
    root, _ = icvl_root
    with pytest.raises(ValueError, match="unknown dataset 'icvI'; known: nyu, icvl"):
        check_dataset("icvI", root, "test", progress=False)
    assert main(["data", "check", "--dataset", "icvI", "--split", "test", "--no-progress",
                 "--data-root", str(root)]) == 2
    assert "unknown dataset 'icvI'" in capsys.readouterr().err


def test_empty_and_nan_frames_and_bad_label_depth(tmp_path):
    (tmp_path / "depth").mkdir()
    np.save(tmp_path / "depth" / "empty.npy", np.zeros((60, 80), np.float32))
    nan = np.full((60, 80), 500, np.float32)
    nan[3, 4] = np.nan
    np.save(tmp_path / "depth" / "nan.npy", nan)
    meta = {"kind": "hand", "depth_unit": "mm", "intrinsics": [100, 100, 40, 30], "joint_names": ["a"]}
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    (tmp_path / "test.txt").write_text("depth/empty.npy 10 10 500\ndepth/nan.npy 10 10 -200\n")
    report = check_dataset("custom", tmp_path, "test", progress=False)
    messages = [str(p) for p in report.problems]
    assert any("empty.npy: depth: frame depth/empty.npy has no valid pixel" in m for m in messages)
    # a NaN pixel is "no measurement", as 0 is: not a fault of the frame
    assert not any("nan.npy: depth" in m for m in messages)
    assert open_dataset("custom", tmp_path, "test")[1].load_depth()[3, 4] == 0
    assert any("depth/nan.npy: joints_uvd: joint 0 (a) has depth -200 <= 0" in m for m in messages)
    assert any("depth/nan.npy: center: unusable centre prior" in m for m in messages)
    assert report.depth_min == report.depth_max == 500
    assert check_dataset("custom", tmp_path, "test", limit=1, progress=False).checked == 1
