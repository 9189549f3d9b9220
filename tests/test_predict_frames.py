"""Frame readers of `a2j predict` on files written here in each format's real layout."""

from __future__ import annotations

import cv2
import h5py
import numpy as np
import pytest

from a2j.data.frames import list_frames, read_depth, read_msra_bin, read_png


def test_16bit_png_reads_raw_values(tmp_path):
    depth = np.array([[0, 1, 65535], [500, 1234, 40000]], dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), depth)
    np.testing.assert_array_equal(read_depth(tmp_path / "d.png"), depth.astype(np.float32))


def test_nyu_packed_png_value_1234(tmp_path):
    # NYU: depth = (green << 8) | blue; 1234 = 4 * 256 + 210. The red channel carries no depth.
    rgb = np.zeros((3, 4, 3), dtype=np.uint8)
    rgb[..., 0] = 7      # red
    rgb[..., 1] = 4      # green
    rgb[..., 2] = 210    # blue
    cv2.imwrite(str(tmp_path / "depth_1_0000001.png"), rgb[..., ::-1])  # OpenCV writes BGR
    depth = read_depth(tmp_path / "depth_1_0000001.png")
    assert depth.shape == (3, 4) and depth.dtype == np.float32
    assert np.all(depth == 1234.0)


def test_gray_8bit_png_three_equal_channels(tmp_path):
    gray = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
    cv2.imwrite(str(tmp_path / "k.png"), np.stack([gray] * 3, axis=-1))
    np.testing.assert_array_equal(read_png(tmp_path / "k.png"), gray.astype(np.float32))
    # the packed reading of the same file is forced by mode
    np.testing.assert_array_equal(read_png(tmp_path / "k.png", "packed"), gray.astype(np.float32) * 257)


def test_npy_single_and_stack(tmp_path):
    one = np.full((4, 5), 600.0, dtype=np.float32)
    stack = np.stack([one, one * 2, one * 3])
    np.save(tmp_path / "a.npy", one)
    np.save(tmp_path / "b.npy", stack)
    refs = list_frames([tmp_path])
    assert [r.name for r in refs] == ["a", "b_000000", "b_000001", "b_000002"]
    assert [float(r.load()[0, 0]) for r in refs] == [600.0, 600.0, 1200.0, 1800.0]


def test_itop_h5_expands_to_all_frames_with_ids(tmp_path):
    data = np.stack([np.full((240, 320), 1.5 + 0.25 * i) for i in range(3)]).astype(np.float16)
    path = tmp_path / "ITOP_side_test_depth_map.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=data)
        f.create_dataset("id", data=np.array([b"00_00001", b"00_00002", b"00_00003"]))
    refs = list_frames([path])
    assert [r.name for r in refs] == [f"ITOP_side_test_depth_map_00_0000{i}" for i in (1, 2, 3)]
    np.testing.assert_allclose([r.load()[10, 10] for r in refs], [1.5, 1.75, 2.0])


def test_itop_h5_without_data_names_the_file(tmp_path):
    path = tmp_path / "labels.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("image_coordinates", data=np.zeros((2, 15, 2)))
    with pytest.raises(ValueError, match=r"labels\.h5.*'data'"):
        list_frames([path])


def test_msra_bin_places_box_by_header(tmp_path):
    # Hand-built bytes: width 8, height 6, box left 2, top 1, right 5, bottom 4 (exclusive) = 3x3 values.
    header = np.array([8, 6, 2, 1, 5, 4], dtype="<i4").tobytes()
    values = np.arange(1, 10, dtype="<f4")
    path = tmp_path / "000000_depth.bin"
    path.write_bytes(header + values.tobytes())
    depth = read_msra_bin(path)
    expected = np.zeros((6, 8), dtype=np.float32)
    expected[1:4, 2:5] = values.reshape(3, 3)
    np.testing.assert_array_equal(depth, expected)
    np.testing.assert_array_equal(read_depth(path), expected)  # dispatch by suffix


