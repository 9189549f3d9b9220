"""Continuous body sequences (``a2j synth --motion`` on a body layout): a person who stands, steps
and walks about, turns and moves the limbs smoothly over ``N`` frames, seen by one camera.

As for hands (:mod:`a2j.data.synth.motion`), frame ``t`` of sequence ``s`` comes from a plan drawn
from the sequence's own generator:

- a **pace**: still (one pose, a few millimetres of sway: the jitter figure), slow or fast;
- **key poses** every few frames (fewer for a fast pace): joint angles, heading and a place on the
  floor near the first one (where the required joints stay in the image); in between they are eased
  (smoothstep), so nothing jumps;
- in some sequences (of 80 frames or more) the person walks out of the image sideways, over 15 frames,
  stays out for 8–16 and comes back;
- one camera, floor and walls for the whole sequence.

A second person (``--two-people``) follows a plan of its own (its own poses and heading) held
1–2 m to one side of the first (the nearest place where, in the first frame, the two stand 30 px apart
in the image), moving with it, so that the two mostly stay apart in the image as
two people side by side do, and it stays when the first walks out; where it leaves the image or is
hidden its joints are marked not visible.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from a2j.data.synth import body
from a2j.data.synth.geometry import Capsules
from a2j.data.synth.people import LABEL_SECOND, _apart, _extent
from a2j.data.synth.placement import (
    BodyPlacement,
    SceneGeometry,
    _abs_intrinsics,
    body_in_camera,
    body_in_view,
    body_placement,
    body_planes,
    floor_across,
)
from a2j.data.synth.scene import ScenePreset

__all__ = ["BODY_PACES", "BodyPlan", "body_plan", "second_plan", "place_body_in_sequence", "second_person_in_sequence"]

#: pace -> (frames between key poses, spread of the key places on the floor around the first (mm),
#: largest turn between keys (degrees))
BODY_PACES = {"still": (1000, 0.0, 0.0), "slow": (40, 350.0, 30.0), "fast": (15, 900.0, 80.0)}
_STREAM = 8_311   # keeps body sequence generators apart from the frames' own
_LEAVE = 0.25     # the share of sequences in which the person walks out of the image and back
_SECOND_SHIFT = 10_007
_KEY_TRIES = 8
_SEQUENCE_GAP_PX = 30.0  # the two people's image extents at the first frame: room for the limbs to move


@dataclass(frozen=True)
class BodyPlan:
    """What a body sequence of ``frames`` frames shows: the ``pace``, key poses every ``key_every``
    frames (``angles`` (M, 18): spine 3, neck 1, arms 8, legs 6; ``yaws`` (M,) degrees; ``places``
    (M, 3) world floor mm), the person's ``height`` and ``girth``, the ``camera`` (R, C), the
    ``planes`` around, and the frames ``leave`` (start, end) during which it is out of the image."""

    pace: str
    frames: int
    key_every: int
    height: float
    girth: float
    angles: np.ndarray
    yaws: np.ndarray
    places: np.ndarray
    camera: tuple[np.ndarray, np.ndarray]
    planes: tuple
    leave: tuple[int, int] | None
    leave_side: float


def _angles(pose: body.BodyPose) -> np.ndarray:
    return np.concatenate([pose.spine, pose.neck, pose.arms.ravel(), pose.legs.ravel()])


def _pose(a: np.ndarray) -> body.BodyPose:
    return body.BodyPose(spine=a[:3], neck=a[3:4], arms=a[4:12].reshape(2, 4), legs=a[12:18].reshape(2, 3))


def _fits(p: ScenePreset, angles: np.ndarray, yaw: float, place: np.ndarray, height: float, girth: float,
          camera: tuple[np.ndarray, np.ndarray]) -> bool:
    return body_in_view(p, body_in_camera(_pose(angles), height, girth, yaw, place, camera)[0])


def _keys(p: ScenePreset, rng: np.random.Generator, pace: str, frames: int, first: BodyPlacement,
          camera: tuple[np.ndarray, np.ndarray], origin: np.ndarray, along: np.ndarray | None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key angles, yaws and places: each drawn up to ``_KEY_TRIES`` times until the person stays in the
    image (``along``: the places of a person to keep beside, else ``origin`` plus a walk)."""
    key_every, spread, turn = BODY_PACES[pace]
    keys = frames // key_every + 2
    angles, yaws, places = [_angles(first.pose)], [first.yaw], [origin if along is None else along[0] + origin]
    for k in range(1, keys):
        for _ in range(_KEY_TRIES):
            a = _angles(body.sample_body_pose(rng)) if pace != "still" else angles[0]
            yaw = yaws[-1] + (rng.uniform(-turn, turn) if pace != "still" else rng.normal(0.0, 0.5))
            step = np.array([rng.uniform(-spread, spread), 0.0, rng.uniform(-spread, spread)]) if pace != "still" \
                else rng.normal(0.0, 3.0, 3) * np.array([1.0, 0.0, 1.0])
            place = (origin if along is None else along[k] + origin) + step * (0.3 if along is not None else 1.0)
            if _fits(p, a, yaw, place, first.height, first.girth, camera):
                break
        else:  # nothing new fits: hold the last key
            a, yaw, place = angles[-1], yaws[-1], places[-1]
        angles.append(a)
        yaws.append(yaw)
        places.append(place)
    return np.stack(angles), np.array(yaws), np.stack(places)


