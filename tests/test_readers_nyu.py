"""NYU reader against files written by hand in NYU's own layout (PIL writes the RGB PNG, so the
green/blue order is checked against an independent writer, not against OpenCV itself)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io
from PIL import Image

from a2j.data.readers import open_dataset

W, H, N = 640, 480, 3
FX, FY, CX, CY = 588.03, -587.07, 320.0, 240.0
SUBSET = [0, 3, 6, 9, 12, 15, 18, 21, 24, 25, 27, 30, 31, 32]


def _write_png(path, depth_mm: np.ndarray) -> None:
    """NYU packing written out by hand: R noise, G = high byte, B = low byte, in RGB order."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0] = 77  # red carries nothing; a reader using it would be wrong
    rgb[..., 1] = depth_mm >> 8
    rgb[..., 2] = depth_mm & 0xFF
    Image.fromarray(rgb).save(path)  # (H, W, 3) uint8 -> RGB


def _labels(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    uvd = np.empty((3, N, 36, 3))
    uvd[..., 0] = rng.uniform(100, 540, (3, N, 36))
    uvd[..., 1] = rng.uniform(80, 400, (3, N, 36))
    uvd[..., 2] = rng.uniform(500, 1000, (3, N, 36))
    xyz = np.stack([(uvd[..., 0] - CX) * uvd[..., 2] / FX, (uvd[..., 1] - CY) * uvd[..., 2] / FY, uvd[..., 2]], -1)
    return uvd, xyz


@pytest.fixture()
def nyu_root(tmp_path):
    rng = np.random.default_rng(0)
    uvd, xyz = _labels(rng)
    test = tmp_path / "test"
    test.mkdir()
    names = np.empty((1, 36), dtype=object)
    names[0, :] = [f"J{i}" for i in range(36)]
    scipy.io.savemat(test / "joint_data.mat", {"joint_uvd": uvd, "joint_xyz": xyz, "joint_names": names})
    for k in (1, 2):
        for f in range(1, N + 1):
            d = np.zeros((H, W), np.uint16)
            d[100, 200] = 1234
            d[479, 639] = 65535
            d[10:20, 30:40] = 700 + 10 * f + 1000 * k
            _write_png(test / f"depth_{k}_{f:07d}.png", d)
    return tmp_path, uvd, xyz


def test_depth_unpacks_green_blue(nyu_root):
    root, _, _ = nyu_root
    reader = open_dataset("nyu", root, "test")
    assert len(reader) == N
    depth = reader[1].load_depth()
    assert depth.shape == (H, W) and depth.dtype == np.float32
    assert depth[100, 200] == 1234
    assert depth[479, 639] == 65535
    assert depth[15, 35] == 700 + 20 + 1000
    assert depth[0, 0] == 0
    assert reader[0].name == "test/depth_1_0000001.png"


def test_protocol_joints_and_kinect(nyu_root):
    root, uvd, xyz = nyu_root
    reader = open_dataset("nyu", root, "test", kinect=2)
    s = reader[2]
    assert s.joints_uvd.shape == (14, 3)
    np.testing.assert_array_equal(s.joints_uvd, uvd[1, 2, SUBSET])
    np.testing.assert_array_equal(s.joints_xyz, xyz[1, 2, SUBSET])
    assert s.load_depth()[15, 35] == 700 + 30 + 2000
    assert s.intrinsics.fy == FY
    # The label-derived centre: midpoint of the 14 joints' extent.
    j = uvd[1, 2, SUBSET]
    np.testing.assert_allclose(s.center, (j.min(0) + j.max(0)) / 2)
    assert reader.prior_source == "labels"


def test_all_36_joints_with_file_names(nyu_root):
    root, uvd, _ = nyu_root
    reader = open_dataset("nyu", root, "test", joints="all")
    assert reader.spec.joint_names == tuple(f"J{i}" for i in range(36))
    np.testing.assert_array_equal(reader[0].joints_uvd, uvd[0, 0])


def test_centre_file_found_in_root(nyu_root):
    root, _, _ = nyu_root
    centres = np.arange(N * 3, dtype=np.float64).reshape(N, 1, 3) + 500
    scipy.io.savemat(root / "nyu_center_test.mat", {"centre_pixel": centres})
    reader = open_dataset("nyu", root, "test")
    np.testing.assert_array_equal(reader[2].center, centres[2, 0])
    assert reader.prior_source.endswith("nyu_center_test.mat")


def test_wrong_joint_count_names_file_and_field(tmp_path):
    (tmp_path / "test").mkdir()
    bad = np.zeros((3, 10, 35, 3))
    scipy.io.savemat(tmp_path / "test" / "joint_data.mat", {"joint_uvd": bad, "joint_xyz": bad})
    with pytest.raises(ValueError, match=r"joint_data\.mat: field 'joint_uvd' has shape \(3, 10, 35, 3\), "
                                         r"expected \(3, N, 36, 3\)"):
        open_dataset("nyu", tmp_path, "test")


def test_centre_file_with_wrong_count(nyu_root):
    root, _, _ = nyu_root
    scipy.io.savemat(root / "c.mat", {"centre_pixel": np.ones((N + 1, 1, 3))})
    with pytest.raises(ValueError, match=r"c\.mat: has 4 entries, but nyu 'test' has 3 frames"):
        open_dataset("nyu", root, "test", centers=root / "c.mat")


def test_16_bit_png_is_rejected(nyu_root):
    import cv2

    root, _, _ = nyu_root
    cv2.imwrite(str(root / "test" / "depth_1_0000001.png"), np.zeros((H, W), np.uint16))
    with pytest.raises(ValueError, match=r"depth_1_0000001\.png: expected an 8-bit RGB PNG"):
        open_dataset("nyu", root, "test")[0].load_depth()
