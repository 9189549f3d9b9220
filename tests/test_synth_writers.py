"""Each synthetic writer's files: checked directly (cv2 / scipy / h5py) and read back by
``a2j.data.readers.open_dataset``; the labels read back equal the labels generated."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import scipy.io

from a2j.camera import xyz_to_uvd
from a2j.cli import main
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec
from a2j.data.synth import preset, synth_frame, write_dataset
from a2j.data.synth.joints import JOINT_SETS
from a2j.data.synth.writers.msra import msra_folders, msra_hints

N = 3
SEED = 21
LAYOUTS = ("nyu", "icvl", "msra", "hands2017", "itop-side", "itop-top", "k2hpd", "custom")


@pytest.fixture(scope="module")
def roots(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("synth")
    out = {}
    for name in LAYOUTS:
        write_dataset(name, base / name, N, seed=SEED, progress=False)
        out[name] = base / name
    write_dataset("custom", base / "custom-body", N, seed=SEED, kind="body", progress=False)
    out["custom-body"] = base / "custom-body"
    return out


def _frames(name: str, split: str, n: int = N):
    p = preset(name)
    return [synth_frame(p, SEED, split, i) for i in range(n)]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_byte_identical_files(roots, tmp_path):
    for name in LAYOUTS:
        write_dataset(name, tmp_path / name, N, seed=SEED, progress=False)
        assert _files(tmp_path / name) == _files(roots[name]), name
    # Frame i does not depend on how many frames are written.
    write_dataset("nyu", tmp_path / "nyu2", 2, seed=SEED, split="train", progress=False)
    png = "train/depth_1_0000002.png"
    assert (tmp_path / "nyu2" / png).read_bytes() == (roots["nyu"] / png).read_bytes()


def test_worker_processes_write_the_same_bytes_as_one(tmp_path):
    # 20 frames: enough for the process pool to be used (it is skipped below 16); the serial
    # output is the truth, the pool must reproduce it byte for byte and in order
    write_dataset("nyu", tmp_path / "one", 20, seed=SEED, split="train", progress=False, workers=1)
    write_dataset("nyu", tmp_path / "two", 20, seed=SEED, split="train", progress=False, workers=2)
    one, two = _files(tmp_path / "one"), _files(tmp_path / "two")
    assert len(one) == 20 + 3  # 20 PNGs, joint_data.mat, the centre file and the marker
    assert one == two


def test_a_writer_stopping_early_shuts_the_workers_down():
    from a2j.data.synth.writers.common import Rendering, frames

    it = frames(preset("nyu"), SEED, "train", 40, "nyu", Rendering(progress=False, workers=2))
    first = [next(it) for _ in range(3)]
    assert [i for i, _ in first] == [0, 1, 2]
    np.testing.assert_array_equal(first[2][1].depth, synth_frame(preset("nyu"), SEED, "train", 2).depth)
    it.close()  # as when a writer raises: the pool is shut down, nothing hangs


def test_every_layout_passes_data_check(roots):
    """What a new user runs first: `a2j synth` then `a2j data check` finds nothing wrong."""
    from a2j.data.check import check_dataset

    for name, root in roots.items():
        dataset = "custom" if name.startswith("custom") else name
        splits, options = (("all",), {}) if name == "msra" else (("train", "test"), {})
        for split in splits:
            report = check_dataset(dataset, root, split, progress=False, **options)
            assert report.ok, (name, split, [str(p) for p in report.problems])
            assert report.checked == report.frames > 0


def test_nyu_files_and_round_trip(roots):
    root, spec = roots["nyu"], get_spec("nyu")
    for split in ("train", "test"):
        frames = _frames("nyu", split)
        img = cv2.imread(str(root / split / "depth_1_0000001.png"), cv2.IMREAD_UNCHANGED)
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
        depth = (img[:, :, 1].astype(np.int32) << 8) | img[:, :, 0]   # OpenCV BGR: green high, blue low byte
        np.testing.assert_array_equal(depth, np.round(frames[0].depth))
        assert (img[:, :, 2] == 0).all()
        mat = scipy.io.loadmat(root / split / "joint_data.mat")
        assert mat["joint_uvd"].shape == mat["joint_xyz"].shape == (3, N, 36, 3)
        np.testing.assert_array_equal(mat["joint_xyz"][1], mat["joint_xyz"][0])
        assert [str(x[0]) for x in mat["joint_names"].ravel()] == list(spec.all_joint_names)
        centre = scipy.io.loadmat(root / f"nyu_center_{split}.mat")["centre_pixel"]
        assert centre.shape == (N, 1, 3)

        reader = open_dataset("nyu", root, split)
        assert len(reader) == N and reader.prior_source.endswith(f"nyu_center_{split}.mat")
        np.testing.assert_allclose(reader.joints_xyz, np.stack([f.joints_xyz for f in frames]), atol=1e-9)
        np.testing.assert_allclose(reader.joints_uvd, np.stack([f.joints_uvd for f in frames]), atol=1e-9)
        np.testing.assert_allclose(reader.centers, np.stack([f.center for f in frames]), atol=1e-9)
        np.testing.assert_array_equal(reader[2].load_depth(), np.round(frames[2].depth))
        full = open_dataset("nyu", root, split, joints="all")
        np.testing.assert_allclose(full.joints_xyz[1], JOINT_SETS["nyu36"].apply(frames[1].points_xyz), atol=1e-9)


def test_icvl_files_and_round_trip(roots):
    root = roots["icvl"]
    assert (root / "Training" / "labels.txt").read_text().startswith("201403121135/image_0000.png ")
    test_lines = [(root / "Testing" / f"test_seq_{k}.txt").read_text().splitlines() for k in (1, 2)]
    assert [len(x) for x in test_lines] == [2, 1] and test_lines[1][0].startswith("test_seq_2/image_0000.png ")
    for split in ("train", "test"):
        frames = _frames("icvl", split)
        reader = open_dataset("icvl", root, split)
        assert len(reader) == N and not reader.skipped
        np.testing.assert_allclose(reader.joints_uvd, np.stack([f.joints_uvd for f in frames]), atol=6e-5)
        depth = reader[1].load_depth()
        assert depth.shape == (240, 320)
        np.testing.assert_array_equal(depth, np.round(frames[1].depth))


def test_msra_files_and_round_trip(roots):
    root, spec = roots["msra"], get_spec("msra")
    total = 2 * N  # MSRA has no split: both counts go into one set
    raw = (root / "P0" / "1" / "000000_depth.bin").read_bytes()
    w, h, left, top, right, bottom = np.frombuffer(raw, "<i4", count=6)
    assert (w, h) == (320, 240) and len(raw) == 24 + 4 * (right - left) * (bottom - top)
    assert (root / "P0" / "1" / "joint.txt").read_text().splitlines()[0] == "1"
    assert sorted(p.name for p in root.iterdir() if p.is_dir()) == [f"P{i}" for i in range(9)]

    p = preset("msra")
    folders = msra_folders(total)
    reader = open_dataset("msra", root, "all")
    assert len(reader) == total and reader.z_negated   # stored z is negated, as in the release
    # The frames as the writer made them: folder order, with each gesture's open-finger hint.
    hints = msra_hints(folders)
    by_name = {f"{s}/{g}/{idx:06d}_depth.bin": synth_frame(p, SEED, "train", i, **hints[i])
               for i, (s, g, idx) in enumerate(folders)}
    got = np.stack([by_name[s.name].joints_xyz for s in reader])
    np.testing.assert_allclose(reader.joints_xyz, got, atol=6e-5)
    np.testing.assert_allclose(reader.joints_uvd, xyz_to_uvd(reader.joints_xyz, spec.intrinsics))
    np.testing.assert_array_equal(reader[0].load_depth(), by_name[reader[0].name].depth)
    fold = open_dataset("msra", root, "test", test_subject=3)
    assert [s.name.split("/")[0] for s in fold] == ["P3"]


def test_hands2017_files_and_round_trip(roots):
    root = roots["hands2017"]
    frames = _frames("hands2017", "train")
    line = (root / "training" / "Training_Annotation.txt").read_text().splitlines()[0]
    assert line.startswith("image_D00000001.png ") and len(line.split()) == 1 + 63
    reader = open_dataset("hands2017", root, "train")
    np.testing.assert_allclose(reader.joints_xyz, np.stack([f.joints_xyz for f in frames]), atol=6e-5)
    test = open_dataset("hands2017", root, "test")  # labels from a2j's extra frame/Test_Annotation.txt
    test_frames = _frames("hands2017", "test")
    assert test.names[0] == "frame/images/image_D00000001.png"
    np.testing.assert_allclose(test.joints_xyz, np.stack([f.joints_xyz for f in test_frames]), atol=6e-5)
    np.testing.assert_allclose(test.centers, np.stack([f.center for f in test_frames]))
    assert test[0].load_depth().dtype == np.float32


@pytest.mark.parametrize("name", ["itop-side", "itop-top"])
def test_itop_files_and_round_trip(roots, name):
    root, view = roots[name], name.split("-")[1]
    for split in ("train", "test"):
        frames = _frames(name, split)
        with h5py.File(root / f"ITOP_{view}_{split}_labels.h5", "r") as f:
            assert set(f) == {"id", "is_valid", "visible_joints", "image_coordinates", "real_world_coordinates",
                              "segmentation"}
            assert f["real_world_coordinates"].dtype == np.float16 and f["segmentation"].shape == (N, 240, 320)
            assert list(f["is_valid"][:]) == [1, 0, 1]
            assert set(np.unique(f["segmentation"][0])) <= set(range(-1, 15))
        with h5py.File(root / f"ITOP_{view}_{split}_depth_map.h5", "r") as f:
            assert f["data"].dtype == np.float16 and f["data"].shape == (N, 240, 320)
        reader = open_dataset(name, root, split)
        valid = [f for f in frames if f.valid]
        assert reader.names == ["00_00000", "00_00002"]
        np.testing.assert_array_equal(reader.joints_xyz, np.stack([f.joints_xyz.astype(np.float16) for f in valid]))
        np.testing.assert_array_equal(reader[1].load_depth(), valid[1].depth.astype(np.float16).astype(np.float32))
        np.testing.assert_array_equal(reader[0].extra["visible_joints"], valid[0].visible)
    boxes = scipy.io.loadmat(root / f"itop_{view}_bndbox_test.mat")["FRbndbox_test"]
    np.testing.assert_array_equal(boxes, np.stack([f.box for f in _frames(name, "test") if f.valid]))
    assert open_dataset(name, root, "test").prior_source.endswith("bndbox_test.mat")


def test_k2hpd_files_and_round_trip(roots):
    root = roots["k2hpd"]
    for split, key, dtype, box_key, box_dtype in (("train", "keypointsTrain", np.int16, "bndbox", np.uint16),
                                                  ("test", "keypointsTest", np.uint8, "FRbndbox_test", np.float64)):
        frames = _frames("k2hpd", split)
        kp = scipy.io.loadmat(root / f"k2hpd_keypoints_{split}.mat")[key]
        assert kp.shape == (N, 19, 2) and kp.dtype == dtype
        box = scipy.io.loadmat(root / f"k2hpd_bndbox_{split}.mat")[box_key]
        assert box.shape == (N, 4) and box.dtype == box_dtype
        reader = open_dataset("k2hpd", root, split)
        np.testing.assert_array_equal(reader.joints_uvd, np.stack([np.round(f.joints_uvd) for f in frames]))
        img = cv2.imread(str(reader.path(0)), cv2.IMREAD_UNCHANGED)
        assert img.shape == (212, 256, 3) and len(reader.names[0]) == 12
        assert (img[:, :, 0] == img[:, :, 2]).all()
        np.testing.assert_array_equal(reader[0].load_depth(), frames[0].depth)
    train_box = scipy.io.loadmat(root / "k2hpd_bndbox_train.mat")["bndbox"][0].astype(float)
    uv = np.round(_frames("k2hpd", "train", 1)[0].joints_uvd)
    np.testing.assert_array_equal(train_box, np.maximum([*(uv.min(0) - 15), *(uv.max(0) + 15)], 0))


@pytest.mark.parametrize("kind", ["hand", "body"])
def test_custom_files_and_round_trip(roots, kind):
    root = roots["custom" if kind == "hand" else "custom-body"]
    meta = json.loads((root / "meta.json").read_text())
    assert meta["kind"] == kind and meta["depth_unit"] == "mm" and len(meta["intrinsics"]) == 4
    frames = [synth_frame(preset(f"custom-{kind}"), SEED, "test", i) for i in range(N)]
    reader = open_dataset("custom", root, "test")
    assert reader.spec.num_joints == (21 if kind == "hand" else 15)
    np.testing.assert_allclose(reader.joints_uvd, np.stack([f.joints_uvd for f in frames]), atol=6e-5)
    prior = reader.centers if kind == "hand" else reader.boxes
    np.testing.assert_allclose(prior, np.stack([f.center if kind == "hand" else f.box for f in frames]), atol=6e-5)
    np.testing.assert_array_equal(reader[0].load_depth(), np.round(frames[0].depth))


def test_cli_writes_and_reports(tmp_path, capsys):
    assert main(["synth", "--dataset", "itop-top", "--frames", "2", "--split", "test", "--seed", "1",
                 "--quiet", str(tmp_path / "itop")]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("wrote 2 synthetic itop-top frames (test 2)") and "frames/s" in line
    assert (tmp_path / "itop" / "ITOP_top_test_labels.h5").is_file()
    assert main(["synth", "--dataset", "nyu", "--frames", "0", str(tmp_path / "x")]) == 2
    assert "frame counts must be >= 1" in capsys.readouterr().err


def test_rerun_replaces_its_own_files_and_refuses_foreign_folders(tmp_path):
    root = tmp_path / "h17"
    write_dataset("hands2017", root, 4, seed=1, progress=False)
    write_dataset("hands2017", root, 2, seed=1, progress=False)   # fewer frames: no stale ones left
    assert len(open_dataset("hands2017", root, "test")) == 2
    assert sorted(p.name for p in (root / "frame" / "images").iterdir()) == ["image_D00000001.png",
                                                                              "image_D00000002.png"]
    foreign = tmp_path / "real"
    foreign.mkdir()
    (foreign / "joint_data.mat").write_bytes(b"user data")
    with pytest.raises(ValueError, match="not empty and was not written by a2j synth"):
        write_dataset("nyu", foreign, 1, progress=False)
    assert (foreign / "joint_data.mat").read_bytes() == b"user data"


def _interrupted_icvl(tmp_path, monkeypatch):
    """An ICVL train split whose a2j synth was interrupted (Ctrl-C) at its third frame; its folder."""
    import a2j.data.synth.writers.common as common

    root = tmp_path / "icvl"
    real = common.synth_frame

    def failing(p, seed, split, index, **hints):
        if index == 2:
            raise KeyboardInterrupt
        return real(p, seed, split, index, **hints)

    monkeypatch.setattr(common, "synth_frame", failing)
    with pytest.raises(KeyboardInterrupt):
        write_dataset("icvl", root, 4, split="train", progress=False)
    monkeypatch.setattr(common, "synth_frame", real)
    return root


def test_an_interrupted_run_is_cleaned_up_by_the_next(tmp_path, monkeypatch):
    root = _interrupted_icvl(tmp_path, monkeypatch)
    assert len(list((root / "Training" / "Depth").rglob("*.png"))) == 2   # partial output
    write_dataset("icvl", root, 1, split="train", progress=False)
    assert len(list((root / "Training" / "Depth").rglob("*.png"))) == 1
    assert len(open_dataset("icvl", root, "train")) == 1


def test_a_rerun_after_an_interrupt_keeps_the_files_a_user_added(tmp_path, monkeypatch):
    """Only what the interrupted run wrote (its journal) is removed: a note and a predict output saved in
    the folder since stay, byte for byte."""
    root = _interrupted_icvl(tmp_path, monkeypatch)
    (root / "NOTES.txt").write_text("mine\n")
    (root / "Training" / "Depth" / "predicted").mkdir(parents=True)
    (root / "Training" / "Depth" / "predicted" / "f.json").write_text("{}\n")
    write_dataset("icvl", root, 1, split="train", progress=False)
    assert (root / "NOTES.txt").read_text() == "mine\n"
    assert (root / "Training" / "Depth" / "predicted" / "f.json").read_text() == "{}\n"
    assert len(open_dataset("icvl", root, "train")) == 1
    marker = json.loads((root / "a2j-synth.json").read_text())
    assert "NOTES.txt" not in marker["files"] and not (root / ".a2j-synth.written").exists()
    # and a complete run's own record is only its files: the next run removes those, not the user's
    write_dataset("icvl", root, 2, split="train", progress=False)
    assert (root / "NOTES.txt").read_text() == "mine\n" and len(open_dataset("icvl", root, "train")) == 2
