"""A second person in a body frame (``a2j synth --two-people F``): another pose beside the first.

The second person stands on the same floor, seen by the same camera, 0.6-1.4 m to one side of the
first (from above: in any direction) and up to 0.4 m nearer or farther, with a pose, height, girth and
heading of its own. It is kept only where its required joints project inside the image and the two
people's outlines stay apart in the image, so that neither hides the other and each is a region of
its own: a frame where no place fits shows the first person alone. Its parts are labelled
``LABEL_SECOND + part`` in the label map; its labels go into a side file
(:data:`a2j.data.readers.base.PEOPLE_FILE`), the first person keeps the dataset's label files.
Which frames show one is a draw of its own (:func:`a2j.data.synth.second.has_second`).
"""

from __future__ import annotations

import numpy as np

from a2j.data.synth import body
from a2j.data.synth.geometry import Capsules
from a2j.data.synth.placement import (
    SceneGeometry,
    _abs_intrinsics,
    body_in_camera,
    body_in_view,
    body_yaw,
    floor_across,
)
from a2j.data.synth.scene import ScenePreset

__all__ = ["LABEL_SECOND", "second_person"]

#: The second person's body part p is drawn with label LABEL_SECOND + p (ITOP's parts are 0..14).
LABEL_SECOND = 15
_STREAM = 6_271      # the draw of has_second; the placement draws add their own element
_GAP_PX = 8.0        # the two people's image extents stay this far apart
_TRIES = 40


def _extent(caps: Capsules, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(4,) x0, y0, x1, y1 pixels that hold every capsule's end spheres (OpenCV camera mm)."""
    ends = np.concatenate([caps.a, caps.b])
    radius = np.concatenate([caps.radius, caps.radius])
    z = np.maximum(ends[:, 2], 1.0)
    u, v = ends[:, 0] * fx / z + cx, ends[:, 1] * fy / z + cy
    ru, rv = radius * fx / z, radius * fy / z
    return np.array([(u - ru).min(), (v - rv).min(), (u + ru).max(), (v + rv).max()])


def _apart(a: np.ndarray, b: np.ndarray, gap: float = _GAP_PX) -> bool:
    return bool(a[2] + gap <= b[0] or b[2] + gap <= a[0] or a[3] + gap <= b[1] or b[3] + gap <= a[1])


def second_person(p: ScenePreset, first: SceneGeometry, seed: int, split_code: int, index: int
                  ) -> tuple[np.ndarray, Capsules] | None:
    """The second person of frame ``index``: its points (P, 3) and capsules (labels ``LABEL_SECOND +
    part``) in ``first``'s OpenCV camera mm, or None when no place beside the first person fits."""
    if first.camera is None:
        raise ValueError("second_person: the first person's scene has no camera (not a body scene)")
    rng = np.random.default_rng([int(seed), int(split_code), _STREAM, int(index), 1])
    rot_c, cam = first.camera
    intr = _abs_intrinsics(p.intrinsics)
    fixed = (intr.fx, intr.fy, intr.cx, intr.cy)
    taken = _extent(first.model, *fixed)
    pelvis = first.points[body.point_index("pelvis")] @ rot_c + cam  # world
    across = floor_across(first.camera)
    along = np.cross(across, np.array([0.0, 1.0, 0.0]))
    room = 1.0 if (taken[0] + taken[2]) / 2 < p.image_size[0] / 2 else -1.0  # the side with more room first
    for attempt in range(_TRIES):
        pose = body.sample_body_pose(rng)
        height, girth = rng.uniform(0.86, 1.1), rng.uniform(0.85, 1.2)
        yaw = body_yaw(p, rng)
        if p.view == "top":
            turn = rng.uniform(0.0, 2.0 * np.pi)
            direction = np.cos(turn) * across + np.sin(turn) * along
        else:
            direction = (room if attempt % 2 == 0 else -room) * across + rng.uniform(-0.4, 0.4) * along
        pos = np.array([pelvis[0], 0.0, pelvis[2]]) + direction * rng.uniform(600.0, 1400.0)
        points, model = body_in_camera(pose, height, girth, yaw, pos, first.camera)
        if not body_in_view(p, points):
            continue
        if _apart(_extent(model, *fixed), taken):
            return points, Capsules(model.a, model.b, model.radius, (model.label + LABEL_SECOND).astype(np.int16))
    return None