def test_msra_bin_size_mismatch_is_reported(tmp_path):
    path = tmp_path / "bad.bin"
    path.write_bytes(np.array([8, 6, 2, 1, 5, 4], dtype="<i4").tobytes() + np.zeros(8, "<f4").tobytes())
    with pytest.raises(ValueError, match=r"bad\.bin: field 'depth' has 8 values, expected 3x3 = 9"):
        read_depth(path)
    path.write_bytes(np.array([8, 6, 5, 1, 2, 4], dtype="<i4").tobytes())
    with pytest.raises(ValueError, match=r"bad\.bin: field 'header' box \(left 5"):
        read_depth(path)


def test_unsupported_and_missing_inputs(tmp_path):
    (tmp_path / "x.jpg").write_bytes(b"")
    with pytest.raises(ValueError, match=r"x\.jpg: unsupported depth file type"):
        list_frames([tmp_path / "x.jpg"])
    with pytest.raises(FileNotFoundError, match="no such file or folder"):
        list_frames([tmp_path / "missing.png"])
    with pytest.raises(FileNotFoundError, match="holds no depth frames"):
        list_frames([tmp_path])


def test_8bit_gray_png_is_refused_for_metric_models(tmp_path):
    # 0-255 levels read as mm would pass the unit check (a "hand" at 100 mm) and give a garbage pose
    cv2.imwrite(str(tmp_path / "k2hpd.png"), np.full((4, 5), 120, np.uint8))
    for unit in ("mm", "m"):
        message = rf"k2hpd\.png: an 8-bit gray PNG holds 0-255 depth levels, not depth in {unit};"
        with pytest.raises(ValueError, match=message):
            read_depth(tmp_path / "k2hpd.png", unit=unit)
    assert read_depth(tmp_path / "k2hpd.png", unit="uint8")[0, 0] == 120.0  # K2HPD's own unit
    ref = list_frames([tmp_path])[0]
    assert ref.load()[0, 0] == 120.0  # no unit given: read as stored


def test_broken_npy_and_h5_files_name_the_file(tmp_path):
    np.save(tmp_path / "good.npy", np.ones((4, 5), np.float32))
    (tmp_path / "cut.npy").write_bytes((tmp_path / "good.npy").read_bytes()[:60])
    with pytest.raises(ValueError, match=r"cut\.npy: not a readable \.npy depth array"):
        list_frames([tmp_path / "cut.npy"])
    np.save(tmp_path / "objects.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match=r"objects\.npy: holds Python objects, not a numeric depth array"):
        read_depth(tmp_path / "objects.npy")
    with h5py.File(tmp_path / "full.h5", "w") as f:
        f.create_dataset("data", data=np.ones((2, 4, 5), np.float16))
    (tmp_path / "cut.h5").write_bytes((tmp_path / "full.h5").read_bytes()[:1000])
    with pytest.raises(ValueError, match=r"cut\.h5: not a readable HDF5 file"):
        list_frames([tmp_path / "cut.h5"])
    with pytest.raises(ValueError, match=r"cut\.h5: not a readable HDF5 file"):
        read_depth(tmp_path / "cut.h5", 0)


def test_frames_and_nyu_reader_decode_packed_png_alike(tmp_path):
    # one decoder for both: an RGB PNG read by `a2j predict` and by the NYU dataset reader agree
    from a2j.data.readers.nyu import unpack_nyu_depth

    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, size=(3, 4, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "depth_1_0000001.png"), bgr)
    expected = bgr[:, :, 1].astype(np.float32) * 256 + bgr[:, :, 0]  # green high byte, blue low byte
    np.testing.assert_array_equal(read_png(tmp_path / "depth_1_0000001.png", "packed"), expected)
    np.testing.assert_array_equal(unpack_nyu_depth(bgr, "x.png"), expected)
    with pytest.raises(ValueError, match=r"x\.png: expected an 8-bit RGB PNG"):
        unpack_nyu_depth(np.zeros((3, 4), np.uint16), "x.png")
