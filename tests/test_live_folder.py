"""`a2j live` with the folder source: N frames processed, overlays saved, bad frames skipped."""

from __future__ import annotations

import importlib.util
import json

import cv2
import numpy as np
import pytest
import torch

from a2j import Predictor
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.inference.live import folder_source, realsense_source, run_live
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("live")
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=16, input_size=64)
    ckpt = save_checkpoint(root / "icvl.safetensors", model, metadata_for(get_spec("icvl"), "resnet18", input_size=64))
    frames = root / "frames"
    frames.mkdir()
    for i in range(4):
        depth = synth_frame(preset("icvl"), 0, "test", i).depth
        cv2.imwrite(str(frames / f"image_{i:04d}.png"), depth.astype(np.uint16))
    cv2.imwrite(str(frames / "image_0002b.png"), np.zeros((240, 320), np.uint16))  # an empty frame
    return ckpt, frames


def test_folder_source_processes_every_frame(setup, tmp_path):
    ckpt, frames = setup
    logs: list[str] = []
    stats = run_live(Predictor(ckpt), folder_source(frames), save=tmp_path, log=logs.append)
    assert stats["frames"] == 4 and stats["skipped"] == 1 and stats["fps"] > 0
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [f"image_{i:04d}.png" for i in range(4)]
    skipped = [line for line in logs if "image_0002b" in line]
    assert len(skipped) == 1 and "no depth" in skipped[0] and skipped[0].count("image_0002b") == 1  # named once
    assert "FPS overall" in logs[-1]


def test_unreadable_frame_is_skipped_and_the_replay_goes_on(setup, tmp_path):
    ckpt, frames = setup
    folder = tmp_path / "mixed"
    folder.mkdir()
    cv2.imwrite(str(folder / "a_levels.png"), np.full((240, 320), 90, np.uint8))  # 8-bit: not mm
    (folder / "b_cut.npy").write_bytes(b"\x93NUMPY")                            # a truncated file
    cv2.imwrite(str(folder / "c_hand.png"), cv2.imread(str(frames / "image_0000.png"), cv2.IMREAD_UNCHANGED))
    logs: list[str] = []
    predictor = Predictor(ckpt)
    stats = run_live(predictor, folder_source(folder, unit="mm"), log=logs.append)
    assert stats["frames"] == 1 and stats["skipped"] == 2
    assert any("a_levels.png: an 8-bit gray PNG" in line for line in logs)
    assert any("b_cut.npy: not a readable .npy" in line for line in logs)
    with pytest.raises(ValueError, match=r"a_levels\.png"):  # --stop-on-bad
        run_live(predictor, folder_source(folder, unit="mm"), skip_bad=False, log=logs.append)


def test_cli_loop_stops_after_max_frames(setup, tmp_path, capsys):
    ckpt, frames = setup
    assert main(["live", str(ckpt), "--source", "folder", "--path", str(frames), "--loop", "--max-frames", "6",
                 "--save", str(tmp_path)]) == 0
    assert "6 frames (1 skipped," in capsys.readouterr().out  # 4 + 2 of the second pass, one empty skipped


@pytest.mark.skipif(importlib.util.find_spec("pyrealsense2") is not None, reason="pyrealsense2 installed")
def test_realsense_without_package_says_how_to_install():
    with pytest.raises(OSError, match=r"pip install 'a2j\[realsense\]'"):
        next(realsense_source("mm"))


def test_same_stem_frames_keep_their_own_overlays(setup, tmp_path):
    ckpt, frames = setup
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    depth = cv2.imread(str(frames / "image_0000.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(mixed / "a.png"), depth)
    np.save(mixed / "a.npy", depth.astype(np.float32))
    out = tmp_path / "out"
    stats = run_live(Predictor(ckpt), folder_source(mixed), save=out, log=lambda _: None)
    assert stats["frames"] == 2
    # Two inputs named "a" give two overlays, named by their extension (as `a2j predict` names results).
    assert sorted(p.name for p in out.glob("*.png")) == ["a.npy.png", "a.png.png"]


def test_cli_jsonl_writes_one_parsable_line_per_frame(setup, tmp_path, capsys):
    """--jsonl FILE: a record per frame (in order, the bad one skipped); --jsonl -: the same on stdout."""
    ckpt, frames = setup
    out = tmp_path / "poses.jsonl"
    assert main(["live", "--checkpoint", str(ckpt), "--source", "folder", str(frames), "--jsonl", str(out)]) == 0
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["frame"] for r in records] == [f"image_{i:04d}" for i in range(4)]
    assert [r["index"] for r in records] == [0, 1, 2, 4]  # the position in the stream: image_0002b was skipped
    assert [r["timestamp"] for r in records] == pytest.approx([0, 1 / 30, 2 / 30, 4 / 30], abs=1e-6)
    for r in records:
        for hand in r["hands"]:
            assert set(hand) == {"id", "score", "handedness", "joints_uvd", "joints_xyz", "joint_confidence",
                                 "plausible", "redetected"}
            assert np.asarray(hand["joints_uvd"]).shape == (16, 3) and np.asarray(hand["joints_xyz"]).shape == (16, 3)
            assert len(hand["joint_confidence"]) == 16 and all(0 < c <= 1 for c in hand["joint_confidence"])
    assert records[0]["hands"][0]["redetected"] is True
    capsys.readouterr()
    assert main(["live", str(ckpt), "--source", "folder", "--path", str(frames), "--jsonl", "-", "--no-track"]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    assert len(lines) == 4 and all(h["redetected"] for r in lines for h in r["hands"])
    assert "FPS overall" in captured.err  # progress goes to stderr when the poses go to stdout


def test_headless_rerun_without_a_file_is_one_line(setup, monkeypatch, capsys):
    ckpt, frames = setup
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["live", str(ckpt), "--source", "folder", str(frames), "--rerun"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a2j live: error:" in err and "--rerun FILE.rrd" in err
    assert "Traceback" not in err


def test_predict_track_writes_the_hands_record(setup, tmp_path):
    ckpt, frames = setup
    assert main(["predict", str(ckpt), str(frames), "--out", str(tmp_path / "r"), "--track", "--skip-bad",
                 "--no-overlay"]) == 0
    first = json.loads((tmp_path / "r" / "image_0000.json").read_text())
    assert first["hands"][0]["redetected"] is True and first["hands"][0]["id"] == 0
    assert np.allclose(first["hands"][0]["joints_uvd"], first["joints_uvd"], atol=1e-3)
    # without --track the same record, one detected hand per frame
    assert main(["predict", "--checkpoint", str(ckpt), str(frames / "image_0001.png"), "--out",
                 str(tmp_path / "s")]) == 0
    record = json.loads((tmp_path / "s" / "image_0001.json").read_text())
    assert record["hands"][0]["redetected"] is True and record["hands"][0]["score"] in (0.0, 1.0)
    assert main(["predict", str(ckpt), str(frames), "--out", str(tmp_path / "t"), "--track", "--center",
                 "100,100,500"]) == 2
