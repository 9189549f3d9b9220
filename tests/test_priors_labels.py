"""Priors from labels, checked against the A2J authors' published K2HPD training boxes."""

from __future__ import annotations

import numpy as np
import scipy.io

from a2j.data.priors import box_from_joints, center_from_joints


def test_k2hpd_training_boxes_are_joints_plus_15px(reference_dir):
    kp = scipy.io.loadmat(reference_dir / "k2hpd" / "k2hpd_keypoints_train.mat")["keypointsTrain"]
    authors = scipy.io.loadmat(reference_dir / "k2hpd" / "k2hpd_bndbox_train.mat")["bndbox"].astype(np.float64)
    ours = box_from_joints(kp, margin=15)
    assert ours.shape == (55943, 4)
    # The authors stored their boxes as uint16, so negative corners became 0; nothing else differs.
    ours[:, :2] = np.maximum(ours[:, :2], 0)
    np.testing.assert_array_equal(ours, authors)


def test_clipping_and_centre_by_hand():
    joints = np.array([[[-5.0, 10.0, 500.0], [30.0, 250.0, 700.0], [12.0, 40.0, 650.0]]])
    np.testing.assert_array_equal(box_from_joints(joints, 10, image_size=(320, 240)), [[0, 0, 40, 240]])
    np.testing.assert_array_equal(box_from_joints(joints, 0), [[-5, 10, 30, 250]])
    np.testing.assert_array_equal(center_from_joints(joints), [[12.5, 130, 600]])
