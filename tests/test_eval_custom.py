"""`a2j evaluate` / `a2j compare --dataset custom`: the protocol comes from the dataset's meta.json
and the labels of a custom split file are read as u, v, d."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from a2j.cli import main
from a2j.data.synth.generate import write_dataset


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("custom") / "hands"
    write_dataset("custom", root, 2, split="both", test_frames=3, progress=False)
    return root


def _labels(root):
    rows = [line.split() for line in (root / "test.txt").read_text().splitlines() if not line.startswith("#")]
    return np.array([r[1:] for r in rows], float).reshape(len(rows), -1, 3)


def test_depth_offset_scores_its_hand_computed_error(root, tmp_path, capsys):
    uvd = _labels(root)
    fx, fy, cx, cy = json.loads((root / "meta.json").read_text())["intrinsics"]
    pred = uvd.copy()
    pred[..., 2] += 10.0  # 10 mm deeper along each pixel's ray: the 3D error is 10 * |ray(u, v)| / |ray_z|
    np.savetxt(tmp_path / "pred.txt", pred.reshape(len(pred), -1), fmt="%.5f")
    ray = np.sqrt(1 + ((uvd[..., 0] - cx) / fx) ** 2 + ((uvd[..., 1] - cy) / fy) ** 2)
    out = tmp_path / "m.json"
    assert main(["evaluate", "--dataset", "custom", str(tmp_path / "pred.txt"), str(root / "test.txt"),
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["mean_error_mm"] == pytest.approx(float((10 * ray).mean()), abs=1e-3)
    assert "synthetic custom hand: 3 frames, 21 joints" in capsys.readouterr().out


def test_meta_flag_for_a_ground_truth_elsewhere(root, tmp_path):
    shutil.copy(root / "test.txt", tmp_path / "gt.txt")
    np.savetxt(tmp_path / "pred.txt", _labels(root).reshape(3, -1), fmt="%.5f")
    out = tmp_path / "m.json"
    assert main(["evaluate", "--dataset", "custom", "--meta", str(root / "meta.json"), str(tmp_path / "pred.txt"),
                 str(tmp_path / "gt.txt"), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["mean_error_mm"] == pytest.approx(0.0, abs=1e-4)
    assert main(["compare", "--dataset", "custom", "--meta", str(root / "meta.json"), "--ground-truth",
                 str(tmp_path / "gt.txt"), f"mine={tmp_path / 'pred.txt'}", "--out", str(tmp_path / "rep")]) == 0
    assert "mine" in (tmp_path / "rep" / "report.md").read_text()


def test_missing_meta_and_misplaced_flag_are_usage_errors(root, tmp_path, capsys):
    shutil.copy(root / "test.txt", tmp_path / "gt.txt")
    assert main(["evaluate", "--dataset", "custom", str(tmp_path / "gt.txt"), str(tmp_path / "gt.txt")]) == 2
    assert f"{tmp_path / 'meta.json'}: file not found; pass --meta FILE" in capsys.readouterr().err
    assert main(["evaluate", "--dataset", "nyu", "--meta", str(root / "meta.json"), str(tmp_path / "gt.txt"),
                 str(tmp_path / "gt.txt")]) == 2
    assert "--meta belongs to --dataset custom" in capsys.readouterr().err


def test_a_copy_of_the_labels_as_predictions_scores_zero(root, tmp_path, capsys):
    """The custom label format is read one way, as predictions as well as labels (it once scored 380 mm
    against itself, read as HANDS2017 camera coordinates); a header stating x, y, z is honoured."""
    pred = tmp_path / "p.txt"
    shutil.copy(root / "test.txt", pred)
    out = tmp_path / "m.json"
    assert main(["evaluate", "--dataset", "custom", str(pred), str(root / "test.txt"), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["mean_error_mm"] == pytest.approx(0.0, abs=1e-6)
    # the same frames in camera mm, with a2j's header for HANDS2017-style lines: the same score
    fx, fy, cx, cy = json.loads((root / "meta.json").read_text())["intrinsics"]
    uvd = _labels(root)
    names = [ln.split()[0] for ln in (root / "test.txt").read_text().splitlines() if not ln.startswith("#")]
    xyz = np.stack([(uvd[..., 0] - cx) * uvd[..., 2] / fx, (uvd[..., 1] - cy) * uvd[..., 2] / fy, uvd[..., 2]], -1)
    from a2j.evaluation.predictions import write_hands2017

    write_hands2017(tmp_path / "x.txt", xyz, frames=names, header=True)
    out2 = tmp_path / "m2.json"
    assert main(["evaluate", "--dataset", "custom", str(tmp_path / "x.txt"), str(root / "test.txt"), "--json",
                 str(out2)]) == 0
    assert json.loads(out2.read_text())["mean_error_mm"] == pytest.approx(0.0, abs=1e-3)
