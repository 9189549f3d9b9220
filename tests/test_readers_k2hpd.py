"""K2HPD reader against hand-written 8-bit PNGs, annotation list and the authors' .mat files."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scipy.io

from a2j.data.readers import open_dataset

W, H, K = 256, 212, 19


@pytest.fixture()
def k2hpd_root(tmp_path):
    rng = np.random.default_rng(6)
    images = tmp_path / "depth_data" / "depth_images"
    images.mkdir(parents=True)
    names = [f"{i:08d}.png" for i in (7, 3, 12)]
    assert all(len(n) == 12 for n in names)
    for i, name in enumerate(names):
        img = np.zeros((H, W, 3), np.uint8)
        img[50:60, 100:110] = 40 + i
        cv2.imwrite(str(images / name), img)
    (tmp_path / "depth_data" / "test_annos.txt").write_text("".join(f"{n} 1 2 3 4\n" for n in names))
    kp = rng.integers(0, 200, (3, K, 2)).astype(np.uint8)
    scipy.io.savemat(tmp_path / "k2hpd_keypoints_test.mat", {"keypointsTest": kp})
    return tmp_path, names, kp


def test_names_depth_and_2d_labels(k2hpd_root):
    root, names, kp = k2hpd_root
    reader = open_dataset("k2hpd", root, "test")
    assert reader.names == names
    s = reader[1]
    depth = s.load_depth()
    assert depth.shape == (H, W) and depth[55, 105] == 41 and depth[0, 0] == 0
    np.testing.assert_array_equal(s.joints_uvd, kp[1])
    assert s.joints_uvd.shape == (K, 2) and s.joints_xyz is None and s.intrinsics is None
    uv = kp[1].astype(float)
    np.testing.assert_allclose(s.box, np.clip([*(uv.min(0) - 15), *(uv.max(0) + 15)], 0, [W, H, W, H]))


def test_authors_box_file_is_used(k2hpd_root):
    root, _, _ = k2hpd_root
    boxes = np.array([[1, 2, 100, 150], [3, 4, 120, 160], [5, 6, 130, 170]], float)
    scipy.io.savemat(root / "k2hpd_bndbox_test.mat", {"FRbndbox_test": boxes})
    np.testing.assert_array_equal(open_dataset("k2hpd", root, "test")[2].box, boxes[2])


def test_keypoint_count_must_match_list(k2hpd_root):
    root, _, kp = k2hpd_root
    scipy.io.savemat(root / "k2hpd_keypoints_test.mat", {"keypointsTest": kp[:2]})
    with pytest.raises(ValueError, match=r"k2hpd_keypoints_test\.mat: field 'keypointsTest' has 2 frames, "
                                         r"but .*test_annos\.txt lists 3"):
        open_dataset("k2hpd", root, "test")
