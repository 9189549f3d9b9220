"""`a2j test`: an a2j checkpoint and an authors' .pth over a synthetic NYU test split. The written
file must equal a frame-by-frame recomputation (crop → network → image mapping) with the
checkpoint's preprocessing, and score with `a2j evaluate` exactly what `a2j test` printed."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.codec import crop_to_image
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec
from a2j.data.synth import write_dataset
from a2j.evaluation.predictions import read_hands2017, read_uvd_txt, write_uvd_txt
from a2j.evaluation.protocol import evaluate_files
from a2j.inference.split import SplitPredictions, write_predictions
from a2j.models import a2j_resnet18, load_official_checkpoint


@pytest.fixture(scope="module")
def nyu_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "nyu"
    write_dataset("nyu", root, frames=3, split="test", seed=1, progress=False)
    return root


def _by_hand(model, reader, spec, mode: str) -> np.ndarray:
    """(N, K, 3) predictions computed one frame at a time, without a2j test's code path."""
    rows = []
    with torch.no_grad():
        for i in range(len(reader)):
            depth = reader[i].load_depth()
            crop = compute_crop(spec, center=reader.centers[i], intrinsics=spec.intrinsics, mode=mode,
                                image_size=depth.shape[::-1])
            img = torch.from_numpy(crop_depth(depth, crop, spec, mode=mode))[None, None]
            rows.append(crop_to_image(model(img).joints[0].double().numpy(), crop))
    return np.stack(rows)


def test_a2j_checkpoint(nyu_root, tmp_path, capsys) -> None:
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=14, input_size=64).eval()
    ckpt = save_checkpoint(tmp_path / "m.safetensors", model, metadata_for("nyu", "resnet18", input_size=64))
    out, metrics = tmp_path / "pred.txt", tmp_path / "metrics.json"
    assert main(["test", "--dataset", "nyu", "--data-root", str(nyu_root), "--checkpoint", str(ckpt),
                 "--out", str(out), "--json", str(metrics), "--workers", "0"]) == 0
    printed = capsys.readouterr().out
    reader = open_dataset("nyu", nyu_root, split="test")
    assert "nyu_center_test.mat" in printed  # the usual centre file of the root was used
    expected = _by_hand(model, reader, replace(get_spec("nyu"), input_size=64), "a2j")
    written = read_uvd_txt(out, 14).values
    np.testing.assert_allclose(written, expected, atol=2e-3)
    gt = tmp_path / "gt.txt"
    write_uvd_txt(gt, reader.joints_uvd)
    result = json.loads(metrics.read_text())
    assert result["mean_error_mm"] == pytest.approx(evaluate_files("nyu", out, gt)["mean_error_mm"], rel=1e-5)
    assert f"{result['mean_error_mm']:.3f} mm" in printed


@pytest.mark.slow  # a ResNet-50 at 176x176: a few seconds per frame on a busy CPU
def test_authors_pth_uses_their_preprocessing(tmp_path) -> None:
    official = pytest.importorskip("test_official_checkpoint")  # the authors' key layout, from its own tests
    nyu_root = tmp_path / "nyu"
    write_dataset("nyu", nyu_root, frames=2, split="test", seed=2, progress=False)
    path = tmp_path / "NYU.pth"
    torch.save(official.official_state_dict(14, True, seed=3), path)
    out = tmp_path / "pred.txt"
    reader = open_dataset("nyu", nyu_root, split="test")
    assert main(["test", "--dataset", "nyu", "--data-root", str(nyu_root), "--checkpoint", str(path),
                 "--out", str(out), "--workers", "0"]) == 0
    model = load_official_checkpoint(path, 14).eval()
    spec = get_spec("nyu")
    theirs = _by_hand(model, reader, spec, "authors")
    written = read_uvd_txt(out, 14).values
    np.testing.assert_allclose(written, theirs, atol=2e-3)
    # The mode matters: a2j's own crop gives other numbers, so the check above can fail.
    ours = _by_hand(model, reader, spec, "a2j")
    assert np.abs(ours - theirs).max() > 0.05


def test_formats_round_trip(tmp_path) -> None:
    spec = get_spec("hands2017")
    rng = np.random.default_rng(0)
    uvd = np.concatenate([rng.uniform(100, 400, (2, 21, 2)), rng.uniform(300, 600, (2, 21, 1))], axis=-1)
    frames = ["frame/images/image_D00000001.png", "frame/images/image_D00000002.png"]
    preds = SplitPredictions(uvd, None, np.zeros((2, 6)), spec, frames)
    assert write_predictions(tmp_path / "sub.txt", preds, "hands2017") == "hands2017"
    back = read_hands2017(tmp_path / "sub.txt", 21)
    assert back.frames == frames
    from a2j.camera import uvd_to_xyz

    np.testing.assert_allclose(back.values, uvd_to_xyz(uvd, spec.intrinsics), atol=1e-3)
    assert write_predictions(tmp_path / "p.txt", preds) == "uvd-txt"
    np.testing.assert_allclose(read_uvd_txt(tmp_path / "p.txt", 21).values, uvd, atol=1e-5)
    with pytest.raises(ValueError, match="cannot tell the format"):
        write_predictions(tmp_path / "p.csv", preds)


