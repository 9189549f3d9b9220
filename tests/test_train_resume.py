"""Exact resume: a real `a2j train` process is killed with SIGKILL in the middle of an epoch, then
`a2j train --resume` continues; the final weights are bit-identical (torch.equal) to those of an
uninterrupted run with the same seed — with the `nyu` recipe's augmentation (integer draws,
authors' crop, random erasing), with and without DataLoader worker processes."""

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

EPOCHS, STEPS_PER_EPOCH = 2, 6  # 12 training frames (16 minus 25 % validation), batch 2


def _cmd(root, run_dir, workers: int) -> list[str]:
    overrides = tiny_overrides(root, run_dir, **{
        "optim.epochs": EPOCHS, "optim.decay_every": 1, "optim.decay_factor": 0.5, "model.input_size": 32,
        "data.batch_size": 2, "trainer.checkpoint_every_n_steps": 1, "data.val_fraction": 0.25,
        "data.num_workers": workers, "augment.rotation": 180, "trainer.export": "false"})
    return [sys.executable, "-m", "a2j", "train", "--config", "nyu", *overrides]


ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _weights(path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def _wait_for_step(proc, last, step: int) -> None:
    """Until last.ckpt holds ``step`` or a later one (or the run ended, or 180 s passed)."""
    deadline = time.monotonic() + 180
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            if last.exists() and torch.load(last, map_location="cpu", weights_only=True)["global_step"] >= step:
                return
        except (RuntimeError, OSError, EOFError):  # caught between the rename and the read: look again
            pass
        time.sleep(0.01)


def _kill_after_step(cmd, last, step: int) -> int:
    """Start (or resume) the run, SIGKILL it once last.ckpt holds ``step`` or a later one; the step it holds."""
    proc = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for_step(proc, last, step)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate()
    assert proc.returncode == -signal.SIGKILL, f"the run ended before it was killed: {err[-2000:]}"
    return torch.load(last, map_location="cpu", weights_only=True)["global_step"]


def _straight_weights(root, tmp_path, workers: int) -> dict[str, torch.Tensor]:
    """The final weights of the run without interruption."""
    straight = tmp_path / "straight"
    done = subprocess.run(_cmd(root, straight, workers), env=ENV, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return _weights(straight / "checkpoints" / "last.ckpt")


@pytest.mark.slow
@pytest.mark.parametrize("workers", [0, 2])
def test_sigkill_mid_epoch_then_resume_ends_on_identical_weights(tmp_path, workers: int) -> None:
    root = write_hand_dataset(tmp_path / "data", n=16)
    want = _straight_weights(root, tmp_path, workers)

    run_dir = tmp_path / "run"
    last = run_dir / "checkpoints" / "last.ckpt"
    cmd = _cmd(root, run_dir, workers)
    step0 = _kill_after_step(cmd, last, 1)  # as soon as a checkpoint inside the first epoch exists
    assert 1 <= step0 < EPOCHS * STEPS_PER_EPOCH

    done = subprocess.run(cmd + ["--resume"], env=ENV, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    final = torch.load(last, map_location="cpu", weights_only=True)
    assert final["global_step"] == EPOCHS * STEPS_PER_EPOCH
    assert final["loops"]["fit_loop"]["epoch_progress"]["total"]["processed"] == EPOCHS
    # The decay went on where it stopped; the nyu recipe's schedule (spec §4.1) gives epoch e the
    # rate lr * 0.5 ** (e - 1) here (decay_every 1), so after 2 epochs the next rate is 1e-3 * 0.5.
    assert final["lr_schedulers"][0]["_last_lr"][0] == pytest.approx(1e-3 * 0.5 ** (EPOCHS - 1))
    # The resumed process logged its first step right after the saved one, not from 0.
    rows = list(csv.DictReader(open(run_dir / "csv" / "version_1" / "metrics.csv")))
    assert min(int(r["step"]) for r in rows if r["train/total_step"]) == step0
    got = final["state_dict"]
    assert got.keys() == want.keys()
    different = [k for k in want if not torch.equal(got[k], want[k])]
    assert not different, f"killed at step {step0}: {len(different)} tensors differ, e.g. {different[:3]}"
    assert not list((run_dir / "checkpoints").glob(".*.tmp"))


@pytest.mark.slow
@pytest.mark.parametrize("workers", [0, 2])
def test_any_number_of_kills_resumes_to_identical_weights(tmp_path, workers: int) -> None:
    # Four kills: twice in the first epoch (the second run's checkpoints must count the first run's
    # batches), at the first epoch's end and inside the second epoch.
    root = write_hand_dataset(tmp_path / "data", n=16)
    want = _straight_weights(root, tmp_path, workers)

    run_dir = tmp_path / "run"
    last = run_dir / "checkpoints" / "last.ckpt"
    cmd = _cmd(root, run_dir, workers)
    steps = []
    for i, step in enumerate((2, 4, STEPS_PER_EPOCH, STEPS_PER_EPOCH + 2)):
        steps.append(_kill_after_step(cmd + (["--resume"] if i else []), last, step))
    assert steps == sorted(steps) and steps[-1] < EPOCHS * STEPS_PER_EPOCH, steps
    done = subprocess.run(cmd + ["--resume"], env=ENV, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "not resumable" not in done.stderr  # Lightning's warning is silenced: resume is exact
    got = _weights(last)
    different = [k for k in want if not torch.equal(got[k], want[k])]
    assert not different, f"killed at steps {steps}: {len(different)} tensors differ, e.g. {different[:3]}"


def _interrupt_after_step(cmd, last, step: int, presses: int = 1, sig: int = signal.SIGINT,
                          group: bool = True) -> subprocess.CompletedProcess:
    """Start the run in its own session and send ``sig`` once last.ckpt holds ``step``, ``presses`` times:
    to the whole group (what Ctrl-C in a terminal does, and Slurm's SIGTERM: the loader's workers get it
    too), or to the main process alone (``group=False``: Kubernetes' SIGTERM)."""
    proc = subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    _wait_for_step(proc, last, step)
    for _ in range(presses):
        if group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        time.sleep(0.05)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "group", "status"), [(signal.SIGINT, True, 130), (signal.SIGTERM, True, 143),
                                                      (signal.SIGTERM, False, 143)],
                         ids=["ctrl-c", "sigterm-group", "sigterm-main"])
def test_ctrl_c_or_sigterm_saves_last_ckpt_and_resumes_to_identical_weights(tmp_path, sig, group, status) -> None:
    root = write_hand_dataset(tmp_path / "data", n=16)
    want = _straight_weights(root, tmp_path, 2)
    run_dir = tmp_path / "run"
    last = run_dir / "checkpoints" / "last.ckpt"
    cmd = _cmd(root, run_dir, 2)
    done = _interrupt_after_step(cmd, last, 2, sig=sig, group=group)
    assert done.returncode == status, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert done.stderr.count("stopping after this step") == 1  # said by the main process, not each worker
    step = torch.load(last, map_location="cpu", weights_only=True)["global_step"]
    assert 2 <= step < EPOCHS * STEPS_PER_EPOCH
    assert (f"a2j train: interrupted at step {step}, last.ckpt saved; continue with "
            f"`a2j train --resume {run_dir}`") in done.stderr
    assert not (run_dir / ".a2j.lock").exists()  # the run folder's lock went with the process
    resumed = subprocess.run(cmd + ["--resume"], env=ENV, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    got = _weights(last)
    different = [k for k in want if not torch.equal(got[k], want[k])]
    assert not different, f"interrupted at step {step}: {len(different)} tensors differ, e.g. {different[:3]}"


@pytest.mark.slow
def test_ctrl_c_twice_stops_at_once_and_keeps_the_last_checkpoint(tmp_path) -> None:
    root = write_hand_dataset(tmp_path / "data", n=16)
    run_dir = tmp_path / "run"
    last = run_dir / "checkpoints" / "last.ckpt"
    done = _interrupt_after_step(_cmd(root, run_dir, 0), last, 1, presses=2)
    assert done.returncode == 130, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert "interrupted at once; last.ckpt is the last scheduled one" in done.stderr
    assert torch.load(last, map_location="cpu", weights_only=True)["global_step"] >= 1  # still a checkpoint


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except OSError:
        return []


@pytest.mark.slow
def test_a_killed_loader_worker_is_one_line_and_the_run_resumes_exactly(tmp_path) -> None:
    """kill -9 of one loader worker (what the OOM killer does): one line naming it, exit 1, last.ckpt kept
    and whole, and --resume ends on the weights of the uninterrupted run."""
    if not os.path.exists(f"/proc/{os.getpid()}/task/{os.getpid()}/children"):
        pytest.skip("needs /proc/PID/task/PID/children to find the loader's workers")
    root = write_hand_dataset(tmp_path / "data", n=16)
    want = _straight_weights(root, tmp_path, 2)
    run_dir = tmp_path / "run"
    last = run_dir / "checkpoints" / "last.ckpt"
    cmd = _cmd(root, run_dir, 2)
    proc = subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_step(proc, last, 2)
    workers = _children(proc.pid)
    assert workers, "no loader worker found"
    os.kill(workers[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err[-3000:]
    assert "Traceback" not in err
    assert "a data-loading worker was killed" in err and f"a2j train --resume {run_dir}" in err
    step = torch.load(last, map_location="cpu", weights_only=True)["global_step"]
    assert 2 <= step < EPOCHS * STEPS_PER_EPOCH
    resumed = subprocess.run(cmd + ["--resume"], env=ENV, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    got = _weights(last)
    assert all(torch.equal(got[k], want[k]) for k in want)
