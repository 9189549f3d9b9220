"""Interrupt and resume: a real `a2j train` process is killed with SIGKILL right after its first
mid-epoch checkpoint, then `a2j train --resume` continues from that step and finishes the run."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from _train_data import tiny_overrides, write_hand_dataset

EPOCHS, STEPS_PER_EPOCH = 2, 3  # 12 training frames (16 minus 25 % validation), batch 4


@pytest.mark.slow
def test_sigkill_then_resume_continues_from_the_saved_step(tmp_path) -> None:
    root = write_hand_dataset(tmp_path / "data", n=16)
    run_dir = tmp_path / "run"
    overrides = tiny_overrides(root, run_dir, **{
        "optim.epochs": EPOCHS, "optim.decay_every": 1, "optim.decay_factor": 0.5, "data.input_size": 64,
        "trainer.checkpoint_every_n_steps": 1, "data.val_fraction": 0.25})
    cmd = [sys.executable, "-m", "a2j", "train", "--config", "synth-hand", *overrides]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    last = run_dir / "checkpoints" / "last.ckpt"

    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate()
    assert proc.returncode == -signal.SIGKILL, f"the run ended before it was killed: {err[-2000:]}"

    saved = torch.load(last, map_location="cpu", weights_only=True)  # the file is whole despite the kill
    step0 = saved["global_step"]
    assert 1 <= step0 < EPOCHS * STEPS_PER_EPOCH

    done = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    final = torch.load(last, map_location="cpu", weights_only=True)
    assert final["global_step"] == EPOCHS * STEPS_PER_EPOCH
    # saved at the end of the last epoch, after its batches and validation ("processed")
    assert final["loops"]["fit_loop"]["epoch_progress"]["total"]["processed"] == EPOCHS
    # The step decay went on where it stopped: lr 1e-3 halved once per epoch boundary crossed.
    assert final["lr_schedulers"][0]["_last_lr"][0] == pytest.approx(1e-3 * 0.5 ** EPOCHS)
    # The resumed process logged its first step right after the saved one, not from 0.
    rows = list(csv.DictReader(open(run_dir / "csv" / "version_1" / "metrics.csv")))
    steps = [int(r["step"]) for r in rows if r["train/total_step"]]
    assert min(steps) == step0
    assert (run_dir / "best.safetensors").is_file() and (run_dir / "last.safetensors").is_file()
    assert not list((run_dir / "checkpoints").glob(".*.tmp"))
