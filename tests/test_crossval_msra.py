"""MSRA as a protocol: crop statistics measured on the training subjects, one fold spelling on every
command, the fold stored in the checkpoint, and `a2j folds` over the nine folds of a rendered MSRA."""

from __future__ import annotations

import json

import numpy as np
import pytest

from a2j.camera import uvd_to_xyz
from a2j.checkpoint import metadata_for, read_metadata, save_checkpoint
from a2j.cli import main
from a2j.crossval import FoldResult, fold_plan, summarise
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec
from a2j.data.synth import write_dataset
from a2j.models import a2j_resnet18
from a2j.training.loading import load_config
from a2j.training.normalise import fill_crop_stats

TINY = ["model.backbone=resnet18", "model.pretrained=false", "model.input_size=64", "data.batch_size=8",
        "data.num_workers=0", "trainer.max_steps=1", "trainer.progress_bar=false", "trainer.tensorboard=false",
        "trainer.accelerator=cpu", "optim.epochs=1"]


@pytest.fixture(scope="module")
def msra(tmp_path_factory):
    root = tmp_path_factory.mktemp("msra")
    write_dataset("msra", root, frames=36, seed=0, progress=False)
    return root


def test_the_protocol_is_data_of_the_dataset():
    assert get_spec("msra").folds == ("test_subject", 9) and not get_spec("msra").stats_published
    assert get_spec("nyu").folds is None and get_spec("nyu").stats_published
    assert fold_plan(get_spec("msra")) == ("test_subject", list(range(9)))
    assert fold_plan(get_spec("msra"), [3, 0]) == ("test_subject", [3, 0])
    with pytest.raises(ValueError, match="one fixed test split"):
        fold_plan(get_spec("nyu"))
    with pytest.raises(ValueError, match=r"folds are 0\.\.8, each once"):
        fold_plan(get_spec("msra"), [9])
    with pytest.raises(ValueError, match="each once"):
        fold_plan(get_spec("msra"), [1, 1])


def test_the_mean_over_folds_and_over_frames():
    results = [FoldResult(0, 10, 8.0, "a"), FoldResult(1, 30, 12.0, "b")]
    s = summarise(results, 9)
    assert s["mean_error_mm"] == pytest.approx(10.0)              # (8 + 12) / 2
    assert s["mean_error_mm_frames"] == pytest.approx(11.0)       # (10 * 8 + 30 * 12) / 40
    assert (s["folds_done"], s["folds_total"], s["frames"]) == (2, 9, 40)


def test_a_fold_result_file_is_checked(tmp_path):
    path = tmp_path / "test.json"
    path.write_text(json.dumps({"fold": 2, "frames": 5, "mean_error_mm": 1.5}))
    with pytest.raises(ValueError, match=r"test.json: field 'checkpoint' is missing"):
        FoldResult.read(path, 2)
    path.write_text(json.dumps({"fold": 2, "frames": 5, "mean_error_mm": 1.5, "checkpoint": "x"}))
    with pytest.raises(ValueError, match="field 'fold' is 2, but the file lies in fold 3"):
        FoldResult.read(path, 3)
    path.write_text("{")
    with pytest.raises(ValueError, match="not a fold result"):
        FoldResult.read(path, 2)


def _pooled_crop_stats(reader, indices, mode):
    """float64 mean/std of every crop pixel of ``indices``, pooled at once (no running update)."""
    spec = reader.spec
    pixels = []
    for i in indices:
        sample = reader[int(i)]
        depth = sample.load_depth()
        crop = compute_crop(spec, center=sample.center, intrinsics=sample.intrinsics, mode=mode,
                            image_size=depth.shape[::-1])
        pixels.append(crop_depth(depth, crop, spec, mode=mode, normalize=False).astype(np.float64).ravel())
    x = np.concatenate(pixels)
    return x.mean(), x.std()