def test_wrong_dataset_for_checkpoint(nyu_root, tmp_path, capsys) -> None:
    model = a2j_resnet18(num_joints=16, input_size=64)
    ckpt = save_checkpoint(tmp_path / "icvl.safetensors", model, metadata_for("icvl", "resnet18", input_size=64))
    assert main(["test", "--dataset", "nyu", "--data-root", str(nyu_root), "--checkpoint", str(ckpt),
                 "--out", str(tmp_path / "p.txt")]) == 2
    assert "icvl" in capsys.readouterr().err
    assert main(["test", "--dataset", "nyu", "--data-root", str(nyu_root), "--checkpoint", str(ckpt),
                 "--out", str(tmp_path / "p.csv")]) == 2


def test_dataset_defaults_to_the_checkpoints(nyu_root, tmp_path, capsys) -> None:
    """Without --dataset, a2j test reads the split of the dataset the checkpoint was made for; a file that
    names none (a renamed authors' .pth) is a usage error naming --dataset."""
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=14, input_size=64).eval()
    ckpt = save_checkpoint(tmp_path / "m.safetensors", model, metadata_for("nyu", "resnet18", input_size=64))
    named, inferred = tmp_path / "named.txt", tmp_path / "inferred.txt"
    for out, extra in ((named, ["--dataset", "nyu"]), (inferred, [])):
        assert main(["test", *extra, "--data-root", str(nyu_root), "--checkpoint", str(ckpt), "--out", str(out),
                     "--workers", "0"]) == 0
    assert "frames of nyu/test" in capsys.readouterr().out
    assert inferred.read_text() == named.read_text()
    official = pytest.importorskip("test_official_checkpoint")
    renamed = tmp_path / "mine.pth"
    torch.save(official.official_state_dict(14, True, seed=3), renamed)
    assert main(["test", "--data-root", str(nyu_root), "--checkpoint", str(renamed),
                 "--out", str(tmp_path / "x.txt")]) == 2
    assert "--dataset: required, since" in capsys.readouterr().err


@pytest.mark.parametrize(("dataset", "suffix"), [("nyu", ".txt"), ("nyu", ".npz"), ("itop-side", ".txt"),
                                                 ("itop-side", ".mat"), ("itop-side", ".npz"), ("icvl", ".txt"),
                                                 ("k2hpd", ".txt")])
def test_what_a2j_test_writes_a2j_evaluate_scores_the_same(dataset, suffix, tmp_path, capsys) -> None:
    """An untrained model's depths are far from the dataset's unit range; the file a2j test wrote is still
    scored by a2j evaluate, with the numbers a2j test printed (a user's file keeps the unit check)."""
    root = tmp_path / dataset
    write_dataset(dataset, root, frames=3, split="test", seed=1, progress=False)
    spec = get_spec(dataset)
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, depth=not spec.is_2d, input_size=64).eval()
    ckpt = save_checkpoint(tmp_path / "m.safetensors", model, metadata_for(dataset, "resnet18", input_size=64))
    out, metrics = tmp_path / f"pred{suffix}", tmp_path / "metrics.json"
    assert main(["test", "--dataset", dataset, "--data-root", str(root), "--checkpoint", str(ckpt), "--out",
                 str(out), "--json", str(metrics), "--workers", "0"]) == 0
    gt = {"nyu": root / "test" / "joint_data.mat", "itop-side": root / "ITOP_side_test_labels.h5",
          "k2hpd": root / "k2hpd_keypoints_test.mat", "icvl": tmp_path / "gt.txt"}[dataset]
    if dataset == "icvl":  # two sequence files: their labels, in the reader's order, as one file
        write_uvd_txt(gt, open_dataset("icvl", root, split="test").joints_uvd)
    again = tmp_path / "again.json"
    code = main(["evaluate", "--dataset", dataset, str(out), str(gt), "--json", str(again)])
    assert code == 0, capsys.readouterr().err
    want, got = json.loads(metrics.read_text()), json.loads(again.read_text())
    key = next(k for k in ("map", "mean_error_mm", "pdj_average") if k in got)
    assert got[key] == pytest.approx(want[key], rel=1e-6, abs=1e-6)
