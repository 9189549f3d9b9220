"""Frames without a hand or person (``a2j synth --empty-frames``): rendered, listed, read, left out.

The truth each test uses is outside the code it checks: the rendered label image (no hand pixel
in an empty frame), the frames rendered with the flag off (the other frames keep their bytes),
a binomial bound on the share, and errors computed by hand over the frames that hold a hand."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from a2j.data.readers import open_dataset
from a2j.data.synth import hand, write_dataset
from a2j.data.synth.frames import is_empty_frame, synth_frame
from a2j.data.synth.scene import preset
from a2j.data.synth.writers.msra import msra_folders, msra_hints


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_empty_frames_show_no_hand_and_the_others_keep_their_pixels() -> None:
    base = preset("nyu")
    mixed = replace(base, empty_fraction=0.5)
    empties = 0
    for i in range(12):
        f = synth_frame(mixed, 0, "test", i)
        if not f.present:
            empties += 1
            assert not (f.label == hand.LABEL_HAND).any(), f"frame {i}: an empty frame shows hand pixels"
            assert not f.visible.any()
        else:
            assert (f.label == hand.LABEL_HAND).sum() > 100
            same = synth_frame(base, 0, "test", i)
            np.testing.assert_array_equal(f.depth, same.depth)  # the flag does not touch the other frames
            np.testing.assert_array_equal(f.joints_uvd, same.joints_uvd)
    assert 0 < empties < 12


def test_the_share_is_the_fraction_asked_for_and_a_larger_one_only_adds_frames() -> None:
    n = 2000
    low = np.array([is_empty_frame(replace(preset("icvl"), empty_fraction=0.1), 3, "train", i) for i in range(n)])
    high = np.array([is_empty_frame(replace(preset("icvl"), empty_fraction=0.3), 3, "train", i) for i in range(n)])
    # binomial: 4.5 standard deviations around n * F
    assert abs(low.sum() - 0.1 * n) < 4.5 * np.sqrt(n * 0.1 * 0.9)
    assert abs(high.sum() - 0.3 * n) < 4.5 * np.sqrt(n * 0.3 * 0.7)
    assert not (low & ~high).any()


@pytest.mark.parametrize("dataset", ["nyu", "icvl", "hands2017", "msra", "itop-side", "k2hpd", "custom"])
def test_every_layout_lists_its_empty_frames_and_its_reader_marks_them(tmp_path, dataset) -> None:
    root = tmp_path / dataset
    write_dataset(dataset, root, 10, split="both", test_frames=8, progress=False, empty_fraction=0.4)
    p = replace(preset(dataset if dataset != "custom" else "custom-hand"), empty_fraction=0.4)
    splits = ["all"] if dataset == "msra" else ["train", "test"]
    for split in splits:
        reader = open_dataset(dataset, root, split=split)
        assert reader.empty_source is not None
        hints = [{}] * len(reader)
        if dataset == "itop-side":  # the reader keeps the valid frames: rows of the file's list
            rows = reader._source_index
        elif dataset == "msra":  # folders in the reader's order, frames in the writer's
            folders = msra_folders(18)
            where = {f"{s}/{g}/{k:06d}_depth.bin": i for i, (s, g, k) in enumerate(folders)}
            rows = [where[name] for name in reader.names]
            hints = [msra_hints(folders)[i] for i in rows]
        else:
            rows = np.arange(len(reader))
        truth_split = "train" if dataset == "msra" else split
        # the truth: the rendered label image of each frame (a kind of its own for bodies)
        for k, row in enumerate(rows):
            f = synth_frame(p, 0, truth_split, int(row), **hints[k])
            shown = (f.label == hand.LABEL_HAND).any() if p.kind == "hand" else (f.label >= 0).any()
            assert bool(reader.present[k]) == bool(shown), f"{dataset} {split} frame {reader.names[k]}"
        assert reader[int(np.argmin(reader.present))].present == bool(reader.present.all())


def test_no_flag_writes_no_list_and_the_same_bytes(tmp_path) -> None:
    write_dataset("nyu", tmp_path / "a", 4, split="test", progress=False)
    write_dataset("nyu", tmp_path / "b", 4, split="test", progress=False, empty_fraction=0.0)
    assert not list((tmp_path / "a").glob("a2j_empty*"))
    for png in sorted((tmp_path / "a" / "test").glob("*.png")):
        assert _digest(png) == _digest(tmp_path / "b" / "test" / png.name)
    assert open_dataset("nyu", tmp_path / "a", split="test").present.all()


def test_a_hand_written_list_is_read_and_a_wrong_name_is_named(tmp_path) -> None:
    root = tmp_path / "nyu"
    write_dataset("nyu", root, 4, split="test", progress=False)
    (root / "a2j_empty_test.txt").write_text("# mine\n\ntest/depth_1_0000002.png\n")
    reader = open_dataset("nyu", root, split="test")
    assert reader.present.tolist() == [True, False, True, True]
    (root / "a2j_empty_test.txt").write_text("test/depth_1_0000002.png\ntest/depth_1_0000099.png\n")
    with pytest.raises(ValueError, match=r"a2j_empty_test\.txt, line 2: 'test/depth_1_0000099\.png' is not a frame"):
        open_dataset("nyu", root, split="test")


def test_msra_pooled_list_marks_each_fold_s_own_frames(tmp_path) -> None:
    root = tmp_path / "msra"
    write_dataset("msra", root, 27, split="train", progress=False, empty_fraction=0.4)
    listed = {ln for ln in (root / "a2j_empty.txt").read_text().splitlines() if ln and not ln.startswith("#")}
    test = open_dataset("msra", root, split="test", test_subject=0)
    train = open_dataset("msra", root, split="train", test_subject=0)
    marked = {n for r in (test, train) for n, p in zip(r.names, r.present, strict=True) if not p}
    assert marked == listed and listed


def test_training_and_scoring_leave_the_empty_frames_out(tmp_path) -> None:
    from a2j.inference.split import SplitPredictions, score_split
    from a2j.training.datamodule import A2JDataModule
    from a2j.training.loading import load_config

    root = tmp_path / "nyu"
    write_dataset("nyu", root, 20, split="train", progress=False, empty_fraction=0.3)
    reader = open_dataset("nyu", root, split="train")
    empty = set(np.flatnonzero(~reader.present).tolist())
    assert empty
    data = A2JDataModule(load_config("synth-hand", [f"data.root={root}", "data.val_fraction=0.25"]))
    used = set(data.train_indices.tolist()) | set(data.val_indices.tolist())
    assert used == set(range(20)) - empty
    assert f"{len(empty)} frames without a hand" in data.empty_note

    # scoring: every joint of the hand frames 10 px off in u at the labels' depth; the empty frames absurd
    gt = reader.joints_uvd.copy()
    pred = gt.copy()
    pred[:, :, 0] += 10.0
    pred[sorted(empty)] = gt[sorted(empty)] + 5000.0
    from a2j.camera import uvd_to_xyz
    intr = reader.spec.intrinsics
    keep = reader.present
    by_hand = np.linalg.norm(uvd_to_xyz(pred[keep], intr) - uvd_to_xyz(gt[keep], intr), axis=-1).mean()
    preds = SplitPredictions(pred, None, np.zeros((20, 6)), reader.spec, list(reader.names))
    result, _, mask = score_split(preds, reader)
    assert result["mean_error_mm"] == pytest.approx(by_hand, rel=1e-9)
    assert result["empty_frames"] == len(empty)
    assert not mask[sorted(empty)].any()


@pytest.mark.parametrize("flags", [["--empty-frames", "1"], ["--empty-frames", "-0.1"],
                                   ["--empty-frames", "0.2", "--motion"]])
def test_bad_empty_fractions_are_one_line_exit_2(tmp_path, flags) -> None:
    proc = subprocess.run([sys.executable, "-m", "a2j", "synth", "--dataset", "nyu", "--frames", "2",
                           "--out", str(tmp_path / "o"), *flags], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert "--empty-frames" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_data_check_names_the_empty_frames_file(tmp_path, capsys) -> None:
    from a2j.cli import main

    root = tmp_path / "nyu"
    write_dataset("nyu", root, 10, split="test", progress=False, empty_fraction=0.4)
    count = int((~open_dataset("nyu", root, split="test").present).sum())
    assert count
    assert main(["data", "check", "--dataset", "nyu", "--split", "test", "--data-root", str(root)]) == 0
    out = capsys.readouterr().out
    assert f"{count} frames without a hand or person" in out and "a2j_empty_test.txt" in out