def test_msra_normalisation_is_measured_on_the_training_subjects_only(msra):
    config = load_config("msra", [f"data.root={msra}", "data.reader_options.test_subject=4", "data.stats_frames=0"])
    reader = open_dataset("msra", msra, "train", test_subject=4, label_priors=True)
    indices = np.arange(len(reader))[::2]  # a run's training frames: what a validation hold-out leaves
    filled, note = fill_crop_stats(config, reader, indices)
    mean, std = _pooled_crop_stats(reader, indices, config.data.preprocessing)
    assert filled.data.mean == pytest.approx(mean, rel=1e-9) and filled.data.std == pytest.approx(std, rel=1e-9)
    assert "measured on 32 of the 32 training frames" in note and "msra publishes none" in note
    # not the placeholders, and not what the held-out subject's frames give
    assert (filled.data.mean, filled.data.std) != (0.0, 25.0)
    held_out = open_dataset("msra", msra, "test", test_subject=4, label_priors=True)
    assert filled.data.std != pytest.approx(_pooled_crop_stats(held_out, range(len(held_out)), "authors")[1],
                                            rel=1e-6)
    # values given are kept; a dataset with published values is not measured
    given, note = fill_crop_stats(config.model_copy(update={"data": config.data.model_copy(
        update={"mean": 1.0, "std": 2.0})}), reader, indices)
    assert (given.data.mean, given.data.std) == (1.0, 2.0) and "data.mean/data.std" in note
    nyu = load_config("nyu", [f"data.root={msra}"])
    assert fill_crop_stats(nyu, type("R", (), {"spec": get_spec("nyu")})(), indices) == (nyu, "")


def test_one_fold_spelling_on_every_command(msra, capsys):
    assert main(["train", "--config", "msra", "--data-root", str(msra), "--option", "test_subject=3",
                 "--print-config"]) == 0
    assert json.loads(capsys.readouterr().out)["data"]["reader_options"] == {"test_subject": 3}
    for command in (["data", "check"], ["data", "stats"]):
        code = main([*command, "--dataset", "msra", "--data-root", str(msra), "--option", "test_subject=1",
                     "--no-progress"])
        out, err = capsys.readouterr()
        assert code in (0, 1) and "frames" in out, err  # check: 1 when it finds problems in the frames


def test_a2j_test_takes_the_fold_from_the_checkpoint(msra, tmp_path, capsys):
    spec = get_spec("msra")
    ckpt = tmp_path / "fold2.safetensors"
    config = {"data": {"reader_options": {"test_subject": 2}}}
    save_checkpoint(ckpt, a2j_resnet18(num_joints=21, input_size=64),
                    metadata_for(spec, "resnet18", input_size=64, config=config))
    held_out = open_dataset("msra", msra, "test", test_subject=2)
    out = tmp_path / "p.txt"
    assert main(["test", "--dataset", "msra", "--data-root", str(msra), "--checkpoint", str(ckpt),
                 "--out", str(out), "--workers", "0"]) == 0
    text = capsys.readouterr().out
    assert "fold test_subject=2, the one the checkpoint's training held out" in text
    assert f"{len(held_out)} frames of msra/test" in text
    assert main(["test", "--dataset", "msra", "--data-root", str(msra), "--checkpoint", str(ckpt),
                 "--out", str(out), "--overwrite", "--workers", "0", "--option", "test_subject=5"]) == 0
    assert "training held out test_subject=2; the frames of --option test_subject=5" in capsys.readouterr().err
    bare = tmp_path / "bare.safetensors"
    save_checkpoint(bare, a2j_resnet18(num_joints=21, input_size=64), metadata_for(spec, "resnet18", input_size=64))
    assert main(["test", "--dataset", "msra", "--data-root", str(msra), "--checkpoint", str(bare),
                 "--out", str(tmp_path / "q.txt")]) == 2
    assert "records no test_subject" in capsys.readouterr().err


