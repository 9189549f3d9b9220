"""The articulated hand and body: joint limits, rigid bones, labels inside the surface."""

from __future__ import annotations

import numpy as np
import pytest

from a2j.data.specs import get_spec
from a2j.data.synth import body, hand
from a2j.data.synth.geometry import Capsules, random_rotation
from a2j.data.synth.joints import JOINT_SETS


def _inside_any_capsule(points: np.ndarray, caps: Capsules) -> np.ndarray:
    """(N,) distance of each point to the surface-most capsule, minus its radius (<= 0: inside)."""
    ab = caps.b - caps.a
    t = np.einsum("pnk,nk->pn", points[:, None] - caps.a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12)
    closest = caps.a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    return (np.linalg.norm(points[:, None] - closest, axis=2) - caps.radius[None]).min(axis=1)


def test_hand_poses_stay_inside_the_joint_limits():
    rng = np.random.default_rng(1)
    lim = hand.HAND_LIMITS
    for _ in range(200):
        pose = hand.sample_hand_pose(rng)
        for key, col in (("mcp_flex", 1), ("pip_flex", 2), ("dip_flex", 3)):
            assert lim[key][0] <= pose.fingers[:, col].min() and pose.fingers[:, col].max() <= lim[key][1]
        assert np.abs(pose.fingers[:, 0]).max() <= lim["mcp_abd"][1]
        for key, value in zip(("thumb_cmc_abd", "thumb_opp", "thumb_mcp_flex", "thumb_ip_flex"), pose.thumb,
                              strict=True):
            assert lim[key][0] <= value <= lim[key][1]


def test_hand_bones_keep_their_lengths_in_any_pose():
    rng = np.random.default_rng(2)
    lengths = {"index": (40.0, 24.0, 18.0), "pinky": (33.0, 19.0, 16.0), "thumb": (42.0, 31.0, 22.0)}
    for _ in range(20):
        scale = rng.uniform(0.85, 1.15)
        pts, _ = hand.build_hand(hand.sample_hand_pose(rng), scale)
        for finger, segs in lengths.items():
            chain = [pts[hand.point_index(f"{finger} {k}")] for k in range(4)]
            got = [np.linalg.norm(chain[k + 1] - chain[k]) for k in range(3)]
            np.testing.assert_allclose(got, np.array(segs) * scale, rtol=1e-9)


def test_fingers_flex_towards_the_palm():
    thumb, wrist = np.zeros(4), np.zeros(2)
    straight, _ = hand.build_hand(hand.HandPose(fingers=np.zeros((4, 4)), thumb=thumb, wrist=wrist))
    curled, _ = hand.build_hand(hand.HandPose(fingers=np.tile([0.0, 90.0, 90.0, 0.0], (4, 1)), thumb=thumb,
                                              wrist=wrist))
    tip, mcp = hand.point_index("index 3"), hand.point_index("index 0")
    sin, cos = np.sin(np.deg2rad(6.0)), np.cos(np.deg2rad(6.0))  # the index heads 6 deg towards the thumb
    # Straight: the index lies in the palm plane, 40 + 24 + 18 mm from its MCP.
    np.testing.assert_allclose(straight[tip] - straight[mcp], [-82.0 * sin, 82.0 * cos, 0.0], atol=1e-9)
    # MCP 90, PIP 90: the proximal phalanx points out of the palm (+z), the other two back (-y).
    np.testing.assert_allclose(curled[tip] - curled[mcp], [42.0 * sin, -42.0 * cos, 40.0], atol=1e-9)


@pytest.mark.parametrize("name", ["nyu36", "nyu", "icvl", "msra", "hands2017", "custom-hand"])
def test_hand_joint_sets_lie_inside_the_hand(name):
    rng = np.random.default_rng(3)
    js = JOINT_SETS[name]
    for _ in range(10):
        pts, caps = hand.build_hand(hand.sample_hand_pose(rng), rng.uniform(0.85, 1.15))
        assert _inside_any_capsule(js.apply(pts), caps).max() <= 1e-6


@pytest.mark.parametrize("name", ["itop", "k2hpd", "custom-body"])
def test_body_joint_sets_lie_inside_the_body(name):
    rng = np.random.default_rng(4)
    js = JOINT_SETS[name]
    for _ in range(10):
        pts, caps = body.build_body(body.sample_body_pose(rng), rng.uniform(0.86, 1.1), rng.uniform(0.85, 1.2))
        assert _inside_any_capsule(js.apply(pts), caps).max() <= 1e-6


def test_joint_sets_match_the_dataset_joint_counts():
    for name, count in (("nyu", 14), ("icvl", 16), ("msra", 21), ("hands2017", 21), ("itop", 15), ("k2hpd", 19)):
        spec_name = "itop-side" if name == "itop" else name
        assert JOINT_SETS[name].num_joints == count == get_spec(spec_name).num_joints
    assert JOINT_SETS["nyu36"].num_joints == len(get_spec("nyu").all_joint_names) == 36
    # The protocol's 14 are rows of the 36 (NYU "palm" = PALM_3, index 32).
    np.testing.assert_array_equal(JOINT_SETS["nyu"].weights[13], JOINT_SETS["nyu36"].weights[32])
    # Every row is a convex combination of model points.
    for js in JOINT_SETS.values():
        np.testing.assert_allclose(js.weights.sum(axis=1), 1.0)
        assert js.weights.min() >= 0


def test_body_stands_on_the_floor_with_limited_elbows():
    rng = np.random.default_rng(5)
    for _ in range(30):
        pose = body.sample_body_pose(rng)
        assert pose.arms[:, 3].min() >= 0 and pose.arms[:, 3].max() <= body.BODY_LIMITS["elbow_flex"][1]
        assert pose.legs[:, 2].min() >= 0 and pose.legs[:, 2].max() <= body.BODY_LIMITS["knee_flex"][1]
        pts, caps = body.build_body(pose)
        lowest = (np.minimum(caps.a[:, 1], caps.b[:, 1]) - caps.radius).min()  # of any part
        assert lowest == pytest.approx(0.0, abs=1e-6)
        assert pts[body.point_index("head"), 1] > pts[body.point_index("pelvis"), 1]


def test_random_rotation_is_a_rotation():
    r = random_rotation(np.random.default_rng(6))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
