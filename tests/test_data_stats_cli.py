"""`a2j data stats` on custom-layout frames whose crops have hand-computed statistics."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from a2j.cli import main
from a2j.data.readers import open_dataset
from a2j.data.stats import crop_stats

W, H = 160, 120


def _write(root, kind: str, unit: str, frames: dict[str, np.ndarray], joints: str) -> None:
    (root / "depth").mkdir(parents=True)
    lines = ""
    for name, depth in frames.items():
        if depth.dtype == np.uint16:
            cv2.imwrite(str(root / "depth" / f"{name}.png"), depth)
            lines += f"depth/{name}.png {joints}\n"
        else:
            np.save(root / "depth" / f"{name}.npy", depth)
            lines += f"depth/{name}.npy {joints}\n"
    meta = {"kind": kind, "depth_unit": unit, "intrinsics": [200.0, 200.0, 80.0, 60.0],
            "joint_names": ["a", "b"], "cube_xy": 50, "cube_depth": 150, "input_size": 64}
    (root / "meta.json").write_text(json.dumps(meta))
    (root / "train.txt").write_text(lines)


@pytest.fixture()
def hand_root(tmp_path):
    # Centre from the labels: midpoint (80, 60, 500); cube +/- 50 mm at 500 mm = +/- 20 px, inside.
    frames = {n: np.full((H, W), d, np.uint16) for n, d in (("a", 500), ("b", 520), ("c", 700))}
    _write(tmp_path, "hand", "mm", frames, "70 50 480 90 70 520")
    return tmp_path


@pytest.mark.parametrize("mode", ["a2j", "authors"])
def test_hand_stats_by_hand(hand_root, mode):
    # Crop values per frame after clamp and centre subtraction: 0 (500), 20 (520), 0 (700: |200| >= 150).
    stats = crop_stats(open_dataset("custom", hand_root, "train"), mode=mode)
    assert stats.frames == 3 and stats.pixels == 3 * 64 * 64
    assert stats.mean == pytest.approx(20 / 3, rel=1e-12)
    assert stats.std == pytest.approx(np.sqrt(400 / 3 - 400 / 9), rel=1e-12)


def test_body_stats_are_raw_depth(tmp_path):
    frames = {"a": np.full((H, W), 2.0, np.float32), "b": np.full((H, W), 3.0, np.float32)}
    _write(tmp_path, "body", "m", frames, "40 30 2.5 120 90 2.5")
    stats = crop_stats(open_dataset("custom", tmp_path, "train"))
    assert (stats.mean, stats.std) == (pytest.approx(2.5, rel=1e-12), pytest.approx(0.5, rel=1e-12))


def test_cli_prints_and_writes_json(hand_root, tmp_path, capsys):
    (hand_root / "depth" / "c.png").unlink()  # a missing frame is left out and reported, not fatal
    out = tmp_path / "out" / "stats.json"
    code = main(["data", "stats", "--dataset", "custom", "--no-progress", "--json", str(out),
                 "--data-root", str(hand_root)])
    assert code == 0
    printed = capsys.readouterr()
    assert "mean: 10.00000000" in printed.out and "std:  10.00000000" in printed.out
    assert "1 frame(s) left out" in printed.err and "c.png: file not found" in printed.err
    saved = json.loads(out.read_text())
    assert saved["frames"] == 2 and saved["mean"] == pytest.approx(10) and saved["std"] == pytest.approx(10)


def test_subset_of_frames_is_seeded(hand_root):
    reader = open_dataset("custom", hand_root, "train")
    one = crop_stats(reader, limit=2, seed=3)
    assert one.frames == 2 and one == crop_stats(reader, limit=2, seed=3)
