"""The density-mode helpers of the automatic priors against hand-computed answers."""

from __future__ import annotations

import numpy as np

from a2j.data.modes import boundary_length, mean_shift, settle


def test_mean_shift_climbs_to_the_nearer_cluster() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal([0, 0, 500], 3, size=(400, 3))
    b = rng.normal([100, 0, 500], 3, size=(400, 3))
    points, weights = np.vstack([a, b]), np.ones(800)
    got = mean_shift(points, weights, np.array([20.0, 0.0, 500.0]), radius=40.0)
    np.testing.assert_allclose(got, a.mean(axis=0), atol=1e-9)    # every point of a, none of b, at the end
    heavy = np.r_[np.ones(400), np.full(400, 3.0)]               # weights move the mean, not the membership
    got = mean_shift(points, heavy, np.array([80.0, 0.0, 500.0]), radius=40.0)
    np.testing.assert_allclose(got, b.mean(axis=0), atol=1e-9)


def test_settle_keeps_the_ball_around_its_mean() -> None:
    rng = np.random.default_rng(1)
    ball = rng.normal([10, -5, 700], 5, size=(500, 3))
    far = rng.normal([300, 0, 700], 5, size=(50, 3))
    xyz = np.vstack([ball, far])
    inside = settle(xyz, np.array([0.0, 0.0, 700.0]), radius=40.0, iterations=10)
    assert inside[:500].all() and not inside[500:].any()
    assert settle(xyz, np.array([0.0, 0.0, 0.0]), radius=10.0, iterations=3) is None   # nothing near


def test_boundary_length_of_a_square() -> None:
    vs, us = np.mgrid[0:10, 0:10]
    # a 10x10 block of pixels: its outer contour runs through the pixel centres, 4 x 9 px
    assert boundary_length(us.ravel(), vs.ravel()) == 36.0
