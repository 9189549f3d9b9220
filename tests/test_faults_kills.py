"""Any number of kills, at any moment: a property-based check of the long commands. Hypothesis draws
when to ``kill -9`` a2j synth, a2j data pack and a2j predict (one to three times); the same command is
then run to its end, and the invariants must hold: a file the user put in the output folder is
unchanged, the result equals an uninterrupted run's (byte for byte; a pack's frames each once, in
order), and nothing half-written is left. (Training's own version of this is in test_train_resume.py.)"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.data.specs import get_spec
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.slow
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
KILLS = st.lists(st.floats(min_value=0.2, max_value=4.0), min_size=1, max_size=3)
SETTINGS = settings(max_examples=3, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
NOTE = b"the user's own notes\n"


def _a2j(*args: str) -> list[str]:
    return [sys.executable, "-m", "a2j", *args]


def _run_with_kills(argv: list[str], kills: list[float], between=None) -> None:
    """``argv`` killed with SIGKILL after each delay of ``kills`` (when still running), ``between(i)`` after
    kill i, then run to its end, which must succeed."""
    for i, delay in enumerate(kills):
        proc = subprocess.Popen(argv, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            proc.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=120)
        if proc.returncode == 0:
            # it finished before the kill came (a fast machine): nothing was interrupted, and running it
            # again would meet its own results (a2j predict then asks for --overwrite)
            return
        if between is not None:
            between(i)
    done = subprocess.run(argv, env=ENV, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("kills")
    synth_argv = ["synth", "--dataset", "nyu", "--frames", "24", "--split", "train", "--workers", "1", "--no-progress"]
    subprocess.run(_a2j(*synth_argv, "--out", str(root / "synth")), env=ENV, check=True, capture_output=True)
    pack_argv = ["data", "pack", "--dataset", "nyu", "--data-root", str(root / "synth"), "--shard-frames", "4",
                 "--no-progress", "data.val_fraction=0.2"]
    subprocess.run(_a2j(*pack_argv, "--out", str(root / "pack")), env=ENV, check=True, capture_output=True)
    spec = get_spec("nyu")
    torch.manual_seed(0)
    ckpt = save_checkpoint(root / "m.safetensors", a2j_resnet18(num_joints=spec.num_joints, input_size=64),
                           metadata_for(spec, "resnet18", input_size=64))
    frames = root / "frames"
    frames.mkdir()
    for i, png in enumerate(sorted((root / "synth" / "train").glob("depth_*.png"))[:24]):
        (frames / f"f{i:03d}.png").write_bytes(png.read_bytes())
    predict_argv = ["predict", str(ckpt), str(frames), "--threads", "1", "--no-overlay"]
    subprocess.run(_a2j(*predict_argv, "--out", str(root / "predict")), env=ENV, check=True, capture_output=True)
    return {"root": root, "synth": synth_argv, "pack": pack_argv, "predict": predict_argv}


@SETTINGS
@given(kills=KILLS)
def test_synth_killed_any_number_of_times(base, tmp_path_factory, kills) -> None:
    out = tmp_path_factory.mktemp("synth") / "out"

    def add_note(i: int) -> None:
        if i == 0 and out.is_dir():
            (out / "NOTES.txt").write_bytes(NOTE)

    _run_with_kills(_a2j(*base["synth"], "--out", str(out)), kills, add_note)
    got = _files(out)
    if "NOTES.txt" in got:
        assert got.pop("NOTES.txt") == NOTE
    assert got == _files(base["root"] / "synth")


@SETTINGS
@given(kills=st.lists(st.floats(min_value=0.5, max_value=9.0), min_size=1, max_size=3))
def test_data_pack_killed_any_number_of_times(base, tmp_path_factory, kills) -> None:
    from litdata import StreamingDataset

    out = tmp_path_factory.mktemp("pack") / "out"
    _run_with_kills(_a2j(*base["pack"], "--out", str(out)), kills)
    for half in ("train", "val"):
        want, got = StreamingDataset(str(base["root"] / "pack" / half)), StreamingDataset(str(out / half))
        assert len(got) == len(want)  # each frame once
        for i in range(len(want)):
            a, b = want[i], got[i]
            assert a["index"] == b["index"] and a["name"] == b["name"]
            assert np.array_equal(a["depth"], b["depth"])


@SETTINGS
@given(kills=KILLS)
def test_predict_killed_any_number_of_times(base, tmp_path_factory, kills) -> None:
    out = tmp_path_factory.mktemp("predict") / "out"
    out.mkdir()
    (out / "NOTES.txt").write_bytes(NOTE)
    _run_with_kills(_a2j(*base["predict"], "--out", str(out)), kills)
    got = _files(out)
    assert got.pop("NOTES.txt") == NOTE
    assert got == _files(base["root"] / "predict")  # no hidden folder of a killed run is left either
