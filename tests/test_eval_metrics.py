"""Metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.evaluation import metrics


def test_joint_errors_and_means_hand_computed():
    gt = np.zeros((2, 2, 3))
    pred = np.array([[[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]],
                     [[0.0, 6.0, 8.0], [1.0, 2.0, 2.0]]])
    err = metrics.joint_errors(pred, gt)
    np.testing.assert_allclose(err, [[5.0, 1.0], [10.0, 3.0]])
    assert metrics.mean_error(err) == pytest.approx(19.0 / 4)
    np.testing.assert_allclose(metrics.per_joint_error(err), [7.5, 2.0])


def test_joint_errors_two_d_and_shape_mismatch():
    err = metrics.joint_errors(np.array([[[3.0, 4.0]]]), np.zeros((1, 1, 2)))
    assert err.shape == (1, 1) and err[0, 0] == 5.0
    with pytest.raises(ValueError, match="does not match"):
        metrics.joint_errors(np.zeros((2, 3, 3)), np.zeros((2, 4, 3)))


def test_success_rate_uses_the_maximum_joint_error_inclusive():
    # frame maxima: 5, 10, 15 (the smaller errors in each frame must not matter)
    err = np.array([[5.0, 1.0], [2.0, 10.0], [15.0, 15.0]])
    rates = metrics.success_rate(err, thresholds=[0, 4.99, 5, 10, 14, 20])
    np.testing.assert_allclose(rates, [0, 0, 1 / 3, 2 / 3, 2 / 3, 1])
    assert metrics.SUCCESS_THRESHOLDS_MM[0] == 0 and metrics.SUCCESS_THRESHOLDS_MM[-1] == 80
    assert len(metrics.success_rate(err)) == 81


def test_itop_map_ten_cm_rule_is_strict_and_groups_average_pairs():
    err = np.array([[99.9, 100.0, 150.0], [20.0, 50.0, 100.1], [0.0, 99.0, 10.0], [101.0, 0.0, 0.0]])
    per_joint, mean = metrics.itop_map(err, 100.0)
    np.testing.assert_allclose(per_joint, [3 / 4, 3 / 4, 2 / 4])
    assert mean == pytest.approx((0.75 + 0.75 + 0.5) / 3)
    groups = metrics.group_mean(per_joint, [("first", (0,)), ("pair", (1, 2))])
    assert groups == {"first": 0.75, "pair": pytest.approx(0.625)}


def test_torso_diameter_and_pdj_hand_computed():
    # joint 1 at (0, 0); joints 9 and 12 at (-3, 40) and (3, 40): midpoint (0, 40) -> torso 40 px
    gt = np.zeros((1, 19, 2))
    gt[0, 9] = (-3, 40)
    gt[0, 12] = (3, 40)
    torso = metrics.torso_diameter(gt, (1,), (9, 12))
    assert torso.tolist() == [40.0]
    # errors 0, 2 (= 0.05 x 40, counts: <=), 4 (= 0.10 x 40), 7, 100 and zeros elsewhere
    err = np.zeros((1, 19))
    err[0, :5] = [0, 2, 4, 7, 100]
    per_joint, overall = metrics.pdj(err, torso)
    hits = np.array([14 + 2, 14 + 3, 14 + 3, 14 + 4]) / 19  # at ratios 0.05, 0.10, 0.15 (6 px), 0.20 (8 px)
    np.testing.assert_allclose(overall, hits)
    assert per_joint.shape == (4, 19)
    assert per_joint[:, 3].tolist() == [0, 0, 0, 1]  # error 7 first counts at 0.20 x 40 = 8


def test_pdj_rejects_mismatched_torso():
    with pytest.raises(ValueError, match="torso"):
        metrics.pdj(np.zeros((3, 19)), np.ones(2))
