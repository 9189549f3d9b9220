"""Random placement of the hand and the body in front of a camera, with background planes.

Scenes are composed in OpenCV camera coordinates (mm; x right, y down, z forward); the
frame generator converts them to a2j's signed-focal convention. Each builder returns a
:class:`SceneGeometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from a2j.camera import Intrinsics
from a2j.data.synth import body, hand
from a2j.data.synth.geometry import Capsules, deg, random_rotation, rot_x, rot_y, rot_z
from a2j.data.synth.joints import joint_set
from a2j.data.synth.scene import ScenePreset

__all__ = ["SceneGeometry", "place_hand", "add_hand_background", "place_body", "BodyPlacement", "body_placement",
           "body_planes", "body_in_camera", "body_in_view", "body_required", "body_yaw", "floor_across",
           "LABEL_BACKGROUND", "LABEL_DISTRACTOR"]

LABEL_BACKGROUND = -1   # walls, floor, table
LABEL_DISTRACTOR = 3    # the person's torso behind a hand


@dataclass
class SceneGeometry:
    """Model points (P, 3), the model's capsules, other capsules and planes ``(point, normal, label)``,
    all in OpenCV camera coordinates (mm); for a body scene ``camera`` (R (3, 3), C (3,)), with
    p_cam = R (p_world - C) in the world of :func:`place_body` (y up, floor y = 0)."""

    points: np.ndarray
    model: Capsules
    others: Capsules = field(default_factory=Capsules.empty)
    planes: list[tuple[np.ndarray, np.ndarray, int]] = field(default_factory=list)
    camera: tuple[np.ndarray, np.ndarray] | None = None


def _abs_intrinsics(intr: Intrinsics) -> Intrinsics:
    return Intrinsics(abs(intr.fx), abs(intr.fy), intr.cx, intr.cy)


def _project(points: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(N, 2) pixels of OpenCV-frame points (N, 3); behind the camera -> far outside."""
    z = np.where(points[:, 2] > 1.0, points[:, 2], np.nan)
    uv = np.stack([points[:, 0] * intr.fx / z + intr.cx, points[:, 1] * intr.fy / z + intr.cy], axis=1)
    return np.nan_to_num(uv, nan=-1e9)


def _inside(uv: np.ndarray, size: tuple[int, int], margin: float) -> bool:
    w, h = size
    return bool(np.all((uv[:, 0] >= margin) & (uv[:, 0] <= w - 1 - margin)
                       & (uv[:, 1] >= margin) & (uv[:, 1] <= h - 1 - margin)))


# Hand frame -> camera for a hand with fingers up and palm towards the camera (x stays x).
_HAND_FACING = np.diag([1.0, -1.0, -1.0])


def _hand_rotation(rng: np.random.Generator, elbow_dir: np.ndarray, full: bool) -> np.ndarray:
    """A hand orientation whose forearm does not point at the camera (the arm comes from the body).

    Default: fingers up within ±100° in the image, any turn about the finger axis, ±50° tilt;
    ``full``: any rotation."""
    r = np.eye(3)
    for _ in range(100):
        if full:
            r = random_rotation(rng)
        else:
            r = (rot_z(deg(rng.uniform(-100, 100))) @ _HAND_FACING
                 @ rot_y(deg(rng.uniform(-180, 180))) @ rot_x(deg(rng.uniform(-50, 50))))
        if (r @ elbow_dir)[2] > -0.25:
            break
    return r


def place_hand(preset: ScenePreset, rng: np.random.Generator, extended: tuple[bool, ...] | None = None,
               full_rotation: bool = False) -> SceneGeometry:
    """A random hand pose at a random position, orientation and distance, with background."""
    intr = _abs_intrinsics(preset.intrinsics)
    w, h = preset.image_size
    pose = hand.sample_hand_pose(rng, extended)
    scale = rng.uniform(0.85, 1.15)
    pts, caps = hand.build_hand(pose, scale)
    elbow = pts[hand.point_index("elbow")] - pts[hand.point_index("wrist")]
    rot = _hand_rotation(rng, elbow / np.linalg.norm(elbow), full_rotation)
    palm = pts[hand.point_index("palm")]
    labelled = np.ones(len(pts), dtype=bool)
    labelled[hand.point_index("elbow")] = False
    z = rng.uniform(*preset.distance_mm)
    margin = 0.04 * min(w, h)
    centre = np.array([0.0, 0.0, z])
    for attempt in range(30):
        spread = 0.3 if attempt < 20 else 0.05   # fall back towards the image centre
        u = w / 2 + rng.uniform(-spread, spread) * w
        v = h / 2 + rng.uniform(-spread, spread) * h
        centre = np.array([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, z])
        world = (pts - palm) @ rot.T + centre
        if _inside(_project(world[labelled], intr), (w, h), margin):
            break
    shift = centre - rot @ palm
    points = pts @ rot.T + shift
    model = caps.transformed(rot, shift)
    scene = SceneGeometry(points=points, model=model)
    if preset.background:
        add_hand_background(scene, rng, centre, far=float(points[labelled, 2].max()))
    return scene