def _sequence_rng(seed: int, split_code: int, sequence: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(split_code), _STREAM, int(sequence)])


@lru_cache(maxsize=64)
def body_plan(p: ScenePreset, seed: int, split_code: int, sequence: int, frames: int) -> BodyPlan:
    """The plan of one body sequence (module docstring); cached: every frame of a sequence asks for it."""
    rng = _sequence_rng(seed, split_code, sequence)
    pace = str(rng.choice(list(BODY_PACES), p=[0.25, 0.45, 0.30]))
    first = body_placement(p, rng)
    camera = (first.rotation, first.centre)
    planes = tuple(body_planes(p, rng, first))
    angles, yaws, places = _keys(p, rng, pace, frames, first, camera, first.position, None)
    leave = None
    if rng.random() < _LEAVE and frames >= 80:
        start = int(rng.integers(frames // 4, frames // 2))
        leave = (start, start + int(rng.integers(8, 17)))
    side = 1.0 if rng.random() < 0.5 else -1.0
    return BodyPlan(pace, frames, BODY_PACES[pace][0], first.height, first.girth, angles, yaws, places, camera,
                    planes, leave, side)


@lru_cache(maxsize=64)
def second_plan(p: ScenePreset, seed: int, split_code: int, sequence: int, frames: int) -> BodyPlan:
    """The second person's plan: its own poses and heading, held 1–2 m to one side of the first
    (module docstring), moving with the first, with the first's camera and room."""
    lead = body_plan(p, seed, split_code, sequence, frames)
    rng = _sequence_rng(seed, split_code, int(sequence) + _SECOND_SHIFT)
    own = body_placement(p, rng)
    across = floor_across(lead.camera)
    intr = _abs_intrinsics(p.intrinsics)
    fixed = (intr.fx, intr.fy, intr.cx, intr.cy)
    taken = _extent(body_in_camera(_pose(lead.angles[0]), lead.height, lead.girth, lead.yaws[0], lead.places[0],
                                   lead.camera)[1], *fixed)
    sides = (1.0, -1.0) if rng.random() < 0.5 else (-1.0, 1.0)
    offset = sides[0] * across * 1000.0
    # the nearest place to one side where it fits in the image and stands apart from the first person
    for distance, sign in ((d, s) for d in (1000.0, 1200.0, 1400.0, 1700.0, 2000.0) for s in sides):
        here = lead.places[0] + sign * distance * across
        points, model = body_in_camera(own.pose, own.height, own.girth, own.yaw, here, lead.camera)
        if body_in_view(p, points) and _apart(_extent(model, *fixed), taken, _SEQUENCE_GAP_PX):
            offset = sign * distance * across
            break
    placed = replace(own, position=lead.places[0] + offset)
    angles, yaws, places = _keys(p, rng, lead.pace, frames, placed, lead.camera, offset, lead.places)
    return BodyPlan(lead.pace, frames, lead.key_every, own.height, own.girth, angles, yaws, places, lead.camera,
                    lead.planes, None, lead.leave_side)  # it stays in view while the first may walk out


def _ease(x: float) -> float:
    return x * x * (3.0 - 2.0 * x)


def _posed(p: ScenePreset, plan: BodyPlan, t: int) -> tuple[np.ndarray, Capsules]:
    k, frac = divmod(t, plan.key_every)
    f = _ease(frac / plan.key_every)
    angles = (1 - f) * plan.angles[k] + f * plan.angles[k + 1]
    yaw = (1 - f) * plan.yaws[k] + f * plan.yaws[k + 1]
    place = (1 - f) * plan.places[k] + f * plan.places[k + 1]
    if plan.leave is not None:
        a, b = plan.leave
        ramp = 15.0  # frames to walk out (and back): a brisk walk at 30 frames a second
        out = float(np.clip(min(t - a + ramp, b + ramp - t) / ramp, 0.0, 1.0))
        if out > 0:  # sideways out of the image: 1.6 image half-widths at the person's depth
            depth = float((plan.camera[0] @ (place - plan.camera[1]))[2])
            half = p.image_size[0] / 2 * depth / _abs_intrinsics(p.intrinsics).fx
            place = place + plan.leave_side * _ease(out) * 1.6 * half * floor_across(plan.camera)
    return body_in_camera(_pose(angles), plan.height, plan.girth, yaw, place, plan.camera)


def place_body_in_sequence(p: ScenePreset, plan: BodyPlan, t: int) -> SceneGeometry:
    """The scene of frame ``t`` of a body sequence: the person between its key poses, the plan's room."""
    points, model = _posed(p, plan, t)
    return SceneGeometry(points=points, model=model, planes=list(plan.planes), camera=plan.camera)


def second_person_in_sequence(p: ScenePreset, seed: int, split_code: int, sequence: int, t: int, frames: int
                              ) -> tuple[np.ndarray, Capsules]:
    """The second person of frame ``t``: points (P, 3) and capsules labelled ``LABEL_SECOND + part``."""
    points, model = _posed(p, second_plan(p, seed, split_code, sequence, frames), t)
    return points, Capsules(model.a, model.b, model.radius, (model.label + LABEL_SECOND).astype(np.int16))
