"""Continuous hand sequences (``a2j synth --motion``): a hand that moves, turns and articulates
smoothly over ``N`` frames, for tracking and smoothing measured against ground truth.

Frame ``i`` of a split is frame ``t = i mod N`` of sequence ``s = i div N``. Each sequence draws,
from its own generator (seed, split, sequence):

- a **pace**: still (the hand holds a pose and drifts a few millimetres: the jitter figure), slow, or fast;
- **key poses** every few frames (fewer for a fast pace): joint angles, orientation and position
  near the sequence's anchor; in between, joint angles and position are eased
  (smoothstep) and the orientation is interpolated on the sphere (slerp), so nothing jumps;
- **distractors**: in some sequences a ball beside the hand, and in some the hand leaves the image
  sideways for 8–16 frames and comes back; every hand has its forearm;
- one background for the whole sequence (a wall, often a torso, sometimes a table).

The sensor noise of each frame comes from the frame's own generator, as for independent frames,
so the same arguments give the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from a2j.data.synth import hand
from a2j.data.synth.geometry import Capsules
from a2j.data.synth.placement import (
    LABEL_DISTRACTOR,
    SceneGeometry,
    _abs_intrinsics,
    _hand_rotation,
    add_hand_background,
)
from a2j.data.synth.scene import ScenePreset

__all__ = ["PACES", "SequencePlan", "sequence_plan", "place_hand_in_sequence"]

#: pace -> (frames between key poses, spread of the key positions around the anchor as a fraction
#: of the image, largest turn between keys in degrees)
PACES = {"still": (1000, 0.0, 0.0), "slow": (40, 0.08, 25.0), "fast": (12, 0.22, 60.0)}
_MOTION_STREAM = 7_919  # keeps sequence generators apart from the frames' own
_BALL, _LEAVE = 0.3, 0.3  # fractions of sequences with a ball beside the hand / with the hand leaving


@dataclass(frozen=True)
class SequencePlan:
    """What a sequence of ``frames`` frames shows: the ``pace``, key poses (each a joint-angle vector,
    a rotation and a palm position in OpenCV camera mm) every ``key_every`` frames, the hand's ``scale``,
    the frames ``leave`` (start, end) during which the hand is outside the image, and the scene around."""

    pace: str
    frames: int
    key_every: int
    scale: float
    angles: np.ndarray        # (M, 22) fingers (16), thumb (4), wrist (2), degrees
    rotations: Rotation       # M rotations
    palms: np.ndarray         # (M, 3)
    leave: tuple[int, int] | None
    leave_side: float         # -1: out to the left, +1: to the right
    others: Capsules
    planes: tuple


def _sequence_rng(seed: int, split_code: int, sequence: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(split_code), _MOTION_STREAM, int(sequence)])


def _angles(pose: hand.HandPose) -> np.ndarray:
    return np.concatenate([pose.fingers.ravel(), pose.thumb, pose.wrist])


def _pose(angles: np.ndarray) -> hand.HandPose:
    return hand.HandPose(fingers=angles[:16].reshape(4, 4), thumb=angles[16:20], wrist=angles[20:22])


@lru_cache(maxsize=64)
def sequence_plan(p: ScenePreset, seed: int, split_code: int, sequence: int, frames: int) -> SequencePlan:
    """The plan of one sequence (module docstring); cached: every frame of a sequence asks for it."""
    if p.kind != "hand":
        raise ValueError(f"a2j synth --motion renders hand sequences; {p.name} is a body layout")
    rng = _sequence_rng(seed, split_code, sequence)
    intr = _abs_intrinsics(p.intrinsics)
    w, h = p.image_size
    pace = str(rng.choice(list(PACES), p=[0.25, 0.45, 0.30]))
    key_every, spread, turn = PACES[pace]
    keys = frames // key_every + 2
    scale = float(rng.uniform(0.85, 1.15))
    z0 = float(rng.uniform(*p.distance_mm))
    u0, v0 = w / 2 + rng.uniform(-0.15, 0.15) * w, h / 2 + rng.uniform(-0.15, 0.15) * h
    first = hand.sample_hand_pose(rng)
    pts, _ = hand.build_hand(first, scale)
    elbow = pts[hand.point_index("elbow")] - pts[hand.point_index("wrist")]
    base = Rotation.from_matrix(_hand_rotation(rng, elbow / np.linalg.norm(elbow), False))
    angles, rotations, palms = [_angles(first)], [base], []
    for k in range(keys):
        if k:
            angles.append(_angles(hand.sample_hand_pose(rng)) if pace != "still" else angles[0])
            step = Rotation.from_rotvec(np.deg2rad(turn) * rng.uniform(-1, 1) * _unit(rng.normal(size=3)))
            rotations.append(step * rotations[-1])
        u = u0 + rng.uniform(-spread, spread) * w
        v = v0 + rng.uniform(-spread, spread) * h
        z = float(np.clip(z0 * (1 + rng.uniform(-spread, spread)), *p.distance_mm))
        palms.append(np.array([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, z]))
    if pace == "still":  # a hand held still drifts by a few millimetres
        palms = [palms[0] + rng.normal(0.0, 2.0, 3) if k else palms[0] for k in range(keys)]
    palms = np.stack(palms)
    leave = None
    if rng.random() < _LEAVE and frames >= 40:
        start = int(rng.integers(frames // 4, frames // 2))
        leave = (start, start + int(rng.integers(8, 17)))
    side = -1.0 if u0 < w / 2 else 1.0
    # one background for the whole sequence, around every key position of the hand
    reach = np.concatenate([palms + o for o in (np.zeros(3), [0, 0, 120.0], [0, 150.0, 0], [0, -150.0, 0])])
    model = Capsules.build([(q, q, 20.0, 0) for q in reach])
    scene = SceneGeometry(points=reach, model=model)
    if p.background:
        add_hand_background(scene, rng, palms.mean(axis=0), far=float(reach[:, 2].max()))
    if rng.random() < _BALL:  # a ball beside the hand, about at its depth
        offset = np.array([rng.choice([-1.0, 1.0]) * rng.uniform(110.0, 180.0), rng.uniform(-60.0, 60.0),
                           rng.uniform(-40.0, 60.0)])
        centre = palms[0] + offset
        radius = float(rng.uniform(30.0, 50.0))
        scene.others = scene.others.concat(Capsules.build([(centre, centre, radius, LABEL_DISTRACTOR)]))
    return SequencePlan(pace, frames, key_every, scale, np.stack(angles[:keys]), Rotation.concatenate(rotations),
                        palms, leave, side, scene.others, tuple(scene.planes))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _ease(x: float) -> float:
    return x * x * (3.0 - 2.0 * x)


def place_hand_in_sequence(p: ScenePreset, plan: SequencePlan, t: int) -> SceneGeometry:
    """The scene of frame ``t`` of a sequence: the hand between its key poses, the plan's surroundings."""
    k, frac = divmod(t, plan.key_every)
    f = _ease(frac / plan.key_every)
    angles = (1 - f) * plan.angles[k] + f * plan.angles[k + 1]
    rotation = Slerp([0.0, 1.0], plan.rotations[[k, k + 1]])([f])[0].as_matrix()
    palm = (1 - f) * plan.palms[k] + f * plan.palms[k + 1]
    if plan.leave is not None:
        a, b = plan.leave
        ramp = 4.0  # frames to go out (and to come back)
        out = float(np.clip(min(t - a + ramp, b + ramp - t) / ramp, 0.0, 1.0))
        if out > 0:  # sideways out of the image: 1.5 image half-widths at the palm's depth
            intr = _abs_intrinsics(p.intrinsics)
            palm = palm + np.array([plan.leave_side * _ease(out) * 1.5 * (p.image_size[0] / 2) * palm[2] / intr.fx,
                                    0.0, 0.0])
    pts, caps = hand.build_hand(_pose(angles), plan.scale)
    shift = palm - rotation @ pts[hand.point_index("palm")]
    return SceneGeometry(points=pts @ rotation.T + shift, model=caps.transformed(rotation, shift),
                         others=plan.others, planes=list(plan.planes))
