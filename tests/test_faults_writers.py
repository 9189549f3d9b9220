"""Two writers into one output folder: the second is refused at once (exit 2, one line naming the
folder and the process that holds it), a killed holder's lock is taken over; and output flags
write through a symlink, a FIFO or a device node instead of replacing it (all made under the
test's temp folder)."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest
import torch

from _train_data import tiny_overrides, write_hand_dataset
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame
from a2j.evaluation.predictions import write_uvd_txt
from a2j.fileio import LOCK_FILE
from a2j.models import a2j_resnet18

HOLD = textwrap.dedent("""
    import sys, time
    from a2j.fileio import lock_folder
    with lock_folder(sys.argv[1], "data pack"):
        print("held", flush=True)
        time.sleep(120)
""")


@pytest.fixture()
def holder(tmp_path):
    """Start a process that holds a folder's lock; yields (start(folder) -> Popen)."""
    procs = []

    def start(folder):
        proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "held"
        procs.append(proc)
        return proc
    yield start
    for p in procs:
        p.kill()
        p.wait()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    spec = get_spec("nyu")
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, depth=True, input_size=64)
    ckpt = save_checkpoint(root / "nyu.safetensors", model, metadata_for(spec, "resnet18", input_size=64))
    frame = root / "frame.npy"
    np.save(frame, synth_frame(preset("nyu"), 0, "test", 0).depth)
    data = write_hand_dataset(root / "hand", n=8)
    return {"ckpt": ckpt, "frame": frame, "hand": data, "root": root}


def _argv(command: str, out, inputs) -> list[str]:
    return {
        "synth": ["synth", "--dataset", "nyu", "--frames", "2", "--split", "test", "--quiet", str(out)],
        "predict": ["predict", str(inputs["ckpt"]), str(inputs["frame"]), "--out", str(out)],
        "data pack": ["data", "pack", "--dataset", "custom", "--data-root", str(inputs["hand"]), "--out", str(out),
                      "--no-progress", "--option", "label_priors=true"],
        "train": ["train", "--config", "synth-hand",
                  *tiny_overrides(inputs["hand"], out, **{"optim.epochs": 1, "trainer.export": "false"})],
    }[command]


