"""HANDS 2017 reader against a hand-written layout: annotation text in camera mm, 16-bit PNGs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scipy.io

from a2j.data.readers import open_dataset

W, H, K = 640, 480, 21
FX, FY, CX, CY = 475.065948, 475.065857, 315.944855, 245.287079


@pytest.fixture()
def hands_root(tmp_path):
    rng = np.random.default_rng(3)
    xyz = np.round(rng.uniform([-100, -100, 300], [100, 100, 700], (3, K, 3)), 5)
    (tmp_path / "training" / "images").mkdir(parents=True)
    (tmp_path / "frame" / "images").mkdir(parents=True)
    lines = ""
    for i in range(3):
        name = f"image_D{i + 1:08d}.png"
        d = np.zeros((H, W), np.uint16)
        d[240, 320] = 500 + i
        cv2.imwrite(str(tmp_path / "training" / "images" / name), d)
        lines += name + "\t" + "\t".join(f"{v:.5f}" for v in xyz[i].reshape(-1)) + "\n"
    (tmp_path / "training" / "Training_Annotation.txt").write_text(lines)
    for i in (2, 1):
        cv2.imwrite(str(tmp_path / "frame" / "images" / f"image_D{i:08d}.png"), np.full((H, W), 800 + i, np.uint16))
    return tmp_path, xyz


def test_training_labels_are_camera_mm(hands_root):
    root, xyz = hands_root
    reader = open_dataset("hands2017", root, "train")
    assert reader.names[0] == "training/images/image_D00000001.png"
    s = reader[2]
    np.testing.assert_allclose(s.joints_xyz, xyz[2])
    x, y, z = xyz[2].T
    np.testing.assert_allclose(s.joints_uvd, np.stack([x * FX / z + CX, y * FY / z + CY, z], -1))
    assert s.load_depth()[240, 320] == 502


def test_test_frames_sorted_unlabelled_with_centre_file(hands_root):
    root, _ = hands_root
    reader = open_dataset("hands2017", root, "test")
    assert reader.names == ["frame/images/image_D00000001.png", "frame/images/image_D00000002.png"]
    assert reader[0].joints_uvd is None and reader[0].center is None and reader.prior_source == "none"
    assert reader[1].load_depth()[0, 0] == 802
    scipy.io.savemat(root / "hands2017_center_test.mat", {"centre_pixel": np.array([[[300, 200, 600]], [[1, 2, 3]]])})
    np.testing.assert_array_equal(open_dataset("hands2017", root, "test")[0].center, [300, 200, 600])


def test_test_annotation_when_present(hands_root):
    root, xyz = hands_root
    (root / "frame" / "Test_Annotation.txt").write_text(
        "image_D00000002.png " + " ".join(f"{v:.5f}" for v in xyz[0].reshape(-1)) + "\n")
    reader = open_dataset("hands2017", root, "test")
    assert reader.names == ["frame/images/image_D00000002.png"]
    np.testing.assert_allclose(reader[0].joints_xyz, xyz[0])
    assert reader[0].load_depth()[0, 0] == 802
