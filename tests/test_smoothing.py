"""The One Euro filter against steps worked out by hand, and what it is for: less jitter, little lag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from a2j.inference.smoothing import OneEuroFilter


def test_two_steps_match_the_hand_computed_filter():
    """min_cutoff 1 Hz, beta 0.1, d_cutoff 1 Hz, 10 Hz samples; a joint jumps from 0 to 10 and stays.

    Step 1 (dt 0.1 s): alpha(1 Hz) = 1 / (1 + 1/(2π·0.1)) = 0.385870; velocity 100 -> smoothed 38.5870;
    cutoff 1 + 0.1·38.5870 = 4.85870 Hz -> alpha 0.753258; x̂ = 7.53258.
    Step 2: velocity (10 − 7.53258) / 0.1 = 24.6742 -> smoothed 0.385870·24.6742 + 0.614130·38.5870 = 33.2185;
    cutoff 4.32185 Hz -> alpha 0.730857; x̂ = 0.730857·10 + 0.269143·7.53258 = 9.33591.
    """
    f = OneEuroFilter(min_cutoff=1.0, beta=0.1, d_cutoff=1.0)
    first = f(np.array([[0.0, 0.0, 0.0]]), 0.0)
    assert first.tolist() == [[0.0, 0.0, 0.0]]  # the first pose passes unchanged
    x1 = f(np.array([[10.0, 0.0, 0.0]]), 0.1)
    assert x1[0, 0] == pytest.approx(7.532575, abs=1e-5) and x1[0, 1:].tolist() == [0.0, 0.0]
    x2 = f(np.array([[10.0, 0.0, 0.0]]), 0.2)
    assert x2[0, 0] == pytest.approx(9.335910, abs=1e-5)


def test_speed_is_the_joints_3d_speed_not_per_coordinate():
    """The same 3D step along x or along a diagonal is smoothed by the same amount."""
    a, b = OneEuroFilter(1.0, 0.05), OneEuroFilter(1.0, 0.05)
    a(np.zeros((1, 3)), 0.0)
    b(np.zeros((1, 3)), 0.0)
    step = 12.0
    xa = a(np.array([[step, 0.0, 0.0]]), 1 / 30)
    xb = b(np.array([[step, step, 0.0]]) / math.sqrt(2), 1 / 30)
    assert np.linalg.norm(xa) == pytest.approx(np.linalg.norm(xb), rel=1e-12)


def test_still_hand_jitter_drops_and_reset_forgets():
    rng = np.random.default_rng(0)
    truth = np.array([[100.0, -20.0, 550.0], [130.0, 10.0, 540.0]])
    raw = truth + rng.normal(0.0, 3.0, (300, 2, 3))
    f = OneEuroFilter(1.0, 0.02)
    out = np.stack([f(x, i / 30) for i, x in enumerate(raw)])

    def jitter(seq: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum(np.diff(seq, n=2, axis=0) ** 2, axis=-1))))

    assert jitter(out[30:]) < 0.5 * jitter(raw[30:])  # the goal of the default filter
    f.reset()
    assert np.array_equal(f(raw[0] + 50.0, 100.0), raw[0] + 50.0)


def test_still_noise_does_not_read_as_speed():
    """The velocity is smoothed before its size is taken: a joint that only jitters (±5 mm each frame,
    alternating) keeps a low cutoff. Its smoothed velocity after many frames is about ±5·30·0.19 =
    ±28 mm/s, against 300 mm/s for the size of each raw step."""
    f = OneEuroFilter(1.0, 0.02)
    for i in range(60):
        f(np.array([[5.0 * (-1) ** i, 0.0, 0.0]]), i / 30)
    assert np.linalg.norm(f._velocity) < 60.0


def test_a_fast_move_is_followed_with_little_lag():
    """A joint at 600 mm/s: with beta the filter's lag stays a fraction of a frame's motion times a few."""
    f_fast, f_slow = OneEuroFilter(1.0, 0.02), OneEuroFilter(1.0, 0.0)
    t = np.arange(60) / 30
    x = np.stack([600.0 * t, np.zeros_like(t), np.full_like(t, 500.0)], axis=-1)[:, None]
    lag_beta = np.abs(np.stack([f_fast(p, ti) for p, ti in zip(x, t, strict=True)])[-1, 0, 0] - x[-1, 0, 0])
    lag_none = np.abs(np.stack([f_slow(p, ti) for p, ti in zip(x, t, strict=True)])[-1, 0, 0] - x[-1, 0, 0])
    assert lag_beta < 0.2 * lag_none


@pytest.mark.parametrize(("min_cutoff", "beta"), [(0.0, 0.1), (-1.0, 0.0), (1.0, -0.1), (float("nan"), 0.0)])
def test_bad_parameters_are_refused(min_cutoff, beta):
    with pytest.raises(ValueError, match="min_cutoff"):
        OneEuroFilter(min_cutoff, beta)
