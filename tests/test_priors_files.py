"""Prior files: the published V2V/A2J centre and box files, plain text, .npy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from a2j.data.readers.prior_files import read_boxes, read_centers


@pytest.mark.parametrize(("path", "count", "first"), [
    ("nyu/nyu_center_test.mat", 8252, [217.14299152, 249.91393535, 761.99810791]),
    ("icvl/icvl_center_test.mat", 1596, [176.92963702, 113.59811773, 360.51443481]),
    ("itop_side/itop_side_center_test.mat", 4863, [164.6655002, 153.75408618, 2.92073679]),
])
def test_published_centre_files(reference_dir, path, count, first):
    centres = read_centers(reference_dir / path)
    assert centres.shape == (count, 3)
    np.testing.assert_allclose(centres[0], first, rtol=1e-9)
    raw = scipy.io.loadmat(reference_dir / path)["centre_pixel"]
    np.testing.assert_array_equal(centres, raw[:, 0, :])


@pytest.mark.parametrize(("path", "count"), [
    ("itop_side/itop_side_bndbox_test.mat", 4863),
    ("itop_top/itop_top_bndbox_test.mat", 4863),
    ("k2hpd/k2hpd_bndbox_test.mat", 39732),
    ("k2hpd/k2hpd_bndbox_train.mat", 55943),  # key 'bndbox', stored as uint16
])
def test_published_box_files(reference_dir, path, count):
    boxes = read_boxes(reference_dir / path)
    assert boxes.shape == (count, 4) and boxes.dtype == np.float64
    assert np.all(boxes[:, 2] > boxes[:, 0]) and np.all(boxes[:, 3] > boxes[:, 1])
    if path.startswith("itop_side"):
        np.testing.assert_allclose(boxes[0], [96.42177582, 53.26026154, 217.3291626, 240.0], rtol=1e-9)


def test_text_and_npy(tmp_path):
    (tmp_path / "c.txt").write_text("# u v d\n1 2 300\n4.5 5 600.25\n\n")
    np.testing.assert_array_equal(read_centers(tmp_path / "c.txt"), [[1, 2, 300], [4.5, 5, 600.25]])
    np.save(tmp_path / "b.npy", np.array([[1, 2, 3, 4.0]]))
    np.testing.assert_array_equal(read_boxes(tmp_path / "b.npy"), [[1, 2, 3, 4]])


def test_text_errors_name_the_line(tmp_path):
    (tmp_path / "b.txt").write_text("1 2 3 4\n1 2 3\n")
    with pytest.raises(ValueError, match=r"b\.txt, line 2: expected 4 numbers, got 3 fields"):
        read_boxes(tmp_path / "b.txt")
    (tmp_path / "c.txt").write_text("1 2 x\n")
    with pytest.raises(ValueError, match=r"c\.txt, line 1: not a number"):
        read_centers(tmp_path / "c.txt")


def test_mat_errors_name_the_field(tmp_path):
    scipy.io.savemat(tmp_path / "c.mat", {"centre_pixel": np.zeros((5, 1, 2))})
    with pytest.raises(ValueError, match=r"c\.mat: field 'centre_pixel' has shape \(5, 2\), expected \(N, 3\)"):
        read_centers(tmp_path / "c.mat")
    scipy.io.savemat(tmp_path / "d.mat", {"something": np.zeros((5, 4)), "other": np.zeros(3)})
    with pytest.raises(ValueError, match=r"d\.mat: expected field 'FRbndbox_test' or 'bndbox'"):
        read_boxes(tmp_path / "d.mat")
    with pytest.raises(FileNotFoundError, match=r"nothing\.mat: centre file not found"):
        read_centers(tmp_path / "nothing.mat")


def test_matlab_v73_hdf5_file(tmp_path):
    """A v7.3 .mat is HDF5 with a 512-byte MATLAB header; h5py sees the axes reversed."""
    import h5py

    centres = np.arange(12, dtype=np.float64).reshape(4, 1, 3)
    path = tmp_path / "c73.mat"
    with h5py.File(path, "w", userblock_size=512) as f:
        f["centre_pixel"] = centres.T  # MATLAB writes column-major
    header = b"MATLAB 7.3 MAT-file, Platform: test".ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM"
    with open(path, "r+b") as f:
        f.write(header)
    np.testing.assert_array_equal(read_centers(path), centres[:, 0])
