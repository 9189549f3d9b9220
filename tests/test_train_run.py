"""`a2j train` end to end on a tiny dataset (ResNet-18, 64x64 crops, CPU): what a run writes,
checkpoints that load with weights_only=True, validation numbers that match an independent
evaluation, and the clear errors (missing root, empty data, existing run, non-finite loss)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch
from lightning.pytorch.callbacks import Callback

from _train_data import tiny_overrides, write_hand_dataset
from a2j.checkpoint import load_checkpoint, read_metadata
from a2j.cli import main
from a2j.data.readers import open_dataset
from a2j.data.views import FrameView, split_indices
from a2j.evaluation.protocol import evaluate
from a2j.inference.split import predict_split
from a2j.training.loading import load_config
from a2j.training.module import NonFiniteLossError
from a2j.training.run import train


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    return write_hand_dataset(tmp_path_factory.mktemp("tiny") / "data", n=16)


@pytest.fixture(scope="module")
def finished_run(tiny_root, tmp_path_factory):
    torch.set_num_threads(1)
    run_dir = tmp_path_factory.mktemp("run") / "run"
    config = load_config("synth-hand", tiny_overrides(tiny_root, run_dir, **{
        "optim.epochs": 1, "data.input_size": 64, "data.val_fraction": 0.25}))
    result = train(config, log=lambda *_: None)
    return config, result


def test_run_folder_contents(finished_run) -> None:
    config, result = finished_run
    run = result.run_dir
    saved = json.loads((run / "config.json").read_text())
    # the config as given, plus what the run found: where its priors came from (labels: asked for)
    assert saved == {**config.to_dict(), "resolved": {"prior_source": "labels", "train_frames": 12,
                                                      "val_frames": 4, "input_size": 64}}
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt["a2j_config"] == saved
    assert ckpt["a2j_metadata"]["config"] == saved
    meta = ckpt["a2j_metadata"]
    assert (meta["architecture"], meta["num_joints"], meta["input_size"], meta["depth"]) == ("resnet18", 5, 64, True)
    assert (meta["mean"], meta["std"], meta["cube_xy"]) == (0.0, 40.0, 100.0)  # from the dataset's meta.json
    assert ckpt["state_dict"] and all(k.startswith("model.") for k in ckpt["state_dict"])
    assert (ckpt["epoch"], ckpt["global_step"]) == (0, 3)  # 12 training frames / batch 4 = 3 steps
    assert result.global_step == 3 and result.best_checkpoint is not None
    torch.load(result.best_checkpoint, map_location="cpu", weights_only=True)
    assert set(result.exported) == {"best", "last"}
    header = next(csv.reader(open(run / "csv" / "version_0" / "metrics.csv")))
    assert {"val/mean_error_mm", "train/total_step", "samples/s", "lr-Adam"} <= set(header)


def test_exported_weights_equal_the_lightning_checkpoint(finished_run) -> None:
    _, result = finished_run
    a, meta_a = load_checkpoint(result.run_dir / "checkpoints" / "last.ckpt")
    b, meta_b = load_checkpoint(result.exported["last"])
    assert read_metadata(result.exported["last"])["config"] == meta_a["config"]
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert meta_b["input_size"] == 64 and meta_b["dataset"] == "tiny-hand"


def test_validation_metric_matches_an_independent_evaluation(finished_run, tiny_root) -> None:
    config, result = finished_run
    rows = list(csv.DictReader(open(result.run_dir / "csv" / "version_0" / "metrics.csv")))
    logged = [float(r["val/mean_error_mm"]) for r in rows if r["val/mean_error_mm"]]
    # Re-predict the held-out frames with the saved weights, outside Lightning.
    model, meta = load_checkpoint(result.exported["last"])
    reader = open_dataset("custom", tiny_root, split="train")
    _, val = split_indices(len(reader), config.data.val_fraction, config.data.val_seed)
    view = FrameView(reader, val, reader.spec)
    preds = predict_split(model, meta, view, progress=False)
    expected = evaluate(preds.spec, preds.uvd, reader.joints_uvd[val])["mean_error_mm"]
    assert logged[-1] == pytest.approx(expected, rel=1e-4)
    assert result.best_score == pytest.approx(min(logged), rel=1e-6)


def test_existing_run_needs_resume(finished_run) -> None:
    config, _ = finished_run
    with pytest.raises(ValueError, match="--resume"):
        train(config)


def test_missing_root_and_empty_dataset(tmp_path, capsys) -> None:
    overrides = tiny_overrides(tmp_path / "nowhere", tmp_path / "run")
    assert main(["train", "--config", "synth-hand", *overrides]) == 2
    err = capsys.readouterr().err
    assert "data.root" in err and "nowhere" in err and "folder not found" in err
    empty = tmp_path / "empty"
    write_hand_dataset(empty, n=2)
    (empty / "train.txt").write_text("# no frames\n")
    with pytest.raises(ValueError, match="train.txt: no frames"):
        train(load_config("synth-hand", tiny_overrides(empty, tmp_path / "run2")))
    with pytest.raises(FileNotFoundError, match="no checkpoint to resume from"):
        train(load_config("synth-hand", tiny_overrides(empty, tmp_path / "run3")), resume=True)


def test_unknown_key_on_the_command_line(capsys) -> None:
    assert main(["train", "--config", "nyu", "optim.learning_rate=1"]) == 2
    assert "unknown key 'optim.learning_rate'" in capsys.readouterr().err


class _PoisonSecondEpoch(Callback):
    """From epoch 1 on the loss is NaN (as after a divergence)."""

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if trainer.current_epoch == 1:
            real = pl_module.criterion.forward

            def nan_loss(*args, **kwargs):
                terms = real(*args, **kwargs)
                return {**terms, "total": terms["total"] * float("nan")}

            pl_module.criterion.forward = nan_loss


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(tiny_root, tmp_path) -> None:
    torch.set_num_threads(1)
    run_dir = tmp_path / "run"
    config = load_config("synth-hand", tiny_overrides(tiny_root, run_dir, **{
        "optim.epochs": 3, "data.input_size": 64, "data.val_fraction": 0.25}))
    with pytest.raises(NonFiniteLossError, match=r"non-finite training loss at epoch 1, step 3.*last\.ckpt"):
        train(config, callbacks=(_PoisonSecondEpoch(),), log=lambda *_: None)
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert (ckpt["epoch"], ckpt["global_step"]) == (0, 3)
    assert all(torch.isfinite(v).all() for v in ckpt["state_dict"].values() if v.is_floating_point())
    assert not (run_dir / "last.safetensors").exists()  # nothing exported from a failed run
    assert math.isfinite(float(np.mean([v.float().mean() for v in ckpt["state_dict"].values()])))


def test_max_steps_inside_the_first_epoch_still_gives_a_best_checkpoint(tiny_root, tmp_path) -> None:
    torch.set_num_threads(1)
    config = load_config("synth-hand", tiny_overrides(tiny_root, tmp_path / "run", **{
        "optim.epochs": 1, "data.input_size": 64, "trainer.max_steps": 2}))  # 3 steps make an epoch
    result = train(config, log=lambda *_: None)
    assert result.global_step == 2 and set(result.exported) == {"best", "last"}
    # stopped at batch 2 of 3 of epoch 0: no epoch was completed (it once said "done at epoch 1")
    assert result.epoch == 0 and result.stopped_in == (0, 2, 3)
    assert result.best_checkpoint.name == "best-final-step2.ckpt"
    # validated once at the end: the best weights are the final ones, scored on the held-out frames
    model, meta = load_checkpoint(result.exported["best"])
    reader = open_dataset("custom", tiny_root, split="train")
    _, val = split_indices(len(reader), config.data.val_fraction, config.data.val_seed)
    preds = predict_split(model, meta, FrameView(reader, val, reader.spec), progress=False)
    expected = evaluate(preds.spec, preds.uvd, reader.joints_uvd[val])["mean_error_mm"]
    assert result.best_score == pytest.approx(expected, rel=1e-4)