def add_hand_background(scene: SceneGeometry, rng: np.random.Generator, centre: np.ndarray, *, far: float) -> None:
    """A hand's surroundings, drawn from ``rng``: a wall behind ``far`` (mm), often the person's torso,
    sometimes a table under the hand (``scene.points``, ``scene.model``: the hand placed)."""
    points, model = scene.points, scene.model
    if rng.random() < 0.9:  # a wall behind, slightly turned
        normal = rot_x(deg(rng.uniform(-25, 25))) @ rot_y(deg(rng.uniform(-25, 25))) @ np.array([0.0, 0.0, -1.0])
        wall = np.array([centre[0], centre[1], far + rng.uniform(200.0, 900.0)])
        scene.planes.append((wall, normal, LABEL_BACKGROUND))
    if rng.random() < 0.5:  # the person's torso behind the hand
        tx = centre[0] + rng.uniform(-150, 150)
        tz = far + rng.uniform(150.0, 400.0)
        radius = rng.uniform(130.0, 180.0)
        scene.others = scene.others.concat(Capsules.build(
            [(np.array([tx, centre[1] - 300.0, tz + radius]), np.array([tx, centre[1] + 700.0, tz + radius]),
              radius, LABEL_DISTRACTOR)]))
    if rng.random() < 0.35:  # a table under the hand (its up normal points to -y in OpenCV axes)
        normal = rot_x(deg(rng.uniform(-20, 20))) @ np.array([0.0, -1.0, 0.0])
        lowest = float((points @ normal).min()) - float(model.radius.max()) - rng.uniform(40.0, 250.0)
        if lowest < -50.0:  # only below the camera: a plane between camera and hand would hide it
            scene.planes.append((lowest * normal, normal, LABEL_BACKGROUND))


# World (x, y up, z) -> OpenCV camera axes for a ceiling camera looking down.
_TOP_BASE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_REQUIRED = ("head", "neck", "spine", "pelvis")
_BODY_DRAWS = 20  # poses tried before a frame keeps one that does not fit


def _look_at(cam: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """OpenCV camera axes (rows, (3, 3)) at ``cam`` looking at ``target``, world y up, then rolled."""
    z = target - cam
    z /= np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    return rot_z(roll) @ np.stack([x, np.cross(z, x), z])


def _body_camera(preset: ScenePreset, rng: np.random.Generator, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), camera centre C (3,)) with p_cam = R (p_world - C), world y up, floor y = 0.

    Top view: a ceiling camera looking down; otherwise a camera 0.8-1.6 m high aimed near ``target``."""
    if preset.view == "top":
        rot = rot_z(deg(rng.uniform(-180, 180))) @ rot_x(deg(rng.uniform(-8, 8))) @ _TOP_BASE
        return rot, np.array([0.0, rng.uniform(*preset.distance_mm), 0.0])
    cam = np.array([0.0, rng.uniform(800.0, 1600.0), 0.0])
    aim = target + rng.normal(0.0, 120.0, 3)
    return _look_at(cam, aim, deg(rng.uniform(-3, 3))), cam


def body_required(preset: ScenePreset) -> list[int]:
    """The body points that must project inside the image: every labelled one with
    ``preset.require_all_joints``, else head, neck, spine and pelvis."""
    if preset.require_all_joints:
        return list(np.flatnonzero(joint_set(preset.joint_set).weights.any(axis=0)))
    return [body.point_index(n) for n in _REQUIRED]


def body_in_view(preset: ScenePreset, points: np.ndarray) -> bool:
    """Whether a body's required points (:func:`body_required`; ``points`` (P, 3) OpenCV camera mm)
    project inside the image, 2 px from its edges."""
    uv = _project(points[body_required(preset)], _abs_intrinsics(preset.intrinsics))
    return _inside(uv, preset.image_size, 2.0)


def floor_across(camera: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(3,) the image's x axis laid on the floor (world, unit) of ``camera`` (R, C)."""
    v = camera[0][0] * np.array([1.0, 0.0, 1.0])
    return v / max(float(np.linalg.norm(v)), 1e-9)


def body_yaw(preset: ScenePreset, rng: np.random.Generator) -> float:
    """A person's heading (degrees about the world's up axis): any from above or in a fifth of the
    frames, else facing the camera within about ±35°."""
    return float(rng.uniform(-180, 180) if (preset.view == "top" or rng.random() < 0.2) else 180.0 + rng.normal(0, 35))


