"""`a2j predict` on files of every supported layout, written here: outputs and error messages."""

from __future__ import annotations

import csv
import json

import cv2
import h5py
import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.models import a2j_resnet18

S = 64


def _frame(dataset: str, index: int):
    """Test frame ``index`` of the synthetic ``dataset`` (a2j.data.synth, seed 0): depth, true centre/box."""
    return synth_frame(preset(dataset), 0, "test", index)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _ckpt(path, dataset):
    spec = get_spec(dataset)
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, depth=not spec.is_2d, input_size=S)
    return str(save_checkpoint(path, model, metadata_for(spec, "resnet18", input_size=S)))


def test_hand_folder_of_mixed_formats(tmp_path):
    ckpt = _ckpt(tmp_path / "nyu.safetensors", "nyu")
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "a_raw.png"), _frame("nyu", 0).depth.astype(np.uint16))
    f1 = _frame("nyu", 1)
    v = f1.depth.astype(np.uint16)
    cv2.imwrite(str(frames / "b_packed.png"), np.stack([v & 255, v >> 8, np.zeros_like(v)], -1).astype(np.uint8))
    np.save(frames / "c_stack.npy", np.stack([_frame("nyu", i).depth for i in (2, 3)]))
    d4 = _frame("msra", 4).depth  # 320x240, a segmented hand like MSRA's; the file holds its bounding box
    rows, cols = np.nonzero(d4 > 0)
    left, top, right, bottom = cols.min(), rows.min(), cols.max() + 1, rows.max() + 1
    header = np.array([320, 240, left, top, right, bottom], dtype="<i4")  # width, height, left, top, right, bottom
    (frames / "000000_depth.bin").write_bytes(header.tobytes() + d4[top:bottom, left:right].astype("<f4").tobytes())
    out = tmp_path / "out"
    assert main(["predict", ckpt, str(frames), "--out", str(out), "--anchor-joint", "palm", "--threads", "1"]) == 0
    names = ["000000_depth", "a_raw", "b_packed", "c_stack_000000", "c_stack_000001"]
    for name in names:
        record = json.loads((out / f"{name}.json").read_text())
        assert len(record["joints_uvd"]) == 14 and len(record["joints_xyz"]) == 14
        assert len(record["joint_confidence"]) == 14 and all(0 < c <= 1 for c in record["joint_confidence"])
        assert record["dataset"] == "nyu" and record["depth_unit"] == "mm"
        overlay = cv2.imread(str(out / f"{name}.png"))
        assert overlay.shape[2] == 3 and overlay.shape[1] >= 640
    with open(out / "predictions.csv") as f:
        rows = list(csv.reader(f))
    assert [r[0] for r in rows[1:]] == names
    assert rows[0][1:4] == ["pinky tip_u", "pinky tip_v", "pinky tip_d"] and len(rows[0]) == 1 + 14 * 6 + 1
    # the packed PNG decoded to mm: its crop is centred at the hand's depth
    packed = json.loads((out / "b_packed.json").read_text())
    assert abs(packed["crop"]["center_depth"] - f1.center[2]) < 30


def test_body_h5_with_box_and_npz_table(tmp_path):
    ckpt = _ckpt(tmp_path / "itop.safetensors", "itop-side")
    frame = _frame("itop-side", 0)
    depth, box = frame.depth, frame.box
    path = tmp_path / "ITOP_side_test_depth_map.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=np.stack([depth, depth]).astype(np.float16))
    out = tmp_path / "out"
    box_arg = ",".join(f"{b:.1f}" for b in box)
    assert main(["predict", ckpt, str(path), "--box", box_arg, "--out", str(out), "--table", "npz",
                 "--no-overlay"]) == 0
    table = np.load(out / "predictions.npz")
    assert table["joints_uvd"].shape == (2, 15, 3) and table["joints_xyz"].shape == (2, 15, 3)
    np.testing.assert_allclose(table["crops"][:, :4], np.round(np.stack([box, box]), 1))
    assert not list(out.glob("*.png"))


def test_wrong_units_message_and_exit_code(tmp_path, capsys):
    ckpt = _ckpt(tmp_path / "nyu.safetensors", "nyu")
    np.save(tmp_path / "metres.npy", _frame("nyu", 0).depth / 1000.0)
    assert main(["predict", ckpt, str(tmp_path / "metres.npy"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "metres.npy" in err and "expects millimetres" in err
    # the suggested fix works
    assert main(["predict", ckpt, str(tmp_path / "metres.npy"), "--out", str(tmp_path / "o"),
                 "--depth-scale", "1000"]) == 0


def test_skip_bad_goes_on_and_reports(tmp_path, capsys):
    ckpt = _ckpt(tmp_path / "nyu.safetensors", "nyu")
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "empty.png"), np.zeros((480, 640), np.uint16))
    cv2.imwrite(str(frames / "hand.png"), _frame("nyu", 0).depth.astype(np.uint16))
    assert main(["predict", ckpt, str(frames), "--out", str(tmp_path / "o")]) == 2
    assert "empty.png" in capsys.readouterr().err
    assert main(["predict", ckpt, str(frames), "--out", str(tmp_path / "o"), "--skip-bad"]) == 0
    assert "skipped" in capsys.readouterr().err and (tmp_path / "o" / "hand.json").is_file()
    assert not (tmp_path / "o" / "empty.json").exists()


def test_error_stands_on_its_own_line_after_the_progress_bar(tmp_path, capsys):
    ckpt = _ckpt(tmp_path / "itop.safetensors", "itop-side")
    depth = _frame("itop-side", 0).depth
    path = tmp_path / "ITOP_side_test_depth_map.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=np.stack([depth, depth]).astype(np.float16))
    # a box right of the 320x240 frame: refused, and the message names the frame of the file
    assert main(["predict", ckpt, str(path), "--box", "400,20,500,230", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    pieces = err.replace("\r", "\n").split("\n")
    assert any(p.startswith(f"a2j predict: error: {path}[0]: itop-side: crop box") for p in pieces), err
    assert "100%" not in err  # the bar does not claim to have finished


def test_skip_bad_also_skips_unreadable_and_8bit_frames(tmp_path, capsys):
    ckpt = _ckpt(tmp_path / "nyu.safetensors", "nyu")
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "hand.png"), _frame("nyu", 0).depth.astype(np.uint16))
    cv2.imwrite(str(frames / "levels.png"), np.full((480, 640), 100, np.uint8))  # 8-bit: not mm
    assert main(["predict", ckpt, str(frames), "--out", str(tmp_path / "o")]) == 2
    assert "levels.png: an 8-bit gray PNG" in capsys.readouterr().err
    (frames / "cut.npy").write_bytes(b"\x93NUMPY")  # a truncated download
    assert main(["predict", ckpt, str(frames), "--out", str(tmp_path / "o")]) == 2
    assert "cut.npy: not a readable .npy" in capsys.readouterr().err  # found while listing the inputs
    assert main(["predict", ckpt, str(frames), "--out", str(tmp_path / "o"), "--skip-bad"]) == 0
    err = capsys.readouterr().err
    line = next(s for s in err.splitlines() if "levels.png" in s)
    assert line.startswith("skipped: ") and line.count("levels.png") == 1  # named once
    assert any(s.startswith("skipped: ") and "cut.npy: not a readable" in s for s in err.splitlines())
    assert (tmp_path / "o" / "hand.json").is_file() and not (tmp_path / "o" / "levels.json").exists()
