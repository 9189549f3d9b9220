"""Prediction / ground-truth files: round trips, real layouts, and errors that name the line."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest
import scipy.io as sio

from a2j.evaluation import predictions as P


def _uvd(n=4, k=14, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(100, 500, (n, k, 2)), rng.uniform(400, 900, (n, k, 1))], axis=-1)


def test_uvd_txt_round_trip_and_community_layout(tmp_path):
    uvd = _uvd()
    path = tmp_path / "pred.txt"
    P.write_uvd_txt(path, uvd)
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and all(len(line.split()) == 42 for line in lines)  # one line per frame, K x 3
    kp = P.read_uvd_txt(path, num_joints=14)
    np.testing.assert_allclose(kp.values, uvd, atol=5e-7)
    assert kp.coords == "uvd" and kp.where(2) == f"{path}: line 3"
    assert [p.name for p in tmp_path.iterdir()] == ["pred.txt"]  # no temporary file left behind
    assert os.stat(path).st_mode & 0o044  # readable by others, as a normal file


def _set_token(lines: list[str], line: int, index: int, value: str) -> None:
    tokens = lines[line].split()
    tokens[index] = value
    lines[line] = " ".join(tokens)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda L: L.__setitem__(2, L[2] + " 1.0"), r"line 3 has 43 numbers but line 1 has 42"),
        (lambda L: _set_token(L, 1, 4, "abc"), r"line 2, value 5: 'abc' is not a number"),
        (lambda L: _set_token(L, 3, 0, "nan"), r"line 4, value 1: 'nan' is not a finite"),
        (lambda L: _set_token(L, 0, 7, "1,5"), r"line 1, value 8: '1,5' is not a number"),
        (lambda L: L.insert(2, ""), r"line 3 is empty"),
        (lambda L: L.__setitem__(3, " ".join(L[3].split()[:40])), r"line 4 has 40 numbers"),
    ],
)
def test_uvd_txt_bad_lines_are_named(tmp_path, mutate, match):
    path = tmp_path / "bad.txt"
    P.write_uvd_txt(path, _uvd())
    lines = path.read_text().splitlines()
    mutate(lines)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=match) as info:
        P.read_uvd_txt(path, num_joints=14)
    assert str(path) in str(info.value)


def test_uvd_txt_wrong_joint_count_and_missing_or_empty_file(tmp_path):
    path = tmp_path / "k16.txt"
    P.write_uvd_txt(path, _uvd(k=16))
    with pytest.raises(ValueError, match=r"line 1 has 48 numbers; expected 14 joints x 3 = 42"):
        P.read_uvd_txt(path, num_joints=14)
    (tmp_path / "empty.txt").write_text("\n\n")
    with pytest.raises(ValueError, match="empty"):
        P.read_uvd_txt(tmp_path / "empty.txt")
    with pytest.raises(FileNotFoundError, match="nope.txt"):
        P.read_uvd_txt(tmp_path / "nope.txt")


def test_hands2017_submission_lines(tmp_path):
    xyz = _uvd(n=3, k=21) - 300
    path = tmp_path / "submission.txt"
    P.write_hands2017(path, xyz)
    first = path.read_text().splitlines()[0]
    name, numbers = first.split("\t")
    assert name == "frame/images/image_D00000001.png" and len(numbers.split()) == 63
    kp = P.read_keypoints(path, num_joints=21)  # recognised by its first token
    assert kp.coords == "xyz" and kp.frames[2] == "frame/images/image_D00000003.png"
    np.testing.assert_allclose(kp.values, xyz, atol=5e-5)


def test_result_uvd_mat_round_trip(tmp_path):
    uvd = _uvd(n=5, k=15)
    path = tmp_path / "result.mat"
    P.write_result_uvd_mat(path, uvd)
    assert sio.loadmat(path)["resultUVD"].shape == (5, 15, 3)  # the authors' layout
    kp = P.read_keypoints(path)
    assert kp.coords == "uvd"
    np.testing.assert_array_equal(kp.values, uvd)


def test_mat_errors_name_the_variable(tmp_path):
    sio.savemat(tmp_path / "other.mat", {"poses": np.zeros((2, 15, 3))})
    with pytest.raises(ValueError, match=r"no known keypoint variable.*found: poses"):
        P.read_keypoints(tmp_path / "other.mat")
    bad = np.ones((3, 15, 3))
    bad[1, 4, 2] = np.nan
    sio.savemat(tmp_path / "nan.mat", {"resultUVD": bad})
    with pytest.raises(ValueError, match=r"nan.mat: variable 'resultUVD' frame 1 \(0-based\), joint 4, coordinate 2"):
        P.read_keypoints(tmp_path / "nan.mat")


def test_uint8_labels_become_float(tmp_path):
    # K2HPD's keypointsTest is uint8; a difference of uint8 values would wrap around.
    sio.savemat(tmp_path / "k.mat", {"keypointsTest": np.full((2, 19, 2), 200, dtype=np.uint8)})
    kp = P.read_keypoints(tmp_path / "k.mat")
    assert kp.values.dtype == np.float64 and kp.coords == "uv"
    assert (kp.values - 201).min() == -1


def test_a2j_npz_round_trip_with_metadata(tmp_path):
    uvd = _uvd(n=3, k=16)
    path = tmp_path / "pred.npz"
    P.write_a2j_predictions(path, uvd, dataset="icvl", frames=["a.png", "b.png", "c.png"], metadata={"model": "x"})
    kp = P.read_keypoints(path)
    np.testing.assert_array_equal(kp.values, uvd)
    assert kp.frames == ["a.png", "b.png", "c.png"]
    meta = kp.metadata
    assert meta["dataset"] == "icvl" and meta["joint_names"][0] == "palm" and meta["units"]["d"] == "mm"
    assert meta["model"] == "x" and meta["format"] == P.A2J_FORMAT
    with pytest.raises(ValueError, match="refusing to write"):
        P.write_a2j_predictions(tmp_path / "x.npz", uvd, dataset="nyu")  # 16 joints are not NYU's 14
    np.savez(tmp_path / "foreign.npz", uvd=uvd, metadata=np.asarray(json.dumps({"format": "other"})))
    with pytest.raises(ValueError, match="'format' is 'other'"):
        P.read_keypoints(tmp_path / "foreign.npz")


def test_itop_labels_h5_keeps_valid_frames(tmp_path):
    # ITOP_<view>_test_labels.h5 layout (datasets.md)
    n = 6
    valid = np.array([1, 0, 1, 1, 0, 1], dtype=np.uint8)
    xyz = np.random.default_rng(1).normal(0, 0.5, (n, 15, 3)).astype(np.float32)
    xyz[..., 2] += 3.0
    path = tmp_path / "ITOP_side_test_labels.h5"
    with h5py.File(path, "w") as h5:
        h5["id"] = np.array([f"{i:02d}_{i:05d}".encode() for i in range(n)])
        h5["is_valid"] = valid
        h5["visible_joints"] = np.ones((n, 15), dtype=np.int16)
        h5["image_coordinates"] = np.zeros((n, 15, 2), dtype=np.int16)
        h5["real_world_coordinates"] = xyz
    kp = P.read_keypoints(path)
    assert kp.coords == "xyz" and len(kp) == 4 and kp.valid.tolist() == [True, False, True, True, False, True]
    np.testing.assert_array_equal(kp.values, xyz[valid.astype(bool)].astype(np.float64))
    assert kp.frames == ["00_00000", "02_00002", "03_00003", "05_00005"]


def test_a2j_npz_for_a_custom_dataset_spec(tmp_path):
    # Custom datasets (meta.json) are DatasetSpec objects outside DATASETS: write and evaluate by spec.
    from dataclasses import replace

    from a2j.data.specs import get_spec
    from a2j.evaluation import evaluate_files

    spec = replace(get_spec("icvl"), name="my-hands", joint_names=tuple(f"j{i}" for i in range(16)))
    uvd = _uvd(n=3, k=16) * [0.5, 0.4, 1.0]  # inside a 320x240 frame
    path = tmp_path / "custom.npz"
    P.write_a2j_predictions(path, uvd, dataset=spec)
    meta = P.read_keypoints(path).metadata
    assert meta["dataset"] == "my-hands" and meta["joint_names"][3] == "j3"
    assert evaluate_files(spec, path, path)["mean_error_mm"] == 0.0
    with pytest.raises(ValueError, match="unknown dataset 'my-hands'"):
        P.write_a2j_predictions(path, uvd, dataset="my-hands")  # a name alone cannot be looked up
