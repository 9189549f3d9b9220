"""`a2j test` prints the mean-pose baseline beside the model's error (from the training split's
mean pose), and an untrained model's implausible predictions are scored, not blamed on the user."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec
from a2j.data.synth import write_dataset
from a2j.evaluation.baseline import mean_pose_baseline
from a2j.evaluation.protocol import evaluate
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _ckpt(path, dataset):
    spec = get_spec(dataset)
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=64)
    return str(save_checkpoint(path, model, metadata_for(spec, "resnet18", input_size=64)))


def test_baseline_comes_from_the_training_split(tmp_path, capsys):
    root = tmp_path / "nyu"
    write_dataset("nyu", root, frames=12, test_frames=4, seed=3, progress=False)
    metrics = tmp_path / "m.json"
    assert main(["test", "--dataset", "nyu", "--data-root", str(root), "--checkpoint",
                 _ckpt(tmp_path / "m.safetensors", "nyu"), "--out", str(tmp_path / "p.txt"), "--json", str(metrics),
                 "--workers", "0"]) == 0
    line = next(s for s in capsys.readouterr().out.splitlines() if "mean-pose baseline" in s)
    written = json.loads(metrics.read_text())
    train, test = (open_dataset("nyu", root, split=s) for s in ("train", "test"))
    spec = get_spec("nyu")
    from_train = evaluate(spec, mean_pose_baseline(train, test, spec), test.joints_uvd)["mean_error_mm"]
    from_test = evaluate(spec, mean_pose_baseline(test, test, spec), test.joints_uvd)["mean_error_mm"]
    assert abs(from_train - from_test) > 0.05  # the two sources are told apart
    assert written["baseline_mean_error_mm"] == pytest.approx(from_train, abs=1e-6)
    assert f"baseline {from_train:.2f} mm" in line and f"the model {written['mean_error_mm']:.2f} mm" in line


def test_untrained_body_model_is_scored_against_the_baseline(tmp_path, capsys):
    root = tmp_path / "itop"
    write_dataset("itop-top", root, frames=3, test_frames=3, seed=0, progress=False)
    assert main(["test", "--dataset", "itop-top", "--data-root", str(root), "--checkpoint",
                 _ckpt(tmp_path / "t.safetensors", "itop-top"), "--out", str(tmp_path / "p.mat"),
                 "--workers", "0"]) == 0
    captured = capsys.readouterr()
    assert "camera coordinates" not in captured.err and "mean-pose baseline" in captured.out
    assert np.isfinite([float(w) for w in captured.out.split("mean-pose baseline ")[1].split()[:1]]).all()


def test_a_folder_without_training_labels_says_where_its_baseline_comes_from(tmp_path, capsys):
    root = tmp_path / "nyu"
    write_dataset("nyu", root, frames=3, split="test", seed=3, progress=False)
    metrics = tmp_path / "m.json"
    assert main(["test", "--dataset", "nyu", "--data-root", str(root), "--checkpoint",
                 _ckpt(tmp_path / "m.safetensors", "nyu"), "--out", str(tmp_path / "p.txt"), "--json", str(metrics),
                 "--workers", "0"]) == 0
    assert "of the 'test' frames themselves: no training labels found" in capsys.readouterr().out
    test = open_dataset("nyu", root, split="test")
    spec = get_spec("nyu")
    own = evaluate(spec, mean_pose_baseline(test, test, spec), test.joints_uvd)["mean_error_mm"]
    assert json.loads(metrics.read_text())["baseline_mean_error_mm"] == pytest.approx(own, abs=1e-6)
