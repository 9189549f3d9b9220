"""The demo's trivial baseline (mean training pose in crop coordinates, mapped back through each
test crop), checked on poses whose answer is known by construction."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from a2j.camera import xyz_to_uvd
from a2j.data.specs import get_spec
from a2j.evaluation.baseline import mean_pose_baseline
from a2j.evaluation.protocol import evaluate

SPEC = get_spec("nyu")
rng = np.random.default_rng(0)
# One fixed, flat hand pose (mm around its centre, all joints at the centre's depth): its crop
# coordinates are then the same wherever and however deep the hand is (a joint in front of or
# behind the centre would shift with perspective off the optical axis).
OFFSETS = np.concatenate([rng.uniform(-60, 60, (14, 2)), np.zeros((14, 1))], axis=1)


def _frames(n: int, pose: np.ndarray) -> SimpleNamespace:
    """Hands of the same metric pose at random places and depths: centre + pose, projected."""
    centres = np.stack([rng.uniform(-150, 150, n), rng.uniform(-100, 100, n), rng.uniform(450, 900, n)], axis=1)
    joints = xyz_to_uvd(centres[:, None, :] + pose[None], SPEC.intrinsics)
    return SimpleNamespace(centers=xyz_to_uvd(centres, SPEC.intrinsics), joints_uvd=joints)


def test_same_pose_everywhere_is_predicted_exactly() -> None:
    train, test = _frames(20, OFFSETS), _frames(5, OFFSETS)
    pred = mean_pose_baseline(train, test, SPEC)
    assert evaluate("nyu", pred, test.joints_uvd)["mean_error_mm"] < 1e-6


def test_a_test_pose_moved_back_by_20_mm_costs_20_mm() -> None:
    train = _frames(20, OFFSETS)
    test = _frames(5, OFFSETS + [0.0, 0.0, 20.0])  # joints 20 mm behind, centre prior where it was
    pred = mean_pose_baseline(train, test, SPEC)
    assert evaluate("nyu", pred, test.joints_uvd)["mean_error_mm"] == pytest.approx(20.0, abs=1e-6)


def test_slowdown_note_compares_epochs_step_times() -> None:
    from a2j.demo.callbacks import slowdown

    assert slowdown([1.3]) is None  # nothing to compare yet
    assert slowdown([1.6, 1.3, 1.4]) is None  # the first epoch's warm-up and noise are no slowdown
    assert slowdown([1.6, 1.25, 5.0]) == pytest.approx(4.0)  # 5.0 / 1.25: the test suite came
    assert slowdown([2.0, 1.0, 1.9]) is None and slowdown([2.0, 1.0, 1.9], factor=1.5) == pytest.approx(1.9)


def test_busy_cores_from_two_proc_stat_readings() -> None:
    from a2j.demo.cpuload import busy_cores

    #        user nice system idle iowait irq softirq steal (guest counters after these are ignored)
    before = [100, 0, 50, 1000, 10, 0, 0, 0, 7, 0]
    # 200 ticks passed: 60 user + 20 system + 10 steal busy, 100 idle + 10 iowait not
    after = [160, 0, 70, 1100, 20, 0, 0, 10, 99, 0]
    assert busy_cores(before, after, cpus=2) == pytest.approx(2 * 90 / 200)
    assert busy_cores(before, before, cpus=2) == 0.0  # no time passed: nothing to tell


def test_cpu_counters_sum_the_cores_this_process_may_use() -> None:
    from a2j.demo.cpuload import busy_cores, cpu_counters

    stat = ("cpu  300 0 30 900 0 0 0 0 0 0\n"
            "cpu0 100 0 10 300 0 0 0 0 0 0\n"
            "cpu1 120 0 10 270 0 0 0 0 0 0\n"
            "cpu2 80 0 10 330 0 0 0 0 0 0\n"
            "intr 12345 1 2\nctxt 999\n")
    assert cpu_counters(stat) == [300, 0, 30, 900, 0, 0, 0, 0]
    assert cpu_counters(stat, {0, 2}) == [180, 0, 20, 630, 0, 0, 0, 0]  # cpu1 is outside the core set
    later = stat.replace("cpu1 120 0 10 270", "cpu1 220 0 10 270")  # only core 1 got busy
    assert busy_cores(cpu_counters(stat, {0, 2}), cpu_counters(later, {0, 2}), cpus=2) == 0.0
    assert busy_cores(cpu_counters(stat, {1}), cpu_counters(later, {1}), cpus=1) == pytest.approx(1.0)


def test_demo_alpha_keeps_the_papers_weight_per_millimetre() -> None:
    from a2j.demo import DemoSettings
    from a2j.demo.config import demo_alpha, demo_values

    # The paper: alpha = 0.5 per pixel of a 176-px hand crop; a 64-px crop's pixel is 176/64 = 2.75x wider.
    assert demo_alpha(176) == pytest.approx(0.5)
    assert demo_alpha(64) == pytest.approx(1.375)
    assert demo_alpha(88) == pytest.approx(1.0)
    from pathlib import Path

    overrides = demo_values(DemoSettings(input_size=64), Path("data"), Path("run"), "32-true")
    assert overrides["loss.alpha"] == pytest.approx(1.375)


def test_bodies_use_their_boxes() -> None:
    spec = get_spec("itop-side")
    pattern = rng.uniform(10, 90, (spec.num_joints, 2))  # pixels inside a 100 x 160 box

    def frames(n: int, depth: float) -> SimpleNamespace:
        origin = np.stack([rng.uniform(0, 200, n), rng.uniform(0, 60, n)], axis=1)
        boxes = np.concatenate([origin, origin + [100.0, 160.0]], axis=1)
        uv = origin[:, None, :] + pattern[None]
        joints = np.concatenate([uv, np.full((n, spec.num_joints, 1), depth)], axis=2)
        return SimpleNamespace(boxes=boxes, centers=None, joints_uvd=joints)

    train = frames(10, 3.0)
    train.joints_uvd[0, 2] = np.nan  # an unlabelled joint is left out of the mean
    test = frames(4, 3.0)
    pred = mean_pose_baseline(train, test, spec)
    np.testing.assert_allclose(pred, test.joints_uvd, atol=1e-6)
