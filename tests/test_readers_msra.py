"""MSRA reader against hand-written P<s>/<gesture> folders: joint.txt and .bin box-depth files."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.data.readers import open_dataset

W, H, K, F = 320, 240, 21, 241.42


def _write_bin(path, box: tuple[int, int, int, int], values: np.ndarray) -> None:
    left, top, right, bottom = box
    header = np.array([W, H, left, top, right, bottom], "<i4").tobytes()
    path.write_bytes(header + values.astype("<f4").tobytes())


def _write_gesture(folder, xyz: np.ndarray, seed: int) -> None:
    """xyz (N, K, 3) camera mm with z > 0; written with z negated, as the dataset stores it."""
    folder.mkdir(parents=True)
    stored = xyz * np.array([1, 1, -1])
    text = f"{len(xyz)}\n" + "".join(" ".join(f"{v:.6f}" for v in row.reshape(-1)) + "\n" for row in stored)
    (folder / "joint.txt").write_text(text)
    rng = np.random.default_rng(seed)
    for i in range(len(xyz)):
        box = (100 + i, 60, 150 + i, 130)  # 50 wide, 70 high
        _write_bin(folder / f"{i:06d}_depth.bin", box, rng.uniform(300, 500, (70, 50)).astype(np.float32))


@pytest.fixture()
def msra_root(tmp_path):
    rng = np.random.default_rng(2)
    xyz = {s: np.round(rng.uniform([-80, -80, 300], [80, 80, 500], (2, K, 3)), 4) for s in ("P0", "P1")}
    _write_gesture(tmp_path / "P0" / "1", xyz["P0"], 10)
    _write_gesture(tmp_path / "P1" / "1", xyz["P1"][:1], 11)
    _write_gesture(tmp_path / "P1" / "TIP", xyz["P1"][1:], 12)
    return tmp_path, xyz


def test_bin_box_lands_in_the_full_frame(msra_root):
    root, _ = msra_root
    reader = open_dataset("msra", root, "test", test_subject=0)
    depth = reader[1].load_depth()
    assert depth.shape == (H, W)
    stored = np.frombuffer((root / "P0" / "1" / "000001_depth.bin").read_bytes()[24:], "<f4").reshape(70, 50)
    np.testing.assert_array_equal(depth[60:130, 101:151], stored)
    assert depth[:60].max() == 0 and depth[:, :101].max() == 0 and depth[:, 151:].max() == 0


def test_folds_and_joint_projection(msra_root):
    root, xyz = msra_root
    test = open_dataset("msra", root, "test", test_subject=0)
    # Only two subjects written: say so (a missing subject folder is an error otherwise).
    train = open_dataset("msra", root, "train", test_subject=0, subjects=("P0", "P1"))
    assert test.names == ["P0/1/000000_depth.bin", "P0/1/000001_depth.bin"]
    assert train.names == ["P1/1/000000_depth.bin", "P1/TIP/000000_depth.bin"]
    assert test.z_negated
    np.testing.assert_allclose(train[1].joints_xyz, xyz["P1"][1])
    x, y, z = xyz["P1"][1].T
    # y up (fy < 0 in the spec): v = cy - f y / z
    np.testing.assert_allclose(train[1].joints_uvd, np.stack([x * F / z + 160, 120 - y * F / z, z], -1))
    assert len(open_dataset("msra", root, "all", subjects=("P0", "P1"))) == 4
    with pytest.raises(FileNotFoundError, match=r"P2: subject folder not found"):
        open_dataset("msra", root, "train", test_subject=0)


def test_fold_needs_test_subject(msra_root):
    root, _ = msra_root
    with pytest.raises(ValueError, match=r"needs the option test_subject=0..8 .* --option test_subject=N.*split 'all'"):
        open_dataset("msra", root, "test")


def test_truncated_bin_names_file_and_field(msra_root):
    root, _ = msra_root
    path = root / "P0" / "1" / "000000_depth.bin"
    path.write_bytes(path.read_bytes()[:-8])
    with pytest.raises(ValueError, match=r"000000_depth\.bin: field 'depth' has 3498 values, expected 50x70 = 3500"):
        open_dataset("msra", root, "test", test_subject=0)[0].load_depth()


def test_frame_count_mismatch(msra_root):
    root, _ = msra_root
    path = root / "P1" / "TIP" / "joint.txt"
    path.write_text("2\n" + path.read_text().split("\n", 1)[1])
    with pytest.raises(ValueError, match=r"TIP/joint\.txt: line 1 says 2 frames, but 1 joint lines follow"):
        open_dataset("msra", root, "test", test_subject=1)


def test_bin_header_with_an_absurd_image_size_is_refused_before_allocating(tmp_path):
    from a2j.data.readers.msra import read_msra_bin

    # the fuzzer's case: a 1,593,835,522 x 4 image around a 1-pixel box would need 23.8 GiB
    path = tmp_path / "000000_depth.bin"
    path.write_bytes(np.array([1593835522, 4, 0, 0, 1, 1], "<i4").tobytes() + np.ones(1, "<f4").tobytes())
    with pytest.raises(ValueError, match=r"000000_depth\.bin: field 'header' gives a 1593835522x4 image"):
        read_msra_bin(path)
