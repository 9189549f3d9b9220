"""A real full disk (a small tmpfs mounted under the test's temp folder, where mounting is
allowed): `a2j data pack` and `a2j train` stop at once with one line naming the folder and
"No space left on device" (exit 1), leave no temporary file, and continue once space is freed."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from _train_data import tiny_overrides, write_hand_dataset


@pytest.fixture()
def tiny_disk(tmp_path):
    """A 256 KiB tmpfs; yields (mount point, grow()) where grow() gives it 1 GiB."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")

    def grow() -> None:
        subprocess.run(["mount", "-o", "remount,size=1g", str(mount)], check=True, capture_output=True)
    try:
        yield mount, grow
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def _a2j(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "a2j", *args], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def _one_error_line(proc: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, proc.stderr[-3000:]
    return lines[0]


def _temporaries(folder) -> list:
    return [p for p in folder.rglob("*.tmp")]


@pytest.mark.slow
def test_pack_on_a_full_disk_stops_in_one_line_then_continues(tmp_path, tiny_disk) -> None:
    disk, grow = tiny_disk
    root = write_hand_dataset(tmp_path / "hand", n=40)
    out = disk / "pack"
    cmd = ["data", "pack", "--dataset", "custom", "--data-root", str(root), "--out", str(out), "--no-progress",
           "--option", "label_priors=true", "--depth-dtype", "float32"]
    full = _a2j(*cmd)  # the timeout is the hang this guards against
    assert full.returncode == 1
    line = _one_error_line(full)
    assert line.startswith("a2j data pack: error: ") and f"{out}: No space left on device" in line
    assert json.loads((out / "a2j-pack.json").read_text())["status"] == "packing"
    assert not _temporaries(out)
    grow()
    again = _a2j(*cmd)
    assert again.returncode == 0, again.stderr[-3000:]
    meta = json.loads((out / "a2j-pack.json").read_text())
    assert meta["status"] == "complete" and sum(meta["frames"].values()) == 40


@pytest.mark.slow
def test_train_on_a_full_disk_stops_in_one_line_then_runs(tmp_path, tiny_disk) -> None:
    disk, grow = tiny_disk
    root = write_hand_dataset(tmp_path / "hand", n=8)
    run_dir = disk / "run"
    cmd = ["train", "--config", "synth-hand", *tiny_overrides(root, run_dir, **{
        "optim.epochs": 1, "model.input_size": 32, "trainer.export": "false", "trainer.log_every_n_steps": 50})]
    full = _a2j(*cmd)
    assert full.returncode == 1
    line = _one_error_line(full)
    assert line.startswith("a2j train: error: ") and "No space left on device" in line and str(run_dir) in line
    assert not _temporaries(run_dir)
    grow()
    again = _a2j(*cmd)
    assert again.returncode == 0, again.stderr[-3000:]
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
