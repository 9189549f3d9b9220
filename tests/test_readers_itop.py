"""ITOP reader against hand-written HDF5 files in ITOP's layout (two files per view and split)."""

from __future__ import annotations

import random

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


def _damage_object_header(path, name: str) -> None:
    """Set the version byte of dataset ``name``'s object header (version 1, as h5py writes by default) to 7."""
    with h5py.File(path, "r") as f:
        address = h5py.h5o.get_info(f[name].id).addr
    raw = bytearray(path.read_bytes())
    assert raw[address] == 1  # object header version 1
    raw[address] = 7
    path.write_bytes(bytes(raw))


@pytest.mark.parametrize("file, field", [("labels", "real_world_coordinates"), ("depth_map", "data")])
def test_damaged_object_header_is_named(itop_root, file, field):
    # h5py raises KeyError("Unable to synchronously open object (bad object header version number)"),
    # naming no file; every ITOP path of a2j must turn it into a ValueError naming the file.
    from a2j.data.frames import list_frames
    from a2j.evaluation.predictions import read_itop_labels_h5

    root, _ = itop_root
    path = root / f"ITOP_side_test_{file}.h5"
    _damage_object_header(path, field)
    name = path.name.replace(".", r"\.")
    with pytest.raises(ValueError, match=rf"{name}: not a readable HDF5 file \(KeyError: .*object header version"):
        open_dataset("itop-side", root, "test")
    with pytest.raises(ValueError, match=rf"{name}: not a readable"):
        read_itop_labels_h5(path) if file == "labels" else list_frames([path])


def test_damaged_names_and_kinds_of_fields(itop_root):
    from a2j.evaluation.predictions import read_itop_labels_h5

    root, _ = itop_root
    labels = root / "ITOP_side_test_labels.h5"
    # A field whose name is not UTF-8 any more: h5py lists it as bytes, which sorted() could not mix
    # with the other names (TypeError before); the message shows it with a replacement character.
    raw = labels.read_bytes()
    assert raw.count(b"visible_joints") == 1
    labels.write_bytes(raw.replace(b"visible_joints", b"vis\xbdble_joints"))
    with pytest.raises(ValueError, match="field 'visible_joints' missing; found .*'vis\ufffdble_joints'"):
        open_dataset("itop-side", root, "test")
    # A field that opens as a named datatype instead of a dataset (indexing it was a TypeError).
    with h5py.File(labels, "w") as f:
        f["is_valid"] = np.dtype("u1")
        f["real_world_coordinates"] = np.zeros((N, K, 3), np.float32)
    with pytest.raises(ValueError, match=r"labels\.h5: field 'is_valid' is an HDF5 Datatype, not a dataset"):
        read_itop_labels_h5(labels)
    with pytest.raises(ValueError, match=r"labels\.h5: field 'is_valid' is an HDF5 Datatype, not a dataset"):
        open_dataset("itop-side", root, "test")


def test_seeded_byte_flips_are_read_or_refused_by_name(itop_root, tmp_path):
    # A fixed corpus of 1-8 changed bytes in either file, the first 4 KiB (superblock, object headers,
    # heaps) favoured: each damaged copy reads, or fails with a ValueError naming the damaged file.
    # Seeded, so CI always runs the same bytes: libhdf5 is not built for hostile input, and a random
    # corpus could one day hit a crash no Python code can catch (none in ~2,000 fork-isolated trials).
    from a2j.data.frames import list_frames
    from a2j.evaluation.predictions import read_itop_labels_h5

    root, _ = itop_root
    files = {name: (root / name).read_bytes() for name in ("ITOP_side_test_labels.h5", "ITOP_side_test_depth_map.h5")}
    rng = random.Random(13)
    refused = 0
    for trial in range(120):
        name = rng.choice(sorted(files))
        raw = bytearray(files[name])
        for _ in range(rng.randint(1, 8)):
            raw[rng.randrange(4096) if rng.random() < 0.6 else rng.randrange(len(raw))] = rng.randrange(256)
        copy = tmp_path / f"t{trial}"  # a new path each time: HDF5 reuses an open handle of the same path
        copy.mkdir()
        for other, content in files.items():
            (copy / other).write_bytes(bytes(raw) if other == name else content)
        damaged = copy / name
        for way in ("reader", "labels" if "labels" in name else "frames"):
            try:
                if way == "reader":
                    reader = open_dataset("itop-side", copy, "test")
                    for i in range(len(reader)):
                        reader.load_depth(i)
                elif way == "labels":
                    read_itop_labels_h5(damaged)
                else:
                    for frame in list_frames([damaged]):
                        frame.load()
            except ValueError as err:
                assert str(err).startswith(str(damaged)), (trial, way, str(err))
                refused += 1
    assert refused >= 40  # the corpus reaches the error paths (59 of 240 reads refused when written)
