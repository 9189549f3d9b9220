"""Bad input to `a2j train`, as a table: each case exits 2 with one line naming the file or field,
prints no traceback, and leaves nothing behind (no run folder for a refused config; a refused
resume changes nothing in the run folder)."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest
import torch

from _files import flip_tensor_byte
from _train_data import tiny_overrides, write_hand_dataset
from a2j.cli import main


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    base = tmp_path_factory.mktemp("bad")
    root = write_hand_dataset(base / "data", n=12)
    run = base / "done"
    torch.set_num_threads(1)
    assert main(["train", "--config", "synth-hand", *_ok(root, run)]) == 0
    return root, run


def _ok(root: Path, run: Path, **extra) -> list[str]:
    return tiny_overrides(root, run, **{"optim.epochs": 1, "model.input_size": 32, "trainer.export": "false",
                                        **extra})


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# (case id, extra overrides or argv builder, text the message must contain)
CONFIG_CASES = [
    ("decay_every=0", {"optim.decay_every": 0}, "field 'optim.decay_every'"),
    ("epochs=-1", {"optim.epochs": -1}, "field 'optim.epochs'"),
    ("lr<0", {"optim.lr": -1e-3}, "field 'optim.lr'"),
    ("lr=0", {"optim.lr": 0}, "field 'optim.lr'"),
    ("batch_size=0", {"data.batch_size": 0}, "field 'data.batch_size'"),
    ("num_workers<0", {"data.num_workers": -1}, "field 'data.num_workers'"),
    ("val_fraction=1.5", {"data.val_fraction": 1.5}, "field 'data.val_fraction'"),
    ("erase_prob=2", {"augment.erase_prob": 2}, "field 'augment.erase_prob'"),
    ("scale reversed", {"augment.scale": "1.5,0.5"}, "field 'augment'"),
    ("unknown key", {"optim.lrr": 1}, "unknown key 'optim.lrr'; known keys here: lr"),
    ("unknown model key", {"model.widths": 3}, "unknown key 'model.widths'"),
    ("bad backbone", {"model.backbone": "resnet9"}, "field 'model.backbone'"),
    ("input_size not /16", {"model.input_size": 40}, "field 'model.input_size'"),
    ("not a number", {"optim.lr": "fast"}, "field 'optim.lr'"),
    ("bad bool", {"model.pretrained": "maybe"}, "field 'model.pretrained'"),
    ("bad literal", {"loss.variant": "mine"}, "field 'loss.variant'"),
    ("max_steps<-1", {"trainer.max_steps": -5}, "field 'trainer.max_steps'"),
    ("weight_decay<0", {"optim.weight_decay": -1}, "field 'optim.weight_decay'"),
    ("max_minutes=inf", {"trainer.max_minutes": "inf"}, "field 'trainer.max_minutes'"),
    ("loss.lam=inf", {"loss.lam": "inf"}, "field 'loss.lam'"),
    ("noise_sigma=nan", {"augment.noise_sigma": "nan"}, "field 'augment"),
    ("scale to inf", {"augment.scale": "0.5,inf"}, "field 'augment"),
    ("accelerator typo", {"trainer.accelerator": "gpux"}, "field 'trainer.accelerator'"),
    ("devices<0", {"trainer.devices": -2}, "field 'trainer.devices'"),
    ("devices=0", {"trainer.devices": 0}, "field 'trainer.devices'"),
    ("devices list", {"trainer.devices": "0,0"}, "field 'trainer.devices'"),
]


def _check_refused(code: int, capsys, must: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert must in err, err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize("case, extra, must", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_bad_config_values(tmp_path, capsys, case, extra, must) -> None:
    root = write_hand_dataset(tmp_path / "data", n=4)
    run = tmp_path / "run"
    code = main(["train", "--config", "synth-hand", *_ok(root, run, **extra)])
    err = _check_refused(code, capsys, must)
    assert "override" in err  # the source of the bad value
    assert not run.exists()


def test_bad_files(tmp_path, capsys) -> None:
    root = write_hand_dataset(tmp_path / "data", n=4)
    run = tmp_path / "run"
    cases = [
        ("bad.yaml", "optim: [1, 2\n", "bad.yaml: cannot parse"),
        ("list.yaml", "- 1\n- 2\n", "list.yaml: expected a mapping"),
        ("unknown.json", '{"optim": {"learning_rate": 1}}', "unknown.json: unknown key 'optim.learning_rate'"),
        ("range.json", '{"optim": {"decay_every": 0}}', "range.json: field 'optim.decay_every'"),
        ("preset.yaml", "preset: nope\n", "preset.yaml: field 'preset': unknown preset"),
        ("binary.yaml", b"\xff\xfe\x00garbage", "binary.yaml"),
    ]
    for name, text, must in cases:
        path = tmp_path / name
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        _check_refused(main(["train", "--config", str(path), *_ok(root, run)]), capsys, must)
        assert not run.exists(), name
    _check_refused(main(["train", "--config", str(tmp_path / "missing.yaml")]), capsys, "missing.yaml")


def test_missing_data_and_prior_files(tmp_path, capsys) -> None:
    root = write_hand_dataset(tmp_path / "data", n=4)
    run = tmp_path / "run"
    code = main(["train", "--config", "synth-hand", *_ok(tmp_path / "nowhere", run)])
    _check_refused(code, capsys, "nowhere")
    assert not run.exists()
    # The recipe trains on precomputed centres: without the file (and without label_priors) it stops.
    code = main(["train", "--config", "synth-hand", *_ok(root, run, **{"data.label_priors": "false"})])
    _check_refused(code, capsys, str(root / "centers_train.txt"))
    assert not run.exists()
    code = main(["train", "--config", "synth-hand", *_ok(root, run, **{"data.centers": str(tmp_path / "c.txt")})])
    _check_refused(code, capsys, "c.txt")
    assert not run.exists()


@pytest.mark.parametrize("content, must", [
    (b"", "is not a readable training checkpoint"),
    (b"\x80\x02garbage that is no pickle", "is not a readable training checkpoint"),
    (b"PK\x03\x04 truncated zip", "is not a readable training checkpoint"),
    ("torch-dict", "is not an a2j training checkpoint"),
    ("flipped", "fails its CRC-32 check"),
    ("cut", "its zip directory is missing: the file is truncated, e.g. an interrupted copy)"),
], ids=["empty", "garbage", "truncated-zip", "not-lightning", "changed-byte", "cut-in-half"])
def test_resume_from_a_broken_last_ckpt(tiny, tmp_path, capsys, content, must) -> None:
    root, done = tiny
    run = tmp_path / "run"
    shutil.copytree(done, run)
    last = run / "checkpoints" / "last.ckpt"
    if content == "torch-dict":
        torch.save({"weights": torch.zeros(2)}, last)
    elif content == "flipped":  # one byte of a stored tensor: torch.load alone would resume from it
        flip_tensor_byte(last, last)
    elif content == "cut":  # the real checkpoint, its second half lost
        last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    else:
        last.write_bytes(content)
    before = _snapshot(run)
    err = _check_refused(main(["train", "--config", "synth-hand", *_ok(root, run), "--resume"]), capsys, must)
    assert str(last) in err
    assert _snapshot(run) == before


def test_refused_resume_override_changes_nothing(tiny, tmp_path, capsys) -> None:
    root, done = tiny
    run = tmp_path / "run"
    shutil.copytree(done, run)
    before = _snapshot(run)
    # a range error in the override: refused while the config loads
    _check_refused(main(["train", "--resume", str(run), "optim.decay_every=0"]), capsys, "field 'optim.decay_every'")
    assert _snapshot(run) == before
    # a network the checkpoint does not fit: refused before anything is written
    code = main(["train", "--resume", str(run), "model.backbone=resnet34"])
    _check_refused(code, capsys, "does not fit the configured network")
    assert _snapshot(run) == before
    # ... and the run still resumes afterwards (its config.json is intact)
    assert main(["train", "--resume", str(run), "optim.epochs=1", "trainer.export=false"]) == 0


def test_resume_with_a_broken_config_json(tiny, tmp_path, capsys) -> None:
    root, done = tiny
    run = tmp_path / "run"
    shutil.copytree(done, run)
    (run / "config.json").write_text("{not json")
    before = _snapshot(run)
    _check_refused(main(["train", "--resume", str(run)]), capsys, "config.json is not a JSON config")
    assert _snapshot(run) == before
    (run / "config.json").write_text('{"optim": {"epochs": 0}}')
    _check_refused(main(["train", "--resume", str(run)]), capsys, "config.json: field 'optim.epochs'")


def test_existing_run_without_resume(tiny, tmp_path, capsys) -> None:
    root, done = tiny
    run = tmp_path / "run"
    shutil.copytree(done, run)
    before = _snapshot(run)
    _check_refused(main(["train", "--config", "synth-hand", *_ok(root, run)]), capsys, "already holds a run")
    assert _snapshot(run) == before


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA GPU")
def test_a_gpu_asked_for_where_there_is_none_is_one_line_exit_1(tmp_path, capsys) -> None:
    root = write_hand_dataset(tmp_path / "data", n=4)
    code = main(["train", "--config", "synth-hand", *_ok(root, tmp_path / "run", **{"trainer.accelerator": "gpu"})])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "trainer.accelerator=gpu" in err and "no CUDA GPU" in err