@dataclass
class BodyPlacement:
    """Where :func:`place_body` put a person: ``pose``, ``height`` and ``girth`` (``build_body``'s
    scales), heading ``yaw`` (degrees), floor ``position`` (world mm), the camera (``rotation``,
    ``centre``: p_cam = R (p_world - C)) and the ``distance`` drawn for it."""

    pose: body.BodyPose
    height: float
    girth: float
    yaw: float
    position: np.ndarray
    rotation: np.ndarray
    centre: np.ndarray
    distance: float


def body_in_camera(pose: body.BodyPose, height: float, girth: float, yaw: float, position: np.ndarray,
                   camera: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, Capsules]:
    """A posed body's points (P, 3) and capsules in OpenCV camera mm: built, turned by ``yaw`` about the
    world's up axis, stood at ``position`` on the floor and seen by ``camera`` (R, C)."""
    rot_c, cam = camera
    pts, caps = body.build_body(pose, height_scale=height, girth=girth)
    r_body = rot_y(deg(yaw))
    points = (pts @ r_body.T + position - cam) @ rot_c.T
    return points, caps.transformed(r_body, position).transformed(np.eye(3), -cam).transformed(rot_c, np.zeros(3))


def body_placement(preset: ScenePreset, rng: np.random.Generator) -> BodyPlacement:
    """A random body pose on the floor and a camera that sees it, seen from the front/side or from above.

    The required joints (all labelled ones with ``preset.require_all_joints``) must project inside
    the image: up to 40 positions are tried per drawn pose, distance and heading, and when none
    fits (a near person or outstretched arms) a new pose is drawn, up to ``_BODY_DRAWS`` times."""
    top = preset.view == "top"
    pos = np.zeros(3)
    rot_c, cam = np.eye(3), np.zeros(3)
    for _ in range(_BODY_DRAWS):
        pose = body.sample_body_pose(rng)
        height, girth = rng.uniform(0.86, 1.1), rng.uniform(0.85, 1.2)
        pts, _ = body.build_body(pose, height_scale=height, girth=girth)
        yaw = body_yaw(preset, rng)
        r_body = rot_y(deg(yaw))
        dist = rng.uniform(*preset.distance_mm)
        fits = False
        for attempt in range(40):
            spread = 1.0 if attempt < 30 else 0.2
            if top:
                pos = np.array([rng.uniform(-450, 450), 0.0, rng.uniform(-450, 450)]) * spread
            else:
                pos = np.array([rng.uniform(-0.3, 0.3) * dist * spread, 0.0, dist])
            rot_c, cam = _body_camera(preset, rng, pts[body.point_index("spine")] @ r_body.T + pos)
            fits = body_in_view(preset, (pts @ r_body.T + pos - cam) @ rot_c.T)
            if fits:
                break
        if fits:
            break
    return BodyPlacement(pose, float(height), float(girth), float(yaw), pos, rot_c, cam, float(dist))


def body_planes(preset: ScenePreset, rng: np.random.Generator, placed: BodyPlacement
                ) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The floor, a wall behind (side views) and sometimes one to the side, in the camera's frame."""
    rot_c, cam = placed.rotation, placed.centre
    planes = []

    def plane(point_w: np.ndarray, normal_w: np.ndarray) -> None:
        planes.append((rot_c @ (point_w - cam), rot_c @ normal_w, LABEL_BACKGROUND))

    plane(np.zeros(3), np.array([0.0, 1.0, 0.0]))  # floor
    if preset.view != "top":
        back = rot_y(deg(rng.uniform(-25, 25))) @ np.array([0.0, 0.0, -1.0])
        plane(np.array([0.0, 0.0, placed.distance + rng.uniform(600.0, 2500.0)]), back)
    if rng.random() < 0.35:
        side = 1.0 if rng.random() < 0.5 else -1.0
        plane(np.array([side * rng.uniform(1500.0, 3000.0), 0.0, 0.0]), np.array([-side, 0.0, 0.0]))
    return planes


def place_body(preset: ScenePreset, rng: np.random.Generator) -> SceneGeometry:
    """A random body pose on the floor, seen from the front/side or from above, with walls
    (:func:`body_placement`, :func:`body_planes`)."""
    placed = body_placement(preset, rng)
    camera = (placed.rotation, placed.centre)
    points, model = body_in_camera(placed.pose, placed.height, placed.girth, placed.yaw, placed.position, camera)
    return SceneGeometry(points=points, model=model, planes=body_planes(preset, rng, placed), camera=camera)
