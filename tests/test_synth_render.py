"""The z-buffer renderer against closed-form geometry (spheres, cylinders, planes)."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.camera import Intrinsics
from a2j.data.synth.geometry import Capsules
from a2j.data.synth.render import DepthCanvas
from a2j.data.synth.sensor import SensorModel, apply_sensor

INTR = Intrinsics(500.0, 500.0, 80.0, 60.0)
SIZE = (161, 121)


def _canvas(intr: Intrinsics = INTR) -> DepthCanvas:
    return DepthCanvas(intr, SIZE)


def _sphere(c, r, label=1) -> Capsules:
    c = np.asarray(c, dtype=float)
    return Capsules.build([(c, c, r, label)])


def test_sphere_centre_pixel_depth_is_distance_minus_radius():
    cv = _canvas()
    cv.draw_capsules(_sphere([0.0, 0.0, 600.0], 40.0))
    assert cv.depth[60, 80] == pytest.approx(560.0, abs=1e-3)
    assert cv.label[60, 80] == 1


def test_sphere_silhouette_has_the_projected_radius():
    # A sphere on the optical axis projects to a disc of radius f r / sqrt(z^2 - r^2) pixels.
    z, r = 600.0, 40.0
    cv = _canvas()
    cv.draw_capsules(_sphere([0.0, 0.0, z], r))
    radius_px = INTR.fx * r / np.sqrt(z * z - r * r)
    area = np.isfinite(cv.depth).sum()
    assert area == pytest.approx(np.pi * radius_px**2, rel=0.03)
    # the hit points lie on the sphere
    v, u = np.nonzero(np.isfinite(cv.depth))
    t = cv.depth[v, u].astype(np.float64)
    p = np.stack([(u - INTR.cx) / INTR.fx * t, (v - INTR.cy) / INTR.fy * t, t], axis=1)
    np.testing.assert_allclose(np.linalg.norm(p - [0, 0, z], axis=1), r, atol=1e-3)


def test_capsule_side_and_end_cap_depths():
    # Capsule along x at depth 500, radius 20, from x = -30 to x = +30.
    cv = _canvas()
    cv.draw_capsules(Capsules.build([(np.array([-30.0, 0.0, 500.0]), np.array([30.0, 0.0, 500.0]), 20.0, 2)]))
    assert cv.depth[60, 80] == pytest.approx(480.0, abs=1e-3)      # on the cylinder, centre ray
    # Off-axis row: the cylinder y^2 + (z - 500)^2 = 20^2 along ray (0, dy, 1) t.
    dy = (66 - INTR.cy) / INTR.fy
    t = (500.0 - np.sqrt(500.0**2 - (1 + dy * dy) * (500.0**2 - 400.0))) / (1 + dy * dy)
    assert cv.depth[66, 80] == pytest.approx(t, abs=1e-3)
    # Up to the segment's end the front is the cylinder's (z = 480) ...
    assert cv.depth[60, 110] == pytest.approx(480.0, abs=1e-3)
    # ... beyond it the end sphere |p - (30, 0, 500)| = 20 along ray (dx, 0, 1) t.
    dx = (120 - INTR.cx) / INTR.fx
    b, c = dx * 30.0 + 500.0, 30.0**2 + 500.0**2 - 20.0**2
    t = (b - np.sqrt(b * b - (1 + dx * dx) * c)) / (1 + dx * dx)
    assert cv.depth[60, 120] == pytest.approx(t, abs=1e-3) and t > 480.5
    # The silhouette ends where rays graze the end sphere: angle atan(30/500) + asin(20/|c|).
    u_lim = INTR.cx + INTR.fx * np.tan(np.arctan(30 / 500) + np.arcsin(20 / np.hypot(30, 500)))
    assert np.isfinite(cv.depth[60, int(np.floor(u_lim))]) and np.isinf(cv.depth[60, int(np.ceil(u_lim)):]).all()


def test_zbuffer_keeps_the_nearest_surface_and_its_label():
    cv = _canvas()
    cv.draw_capsules(_sphere([0.0, 0.0, 700.0], 50.0, label=4))
    cv.draw_capsules(_sphere([0.0, 0.0, 600.0], 20.0, label=7))   # in front
    cv.draw_capsules(_sphere([0.0, 0.0, 900.0], 80.0, label=9))   # behind: hidden at the centre
    assert cv.depth[60, 80] == pytest.approx(580.0, abs=1e-3) and cv.label[60, 80] == 7
    assert (cv.label == 9).any()  # its rim still shows around the others


def test_plane_depths():
    cv = _canvas()
    cv.draw_plane(np.array([0.0, 0.0, 1000.0]), np.array([0.0, 0.0, -1.0]), label=-1)
    np.testing.assert_allclose(cv.depth, 1000.0, rtol=1e-6)
    # Plane y = 200 (floor below the camera in y-down axes): depth at row v is 200 fy / (v - cy).
    cv = _canvas()
    cv.draw_plane(np.array([0.0, 200.0, 0.0]), np.array([0.0, 1.0, 0.0]), label=-1)
    assert cv.depth[110, 3] == pytest.approx(200.0 * INTR.fy / (110 - INTR.cy), rel=1e-6)
    assert np.isinf(cv.depth[:60]).all()  # at and above the horizon the ray never meets it


def test_negative_fy_puts_positive_y_in_the_upper_half():
    up = Intrinsics(500.0, -500.0, 80.0, 60.0)
    cv = _canvas(up)
    cv.draw_capsules(_sphere([0.0, 30.0, 600.0], 10.0))
    v, _ = np.nonzero(np.isfinite(cv.depth))
    assert v.max() < 60 and abs(v.mean() - (60 - 500.0 * 30 / 600)) < 1.0


def test_primitives_off_screen_or_behind_the_camera_are_skipped():
    cv = _canvas()
    cv.draw_capsules(Capsules.build([
        (np.array([0.0, 0.0, -500.0]), np.array([0.0, 0.0, -500.0]), 50.0, 1),   # behind
        (np.array([5000.0, 0.0, 500.0]), np.array([5000.0, 0.0, 500.0]), 50.0, 1),  # far right
    ]))
    assert np.isinf(cv.depth).all()
    cv.draw_capsules(_sphere([80.0, 0.0, 500.0], 30.0))  # cut by the right edge
    assert np.isfinite(cv.depth[:, -1]).any()


def test_sensor_zeroes_missing_and_out_of_range_and_keeps_noise_small():
    rng = np.random.default_rng(0)
    depth = np.full((120, 160), 800.0, dtype=np.float32)
    depth[:, :40] = np.inf            # nothing hit
    depth[:, 40:60] = 9000.0          # beyond range
    sensor = SensorModel(max_range_mm=5000.0, noise_mm=1.0, noise_quad=0.0, dropout=0.0, edge_drop=0.0, blobs=0)
    out = apply_sensor(depth, sensor, rng)
    assert (out[:, :60] == 0).all()
    body = out[:, 70:]
    assert abs(float(body.mean()) - 800.0) < 0.1 and 0.9 < float(body.std()) < 1.1


def test_bounding_boxes_are_conservative():
    """Rendering only inside each primitive's projected box gives exactly the full-frame image."""
    rng = np.random.default_rng(7)
    a = rng.uniform([-150, -120, 250], [150, 120, 900], (40, 3))
    b = a + rng.normal(0, 60, (40, 3))
    caps = Capsules(a, b, rng.uniform(3, 40, 40), np.arange(40, dtype=np.int16))
    for intr in (INTR, Intrinsics(300.0, -280.0, 70.0, 65.0)):
        fast, full = _canvas(intr), _canvas(intr)
        fast.draw_capsules(caps)
        full.draw_capsules(caps, cull=False)
        np.testing.assert_array_equal(fast.depth, full.depth)
        np.testing.assert_array_equal(fast.label, full.label)
        assert np.isfinite(fast.depth).mean() > 0.2