@pytest.mark.slow
def test_nine_folds_train_test_and_resume_fold_by_fold(msra, tmp_path, capsys):
    out = tmp_path / "folds"
    argv = ["folds", "--config", "msra", "--data-root", str(msra), "--out", str(out), "--device", "cpu", *TINY]
    assert main([*argv, "--folds", "0,1"]) == 0
    first = (out / "fold-0" / "trained.json").stat().st_mtime_ns
    # a fold whose training was cut off after its last checkpoint: no marker, no result, last.ckpt kept
    (out / "fold-1" / "trained.json").unlink()
    (out / "fold-1" / "test.json").unlink()
    capsys.readouterr()
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "fold 0: done before" in text and "fold-1: resuming" in text and "fold-2: training" in text
    assert (out / "fold-0" / "trained.json").stat().st_mtime_ns == first   # not trained again
    summary = json.loads((out / "folds.json").read_text())
    assert [f["fold"] for f in summary["folds"]] == list(range(9)) and summary["folds_done"] == 9
    errors = []
    for f in summary["folds"]:
        s = f["fold"]
        held_out = open_dataset("msra", msra, "test", test_subject=s)
        assert f["frames"] == len(held_out) and {n.split("/")[0] for n in held_out.names} == {f"P{s}"}
        meta = read_metadata(f["checkpoint"])
        assert meta["config"]["data"]["reader_options"] == {"test_subject": s}
        assert meta["std"] != 25.0 and meta["std"] == meta["config"]["data"]["std"]   # measured, stored
        # the fold's error, recomputed from its prediction file against the subject's labels
        uvd = np.loadtxt(out / f"fold-{s}" / "predictions.txt").reshape(len(held_out), 21, 3)
        err = np.linalg.norm(uvd_to_xyz(uvd, get_spec("msra").intrinsics) - held_out.joints_xyz, axis=-1).mean()
        assert f["mean_error_mm"] == pytest.approx(err, rel=1e-4)
        errors.append(err)
    assert summary["mean_error_mm"] == pytest.approx(np.mean(errors), rel=1e-4)


@pytest.mark.slow
def test_sigterm_inside_a_fold_resumes_to_the_uninterrupted_result(msra, tmp_path):
    """SIGTERM while fold 1 trains (as Slurm sends it): exit 143 with the step saved; the same command
    then finishes, and every fold's figure equals that of a run that was never stopped (exact resume)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    tiny = [t for t in TINY if not t.startswith("trainer.max_steps")] + [
        "trainer.max_steps=4", "trainer.checkpoint_every_n_steps=1", "data.batch_size=4"]
    straight = tmp_path / "straight"
    assert main(["folds", "--config", "msra", "--data-root", str(msra), "--out", str(straight), "--device", "cpu",
                 "--folds", "0,1", *tiny]) == 0
    out = tmp_path / "stopped"
    argv = [sys.executable, "-m", "a2j", "folds", "--config", "msra", "--data-root", str(msra), "--out", str(out),
            "--device", "cpu", "--folds", "0,1", *tiny]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    last = out / "fold-1" / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 240
    while not last.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert last.is_file(), "fold 1 never saved a checkpoint"
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert proc.returncode == 143, err[-2000:]
    assert "Traceback" not in err and "run the same command to continue" in err
    assert not (out / "fold-1" / "test.json").exists() and (out / "fold-0" / "test.json").is_file()
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "fold-1: resuming" in again.stdout
    a = json.loads((straight / "folds.json").read_text())
    b = json.loads((out / "folds.json").read_text())
    assert [f["mean_error_mm"] for f in a["folds"]] == [f["mean_error_mm"] for f in b["folds"]]


def test_an_msra_pack_keeps_its_float_depth_and_asks_for_mean_and_std(msra, tmp_path, capsys):
    """MSRA's .bin depth is float32 mm: a pack keeps it so (16-bit would refuse every frame), and training
    from the pack, which cannot measure mean/std, names the two keys it needs."""
    pack = tmp_path / "pack"
    assert main(["data", "pack", "--dataset", "msra", "--data-root", str(msra), "--out", str(pack), "--config",
                 "msra", "--option", "test_subject=1", "--no-progress"]) == 0
    meta = json.loads((pack / "a2j-pack.json").read_text())
    held_out = open_dataset("msra", msra, "test", test_subject=1)
    assert meta["depth_dtype"] == "float32" and meta["frames"]["train"] == 72 - len(held_out)
    capsys.readouterr()
    assert main(["train", "--config", "msra", f"data.packed={pack}", f"trainer.run_dir={tmp_path / 'run'}"]) == 2
    assert "publishes no crop mean/std" in capsys.readouterr().err and not (tmp_path / "run").exists()