@pytest.mark.parametrize("command", ["synth", "predict", "data pack", "train"])
def test_a_second_writer_is_refused_naming_the_holder_then_takes_over_a_killed_one(
        command, tmp_path, holder, inputs, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    proc = holder(out)
    assert main(_argv(command, out, inputs)) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert str(out) in lines[0] and f"a2j data pack (process {proc.pid} on" in lines[0], lines[0]
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # nothing of the second writer's
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    # The kernel dropped the dead holder's lock: the same command now runs, and lets go of the folder.
    assert main(_argv(command, out, inputs)) == 0, capsys.readouterr().err
    assert not (out / LOCK_FILE).exists()


def test_a_folder_made_only_for_the_lock_is_removed_when_nothing_is_written(tmp_path, inputs, capsys) -> None:
    out = tmp_path / "new" / "out"
    assert main(["predict", str(inputs["ckpt"]), str(tmp_path / "missing.npy"), "--out", str(out)]) == 2
    assert not out.exists()


def test_predict_refuses_an_earlier_runs_folder_unless_overwrite(tmp_path, inputs, capsys) -> None:
    out = tmp_path / "out"
    assert main(["predict", str(inputs["ckpt"]), str(inputs["frame"]), "--out", str(out)]) == 0
    keep = out / "notes.txt"
    keep.write_text("mine")
    first = (out / "frame.json").read_bytes()
    capsys.readouterr()
    assert main(["predict", str(inputs["ckpt"]), str(inputs["frame"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds the results of an earlier a2j predict (predictions.csv)" in err and "--overwrite" in err
    other = tmp_path / "other.npy"
    np.save(other, synth_frame(preset("nyu"), 0, "test", 1).depth)
    assert main(["predict", str(inputs["ckpt"]), str(other), "--out", str(out), "--overwrite"]) == 0
    # the earlier run's files are gone, the user's own file is kept
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "other.json", "other.png", "predictions.csv"]
    assert keep.read_text() == "mine" and first


# ---------------------------------------------------------------- special files behind an output flag
@pytest.fixture(scope="module")
def icvl_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("icvl")
    rng = np.random.default_rng(0)
    gt = np.stack([rng.uniform(100, 220, (5, 16)), rng.uniform(60, 180, (5, 16)),
                   rng.uniform(300, 500, (5, 16))], axis=-1)
    write_uvd_txt(root / "gt.txt", gt)
    write_uvd_txt(root / "pred.txt", gt + 2.0)
    return root / "pred.txt", root / "gt.txt"


def _evaluate(icvl_files, json_path) -> list[str]:
    pred, gt = icvl_files
    return ["evaluate", "--dataset", "icvl", str(pred), str(gt), "--json", str(json_path)]


def test_json_through_a_fifo_reaches_the_reader_and_leaves_a_fifo(tmp_path, icvl_files) -> None:
    fifo = tmp_path / "metrics.fifo"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()), daemon=True)
    reader.start()
    assert main(_evaluate(icvl_files, fifo)) == 0
    reader.join(10)
    assert '"mean_error_mm"' in got[0]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and sorted(os.listdir(tmp_path)) == ["metrics.fifo"]


def test_json_to_a_full_device_node_is_exit_1_and_the_node_stays(tmp_path, icvl_files, capsys) -> None:
    full = tmp_path / "full"
    try:
        os.mknod(full, 0o600 | stat.S_IFCHR, os.makedev(1, 7))  # the kernel's "full" device, in the temp folder
        open(full, "rb").close()
    except OSError as err:
        pytest.skip(f"cannot make a device node here: {err}")
    assert main(_evaluate(icvl_files, full)) == 1
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1 and f"{full}: No space left on device" in lines[0] and "Traceback" not in err
    assert stat.S_ISCHR(os.stat(full).st_mode)


def test_json_through_a_symlink_updates_its_target(tmp_path, icvl_files) -> None:
    target = tmp_path / "kept" / "metrics.json"
    target.parent.mkdir()
    target.write_text("{}\n")
    link = tmp_path / "metrics.json"
    link.symlink_to(target)
    assert main(_evaluate(icvl_files, link)) == 2  # an earlier result: kept without --overwrite
    assert target.read_text() == "{}\n"
    assert main([*_evaluate(icvl_files, link), "--overwrite"]) == 0
    assert link.is_symlink() and '"mean_error_mm"' in target.read_text()


@pytest.mark.parametrize("command", ["synth", "predict", "data pack", "train"])
def test_a_link_where_the_lock_goes_is_refused_and_its_target_untouched(command, tmp_path, inputs, capsys) -> None:
    precious = tmp_path / "precious.txt"
    precious.write_text("the user's words\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_FILE).symlink_to("../precious.txt")
    assert main(_argv(command, out, inputs)) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "symbolic link" in lines[0] and LOCK_FILE in lines[0], err
    assert precious.read_text() == "the user's words\n" and (out / LOCK_FILE).is_symlink()


def test_a_refused_overwrite_leaves_the_earlier_results_as_they_were(tmp_path, inputs, capsys) -> None:
    """--overwrite replaces only once the new run is complete: a run refused at its first frame (an
    all-zero frame) leaves every earlier file byte for byte."""
    out = tmp_path / "out"
    assert main(["predict", str(inputs["ckpt"]), str(inputs["frame"]), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    empty = tmp_path / "empty.npy"
    np.save(empty, np.zeros((480, 640), np.float32))
    assert main(["predict", str(inputs["ckpt"]), str(empty), "--out", str(out), "--overwrite"]) == 2
    assert "holds no depth" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_killed_predict_leaves_no_frames_without_a_table(tmp_path, inputs) -> None:
    """kill -9 in the middle of a run: the folder holds no frame of it (they wait, hidden, for the table),
    so the next run starts clean and removes what the dead one left."""
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(40):
        np.save(frames / f"f{i:03d}.npy", synth_frame(preset("nyu"), 0, "test", i % 4).depth)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "a2j", "predict", str(inputs["ckpt"]), str(frames), "--out",
                             str(out), "--threads", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    import time

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob(".a2j-predict.*/*.json")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert list(out.glob(".a2j-predict.*/*.json")), "the run ended before it was killed"
    assert [p.name for p in out.iterdir() if not p.name.startswith(".")] == []
    assert main(["predict", str(inputs["ckpt"]), str(inputs["frame"]), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["frame.json", "frame.png", "predictions.csv"]
