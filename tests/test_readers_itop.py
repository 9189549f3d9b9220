"""ITOP reader against hand-written HDF5 files in ITOP's layout (two files per view and split)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import scipy.io

from a2j.data.readers import open_dataset

W, H, K, N = 320, 240, 15, 4
VALID = np.array([1, 0, 1, 1], np.uint8)


def _write(root, view: str, split: str, rng: np.random.Generator) -> np.ndarray:
    ids = np.array([f"{i // 2:02d}_{i:05d}".encode() for i in range(N)])
    z = rng.uniform(2.0, 4.0, (N, K))
    u, v = rng.uniform(40, 280, (N, K)), rng.uniform(30, 210, (N, K))
    # ITOP's projection, as its README states it: X = (u - 160) Z 0.0035, Y = (120 - v) Z 0.0035
    xyz = np.stack([(u - 160) * z * 0.0035, (120 - v) * z * 0.0035, z], -1).astype(np.float32)
    depth = np.zeros((N, H, W), np.float16)
    for i in range(N):
        depth[i, 100:120, 50:70] = 2.5 + 0.25 * i  # exact in float16
    with h5py.File(root / f"ITOP_{view}_{split}_depth_map.h5", "w") as f:
        f["data"] = depth
        f["id"] = ids
    with h5py.File(root / f"ITOP_{view}_{split}_labels.h5", "w") as f:
        f["id"] = ids
        f["is_valid"] = VALID
        f["visible_joints"] = np.ones((N, K), np.int16)
        f["image_coordinates"] = np.round(np.stack([u, v], -1)).astype(np.int16)
        f["real_world_coordinates"] = xyz
        f["segmentation"] = np.zeros((N, H, W), np.int8)
    return xyz


@pytest.fixture()
def itop_root(tmp_path):
    xyz = _write(tmp_path, "side", "test", np.random.default_rng(4))
    return tmp_path, xyz


def test_only_valid_frames_and_depth(itop_root):
    root, _ = itop_root
    reader = open_dataset("itop-side", root, "test")
    assert len(reader) == 3
    assert reader.names == ["00_00000", "01_00002", "01_00003"]
    depth = reader[1].load_depth()
    assert depth.shape == (H, W) and depth.dtype == np.float32
    assert depth[110, 60] == 3.0 and depth[0, 0] == 0
    assert reader[1].extra["row"] == 2


def test_joints_project_with_itop_formula(itop_root):
    root, xyz = itop_root
    s = open_dataset("itop_side", root, "test")[2]
    X, Y, Z = xyz[3].astype(np.float64).T
    np.testing.assert_allclose(s.joints_uvd, np.stack([X / (Z * 0.0035) + 160, 120 - Y / (Z * 0.0035), Z], -1),
                               rtol=1e-12)
    np.testing.assert_array_equal(s.joints_xyz, xyz[3])
    # Box from labels: joints' extent +/- 15 px.
    uv = s.joints_uvd[:, :2]
    np.testing.assert_allclose(s.box, np.clip([*(uv.min(0) - 15), *(uv.max(0) + 15)], 0, [W, H, W, H]))


def test_box_file_for_all_or_valid_frames(itop_root):
    root, _ = itop_root
    boxes = np.arange(N * 4, dtype=float).reshape(N, 4) + [0, 0, 100, 100]
    scipy.io.savemat(root / "itop_side_bndbox_test.mat", {"FRbndbox_test": boxes})
    reader = open_dataset("itop-side", root, "test")  # found in the root, covers all 4 rows
    np.testing.assert_array_equal(reader.boxes, boxes[[0, 2, 3]])
    scipy.io.savemat(root / "valid.mat", {"FRbndbox_test": boxes[[0, 2, 3]]})
    np.testing.assert_array_equal(open_dataset("itop-side", root, "test", boxes=root / "valid.mat").boxes,
                                  boxes[[0, 2, 3]])


def test_mismatched_ids_and_missing_field(itop_root):
    root, _ = itop_root
    with h5py.File(root / "ITOP_side_test_depth_map.h5", "a") as f:
        del f["id"]
        f["id"] = np.array([b"x"] * N)
    with pytest.raises(ValueError, match=r"ITOP_side_test_labels\.h5: field 'id' does not match"):
        open_dataset("itop-side", root, "test")
    with h5py.File(root / "ITOP_side_test_labels.h5", "a") as f:
        del f["is_valid"]
    with pytest.raises(ValueError, match=r"ITOP_side_test_labels\.h5: field 'is_valid' missing"):
        open_dataset("itop-side", root, "test")


def test_top_view_files(tmp_path):
    _write(tmp_path, "top", "train", np.random.default_rng(5))
    reader = open_dataset("itop-top", tmp_path, "train")
    assert reader.spec.name == "itop-top" and len(reader) == 3
    with pytest.raises(FileNotFoundError, match=r"ITOP_side_train_depth_map\.h5: file not found"):
        open_dataset("itop-side", tmp_path, "train")


def test_unreadable_files_are_named(itop_root, tmp_path):
    root, _ = itop_root
    depth_file = root / "ITOP_side_test_depth_map.h5"
    # A damaged compressed chunk shows only when that frame is read: the error names file, field and row.
    with h5py.File(depth_file, "w") as f:
        f.create_dataset("data", data=np.full((N, H, W), 2.5, np.float16), chunks=(1, H, W), compression="gzip")
        f["id"] = np.array([f"{i // 2:02d}_{i:05d}".encode() for i in range(N)])
    with h5py.File(depth_file, "r") as f:
        info = f["data"].id.get_chunk_info(2)  # row 2 = valid frame 1
    raw = bytearray(depth_file.read_bytes())
    raw[info.byte_offset + 8: info.byte_offset + 40] = b"\xff" * 32
    depth_file.write_bytes(bytes(raw))
    reader = open_dataset("itop-side", root, "test")
    assert reader.load_depth(0)[0, 0] == 2.5
    with pytest.raises(ValueError, match=r"ITOP_side_test_depth_map\.h5: field 'data' row 2 \(01_00002\) is not"):
        reader.load_depth(1)
    # A truncated depth file is named as such (not the labels file next to it).
    depth_file.write_bytes(bytes(raw[:1000]))
    del reader  # HDF5 would reuse the open handle of the same path
    with pytest.raises(ValueError, match=r"ITOP_side_test_depth_map\.h5: not a readable HDF5 file"):
        open_dataset("itop-side", root, "test")
