"""Interrupted work: Ctrl-C in a command is exit 130 with one line (and `live` still prints its
summary); an interrupted `a2j synth` is named as such by the commands that read it; `--resume`
finds the config in last.ckpt when config.json is gone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from _train_data import tiny_overrides, write_hand_dataset
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame, write_dataset
from a2j.models import a2j_resnet18


def _ctrl_c_after(args: list[str], wait_for: str, seconds: float = 0.5,
                  sig: int = signal.SIGINT) -> subprocess.CompletedProcess:
    """Run ``a2j ARGS`` in its own session; once ``wait_for`` shows on stdout/stderr, ``sig`` the group."""
    proc = subprocess.Popen([sys.executable, "-u", "-m", "a2j", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    seen = []
    deadline = time.monotonic() + 120
    for line in proc.stdout:
        seen.append(line)
        if wait_for in line or time.monotonic() > deadline:
            break
    time.sleep(seconds)
    os.killpg(proc.pid, sig)
    rest, _ = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(args, proc.returncode, "".join(seen) + rest, "")


def _live_inputs(tmp_path, n: int):
    """A tiny NYU checkpoint and a folder of ``n`` rendered frames for a2j live."""
    spec = get_spec("nyu")
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, depth=True, input_size=32)
    ckpt = save_checkpoint(tmp_path / "m.safetensors", model, metadata_for(spec, "resnet18", input_size=32))
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(n):
        np.save(frames / f"f{i}.npy", synth_frame(preset("nyu"), 0, "test", i).depth)
    return ckpt, frames


def test_ctrl_c_in_live_loop_prints_the_summary_and_exits_130(tmp_path) -> None:
    ckpt, frames = _live_inputs(tmp_path, 2)
    done = _ctrl_c_after(["live", str(ckpt), "--source", "folder", "--path", str(frames), "--loop",
                          "--threads", "1"], "FPS")
    assert done.returncode == 130, done.stdout[-3000:]
    assert "Traceback" not in done.stdout
    assert "interrupted: " in done.stdout and "FPS overall" in done.stdout


def test_sigterm_in_live_is_143_after_the_summary(tmp_path) -> None:
    ckpt, frames = _live_inputs(tmp_path, 1)
    done = _ctrl_c_after(["live", str(ckpt), "--source", "folder", str(frames), "--loop", "--threads", "1",
                          "--jsonl", str(tmp_path / "poses.jsonl")], "FPS", sig=signal.SIGTERM)
    assert done.returncode == 143, done.stdout[-3000:]
    assert "Traceback" not in done.stdout and "FPS overall" in done.stdout
    lines = (tmp_path / "poses.jsonl").read_text().splitlines()
    assert lines and all(json.loads(line)["hands"] is not None for line in lines)  # every line whole


@pytest.mark.parametrize(("sig", "status", "said"), [(signal.SIGINT, 130, "interrupted"),
                                                     (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_ctrl_c_or_sigterm_in_synth_is_one_line(tmp_path, sig, status, said) -> None:
    done = _ctrl_c_after(["synth", "--dataset", "nyu", "--frames", "400", "--workers", "1", str(tmp_path / "s")],
                         "", seconds=3, sig=sig)
    assert done.returncode == status, done.stdout[-3000:]
    assert "Traceback" not in done.stdout and f"a2j synth: {said}" in done.stdout
    # and the folder it left is named as interrupted by what reads it next
    assert main(["data", "check", "--dataset", "nyu", "--data-root", str(tmp_path / "s"), "--no-progress"]) == 2


def test_data_check_and_train_name_an_interrupted_synth(tmp_path, capsys) -> None:
    root = tmp_path / "s"
    write_dataset("custom", root, 4, split="train", progress=False)
    marker = root / "a2j-synth.json"
    record = json.loads(marker.read_text())
    marker.write_text(json.dumps({"complete": False, "preexisting": []}))  # what a kill mid-render leaves
    (root / "train.txt").unlink()
    for argv in (["data", "check", "--dataset", "custom", "--data-root", str(root), "--no-progress"],
                 ["train", "--config", "synth-hand", *tiny_overrides(root, tmp_path / "run")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "an interrupted a2j synth" in err and "run the same a2j synth command again" in err, err
    assert record["complete"] is True


@pytest.mark.slow
def test_resume_without_config_json_reads_the_config_from_last_ckpt(tmp_path, capsys) -> None:
    root = write_hand_dataset(tmp_path / "hand", n=8)
    run_dir = tmp_path / "run"
    over = tiny_overrides(root, run_dir, **{"optim.epochs": 1, "model.input_size": 32, "trainer.export": "false"})
    assert main(["train", "--config", "synth-hand", *over]) == 0
    (run_dir / "config.json").unlink()
    capsys.readouterr()
    # one more epoch than the finished run: the stored config plus an override
    assert main(["train", "--resume", str(run_dir), "optim.epochs=2"]) == 0, capsys.readouterr().err
    assert torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)["epoch"] == 1


@pytest.mark.slow
def test_resume_with_the_preset_finds_the_data_folder_the_run_used(tmp_path, capsys) -> None:
    # README: `a2j train --config nyu --resume` continues runs/nyu without data.root given again
    root = write_hand_dataset(tmp_path / "hand", n=8)
    run_dir = tmp_path / "run"
    over = tiny_overrides(root, run_dir, **{"optim.epochs": 1, "model.input_size": 32, "trainer.export": "false"})
    assert main(["train", "--config", "nyu", *over]) == 0  # the nyu preset names no data.root
    without_root = [o for o in over if not o.startswith("data.root=")] + ["optim.epochs=2"]
    assert main(["train", "--config", "nyu", *without_root, "--resume"]) == 0, capsys.readouterr().err
    assert torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)["epoch"] == 1


@pytest.mark.slow
def test_a_killed_synth_worker_is_one_line_exit_1_and_the_same_command_finishes(tmp_path) -> None:
    """kill -9 of one rendering process of `a2j synth --workers 2` (the OOM killer's way): one line, exit 1;
    running the same command again completes the set."""
    if not os.path.exists(f"/proc/{os.getpid()}/task/{os.getpid()}/children"):
        pytest.skip("needs /proc to find the worker processes")
    argv = [sys.executable, "-m", "a2j", "synth", "--dataset", "nyu", "--frames", "300", "--split", "train",
            "--workers", "2", "--no-progress", "--out", str(tmp_path / "s")]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers: list[int] = []
    deadline = time.monotonic() + 60
    while not workers and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
            kids = [int(p) for p in f.read().split()]
        for kid in kids:
            try:
                with open(f"/proc/{kid}/cmdline", "rb") as f:
                    if b"spawn_main" in f.read():
                        workers.append(kid)
            except OSError:
                pass
    assert workers, "no rendering worker found"
    time.sleep(0.5)
    os.kill(workers[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err[-3000:]
    assert "Traceback" not in err and "a worker process was killed" in err
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert main(["data", "check", "--dataset", "nyu", "--data-root", str(tmp_path / "s"), "--split", "train",
                 "--no-progress"]) == 0
