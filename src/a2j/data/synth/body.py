"""Articulated human body built from capsules: head, neck, a three-bar torso, arms and legs,
with limited joint angles, standing on the floor.

Body frame (mm): x towards the person's left, y up, z forward (the way the person faces);
the floor is y = 0. Model points (``POINT_NAMES``) are on the limbs' centre lines, so the
labels lie inside the surface as in real annotations. Capsule labels are the ITOP body-part
indices (0 head … 14 left foot), used for the segmentation masks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from a2j.data.synth.geometry import Capsules, deg, rot_x, rot_y, rot_z

__all__ = ["POINT_NAMES", "POINT_RADII", "BodyPose", "BODY_LIMITS", "sample_body_pose", "build_body",
           "point_index"]

_SIDES = ("R", "L")
_LIMB = ("shoulder", "elbow", "wrist", "hand", "hip", "knee", "ankle", "toe")
POINT_NAMES: tuple[str, ...] = (
    ("head", "neck", "spine shoulder", "spine", "pelvis") + tuple(f"{s} {p}" for s in _SIDES for p in _LIMB)
)
_P = {name: i for i, name in enumerate(POINT_NAMES)}

# Joint-angle limits in degrees.
BODY_LIMITS: dict[str, tuple[float, float]] = {
    "spine_bend": (-15.0, 45.0),     # forward (+) / backward
    "spine_side": (-20.0, 20.0),
    "spine_twist": (-35.0, 35.0),
    "neck_bend": (-30.0, 40.0),
    "shoulder_flex": (-40.0, 170.0),  # arm raised forwards
    "shoulder_abd": (0.0, 160.0),     # arm raised sideways
    "humeral_twist": (-45.0, 90.0),
    "elbow_flex": (0.0, 145.0),
    "hip_flex": (-20.0, 110.0),
    "hip_abd": (-10.0, 45.0),
    "knee_flex": (0.0, 135.0),
}

# Rest dimensions for a 1.75 m person (mm) and ITOP part labels.
_SEG = {"lumbar": 230.0, "thorax": 240.0, "neck": 60.0, "head": 170.0, "clavicle": 175.0,
        "upper_arm": 300.0, "forearm": 265.0, "hand_centre": 80.0, "hand_end": 180.0,
        "hip_half": 95.0, "thigh": 430.0, "shin": 420.0, "foot": 165.0}
_LABEL = {"head": 0, "neck": 1, "R upper_arm": 2, "L upper_arm": 3, "R forearm": 4, "L forearm": 5,
          "R hand": 6, "L hand": 7, "torso": 8, "R thigh": 9, "L thigh": 10, "R shin": 11, "L shin": 12,
          "R foot": 13, "L foot": 14}
_R_FOOT = 40.0

# Radius of the body at each model point (mm, at girth 1): how deep the point lies under the
# surface, used to decide whether a joint is visible.
POINT_RADII: np.ndarray = np.array(
    [105.0, 55.0, 115.0, 120.0, 115.0] + [60.0, 42.0, 34.0, 33.0, 78.0, 60.0, 50.0, 40.0] * 2
)


@dataclass(frozen=True)
class BodyPose:
    """Joint angles in degrees: ``spine`` (bend, side, twist), ``neck`` (bend,),
    ``arms`` (2, 4) rows R, L: shoulder flexion, abduction, humeral twist, elbow flexion;
    ``legs`` (2, 3): hip flexion, abduction, knee flexion."""

    spine: np.ndarray
    neck: np.ndarray
    arms: np.ndarray
    legs: np.ndarray


def _clip(v: float, key: str) -> float:
    lo, hi = BODY_LIMITS[key]
    return float(np.clip(v, lo, hi))


def sample_body_pose(rng: np.random.Generator) -> BodyPose:
    """A random pose inside ``BODY_LIMITS``: relaxed, gesturing or raised arms; standing,
    stepping or squatting legs."""
    spine = np.array([_clip(rng.normal(5, 12), "spine_bend"), _clip(rng.normal(0, 7), "spine_side"),
                      _clip(rng.normal(0, 15), "spine_twist")])
    neck = np.array([_clip(rng.normal(5, 12), "neck_bend")])
    arms = np.zeros((2, 4))
    for i in range(2):
        mode = rng.choice(3, p=[0.35, 0.45, 0.2])
        if mode == 0:    # relaxed
            flex, abd, elbow = rng.normal(10, 15), rng.uniform(5, 25), rng.uniform(0, 40)
        elif mode == 1:  # gesturing in front
            flex, abd, elbow = rng.uniform(-20, 110), rng.uniform(0, 90), rng.uniform(10, 145)
        else:            # raised
            flex, abd, elbow = rng.uniform(60, 170), rng.uniform(30, 160), rng.uniform(0, 100)
        if flex > 90 and abd > 90:  # keep the arm in front of the body's frontal plane
            abd = 90 + (abd - 90) * 0.3
        arms[i] = (_clip(flex, "shoulder_flex"), _clip(abd, "shoulder_abd"),
                   _clip(rng.uniform(-30, 80), "humeral_twist"), _clip(elbow, "elbow_flex"))
    legs = np.zeros((2, 3))
    mode = rng.choice(3, p=[0.55, 0.3, 0.15])
    for i in range(2):
        if mode == 0:    # standing
            hip, knee = rng.normal(0, 8), abs(rng.normal(0, 8))
        elif mode == 1:  # stepping: one leg forward, one back
            hip = rng.uniform(5, 35) if i == 0 else rng.uniform(-20, 5)
            knee = rng.uniform(0, 60)
        else:            # squatting
            hip, knee = rng.uniform(60, 105), rng.uniform(80, 130)
        legs[i] = (_clip(hip, "hip_flex"), _clip(rng.uniform(-5, 20), "hip_abd"), _clip(knee, "knee_flex"))
    if mode == 1 and rng.random() < 0.5:
        legs = legs[::-1].copy()
    return BodyPose(spine=spine, neck=neck, arms=arms, legs=legs)


def build_body(pose: BodyPose, height_scale: float = 1.0, girth: float = 1.0) -> tuple[np.ndarray, Capsules]:
    """Pose the body: model points (P, 3) in the body frame (mm, feet on y = 0) and its capsules.

    ``height_scale`` scales lengths (1 = 1.75 m), ``girth`` the radii."""
    L = {k: v * height_scale for k, v in _SEG.items()}
    down = np.array([0.0, -1.0, 0.0])
    pts = np.zeros((len(POINT_NAMES), 3))
    caps: list[tuple[np.ndarray, np.ndarray, float, int]] = []

    def cap(a: np.ndarray, b: np.ndarray, r: float, part: str) -> None:
        caps.append((a, b, r * girth, _LABEL[part]))

    pelvis = np.array([0.0, L["thigh"] + L["shin"] + 80.0 * height_scale, 0.0])
    bend, side, twist = pose.spine
    r_torso = rot_y(deg(twist)) @ rot_z(deg(side)) @ rot_x(deg(bend))  # +bend leans the chest forwards
    up = r_torso[:, 1]
    pts[_P["pelvis"]] = pelvis
    pts[_P["spine"]] = pelvis + L["lumbar"] * up
    pts[_P["spine shoulder"]] = pelvis + (L["lumbar"] + L["thorax"]) * up
    pts[_P["neck"]] = pts[_P["spine shoulder"]] + L["neck"] * up
    head_dir = r_torso @ rot_x(deg(pose.neck[0])) @ np.array([0.0, 1.0, 0.0])
    pts[_P["head"]] = pts[_P["neck"]] + L["head"] * head_dir
    cap(pts[_P["head"]], pts[_P["head"]], 105.0, "head")
    cap(pts[_P["spine shoulder"]], pts[_P["head"]] - 90.0 * height_scale * head_dir, 55.0, "neck")
    lat = r_torso[:, 0]
    cap(pts[_P["spine shoulder"]] - 60.0 * up - 115.0 * lat, pts[_P["spine shoulder"]] - 60.0 * up + 115.0 * lat,
        105.0, "torso")
    cap(pts[_P["spine"]] - 80.0 * lat, pts[_P["spine"]] + 80.0 * lat, 112.0, "torso")
    cap(pelvis + 20.0 * up - 90.0 * lat, pelvis + 20.0 * up + 90.0 * lat, 108.0, "torso")
    cap(pelvis, pts[_P["spine shoulder"]] - 40.0 * up, 118.0, "torso")

    for i, s in enumerate(_SIDES):
        sign = -1.0 if s == "R" else 1.0  # the person's right is -x
        flex, abd, tw, elbow = pose.arms[i]
        shoulder = pts[_P["spine shoulder"]] + sign * L["clavicle"] * lat - 10.0 * r_torso[:, 2]
        r_arm = r_torso @ rot_x(-deg(flex)) @ rot_z(sign * deg(abd))
        elbow_p = shoulder + L["upper_arm"] * (r_arm @ down)
        r_fore = r_arm @ rot_y(sign * deg(tw)) @ rot_x(-deg(elbow))
        fore_dir = r_fore @ down
        wrist = elbow_p + L["forearm"] * fore_dir
        for name, p in (("shoulder", shoulder), ("elbow", elbow_p), ("wrist", wrist),
                        ("hand", wrist + L["hand_centre"] * fore_dir)):
            pts[_P[f"{s} {name}"]] = p
        cap(shoulder, shoulder, 60.0, f"{s} upper_arm")
        cap(shoulder, elbow_p, 46.0, f"{s} upper_arm")
        cap(elbow_p, wrist, 37.0, f"{s} forearm")
        cap(wrist + 20.0 * fore_dir, wrist + L["hand_end"] * fore_dir - 30.0 * fore_dir, 34.0, f"{s} hand")

        hip_f, hip_a, knee = pose.legs[i]
        hip = pelvis + sign * L["hip_half"] * np.array([1.0, 0.0, 0.0])
        r_thigh = rot_x(-deg(hip_f)) @ rot_z(sign * deg(hip_a))
        knee_p = hip + L["thigh"] * (r_thigh @ down)
        r_shin = r_thigh @ rot_x(deg(knee))  # the knee bends backwards
        ankle = knee_p + L["shin"] * (r_shin @ down)
        foot_dir = np.array([sign * -0.12, -0.3, 1.0])  # toes forwards, slightly outwards
        toe = ankle + L["foot"] * foot_dir / np.linalg.norm(foot_dir)
        for name, p in (("hip", hip), ("knee", knee_p), ("ankle", ankle), ("toe", toe)):
            pts[_P[f"{s} {name}"]] = p
        cap(hip, knee_p, 74.0, f"{s} thigh")
        cap(knee_p, ankle, 52.0, f"{s} shin")
        cap(ankle, toe, _R_FOOT, f"{s} foot")

    capsules = Capsules.build(caps)
    # Stand on the floor: the lowest foot capsule touches y = 0.
    feet = capsules.label >= _LABEL["R foot"]
    lowest = min(capsules.a[feet, 1].min(), capsules.b[feet, 1].min()) - _R_FOOT * girth
    shift = np.array([0.0, -lowest, 0.0])
    return pts + shift, capsules.transformed(np.eye(3), shift)


def point_index(name: str) -> int:
    """Index of a model point in ``POINT_NAMES``."""
    return _P[name]
