"""A second hand in a frame (``a2j synth --two-hands F``): the user's left hand beside the right one.

The left hand is the hand model mirrored (the plane ``x = palm_x`` of the camera, so every joint
keeps its name and the thumb changes side), drawn with its own pose, orientation and forearm at
about the first hand's depth, 26–34 % of the image width to one side, never over it in the image.
The first hand keeps the dataset's label file; the second one's labels go into a side file
(:data:`a2j.data.readers.base.HANDS_FILE`).

Which frames show it is a draw of its own (seed, split, frame; for ``--motion`` the sequence), so
every other frame keeps its bytes. In a sequence the left hand follows a plan of its own, held
beside the right hand (:func:`second_in_sequence`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from a2j.data.synth import hand
from a2j.data.synth.geometry import Capsules
from a2j.data.synth.motion import place_hand_in_sequence, sequence_plan
from a2j.data.synth.placement import SceneGeometry, _abs_intrinsics, _inside, _project, place_hand
from a2j.data.synth.scene import ScenePreset

__all__ = ["LABEL_LEFT_HAND", "LABEL_LEFT_FOREARM", "has_second", "mirrored", "second_hand",
           "second_in_sequence"]

#: Label-map values of the left hand's pixels (the right hand keeps hand.LABEL_HAND / LABEL_FOREARM).
LABEL_LEFT_HAND, LABEL_LEFT_FOREARM = 4, 5
_STREAM = 6_271      # keeps the two-hand draw apart from the frames' own generators
_SEQUENCE_SHIFT = 10_007  # the left hand's plan is that of sequence s + this, mirrored
_GAP_MM = 30.0       # the two hands' outlines stay at least this far apart across the view


def has_second(p: ScenePreset, seed: int, split_code: int, index: int) -> bool:
    """Whether frame ``index`` (for sequences: sequence ``index``) shows the left hand (a body frame: a
    second person) too."""
    if p.second_fraction <= 0.0:
        return False
    draw = np.random.default_rng([int(seed), int(split_code), _STREAM, int(index)]).random()
    return bool(draw < p.second_fraction)


def mirrored(points: np.ndarray, model: Capsules) -> tuple[np.ndarray, Capsules]:
    """A right hand's points (P, 3) and capsules (OpenCV camera mm) as the left hand in the same place,
    labelled ``LABEL_LEFT_*``."""
    flip = np.diag([-1.0, 1.0, 1.0])
    palm = points[hand.point_index("palm")]
    shift = palm - flip @ palm
    caps = model.transformed(flip, shift)
    label = np.where(caps.label == hand.LABEL_HAND, LABEL_LEFT_HAND,
                     np.where(caps.label == hand.LABEL_FOREARM, LABEL_LEFT_FOREARM, caps.label)).astype(np.int16)
    return points @ flip.T + shift, Capsules(caps.a, caps.b, caps.radius, label)


def _gap(a: Capsules, b: Capsules) -> float:
    """About the distance between two capsule sets' outlines across the view (x, y; depth left out, so
    that neither hand covers the other in the image): their axes sampled at 9 points each (a forearm
    is long), the radii taken off, the least over every pair."""
    t = np.linspace(0.0, 1.0, 9)[:, None, None]
    flat = np.array([1.0, 1.0, 0.0])

    def samples(c: Capsules) -> tuple[np.ndarray, np.ndarray]:
        return (c.a[None] + t * (c.b - c.a)[None]).reshape(-1, 3) * flat, np.tile(c.radius, len(t))

    pa, ra = samples(a)
    pb, rb = samples(b)
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1) - ra[:, None] - rb[None]
    return float(d.min())


def _labelled(points: np.ndarray) -> np.ndarray:
    keep = np.ones(len(points), dtype=bool)
    keep[hand.point_index("elbow")] = False
    return points[keep]


def _offsets(p: ScenePreset, rng: np.random.Generator, palm: np.ndarray, tries: int) -> list[np.ndarray]:
    """Offsets (3,) mm of the left hand from the right one's palm: 26–34 % of the image width at the
    palm's depth (so that both fit in any camera), the side with more room first."""
    intr = _abs_intrinsics(p.intrinsics)
    w, h = p.image_size
    u = palm[0] * intr.fx / palm[2] + intr.cx
    side = -1.0 if u > w / 2 else 1.0
    mm = palm[2] / intr.fx  # mm per pixel at the palm's depth
    return [np.array([(side if k % 2 == 0 else -side) * rng.uniform(0.26, 0.34) * w * mm,
                      rng.uniform(-0.05, 0.05) * h * mm, rng.uniform(-60.0, 60.0)]) for k in range(tries)]


def _place(p: ScenePreset, first: SceneGeometry, points: np.ndarray, model: Capsules,
           offsets: list[np.ndarray]) -> tuple[np.ndarray, Capsules] | None:
    """The left hand (points, capsules) moved by the first offset that keeps it inside the image and
    apart from the first hand, or None."""
    margin = 0.04 * min(p.image_size)
    intr = _abs_intrinsics(p.intrinsics)
    palm = points[hand.point_index("palm")]
    target = first.points[hand.point_index("palm")]
    for off in offsets:
        shift = target + off - palm
        moved = points + shift
        caps = model.transformed(np.eye(3), shift)
        if _inside(_project(_labelled(moved), intr), p.image_size, margin) and _gap(caps, first.model) > _GAP_MM:
            return moved, caps
    return None


def second_hand(p: ScenePreset, first: SceneGeometry, seed: int, split_code: int, index: int
                ) -> tuple[np.ndarray, Capsules] | None:
    """The left hand of an independent frame (points (P, 3), capsules), or None when no place beside
    the first hand fits."""
    rng = np.random.default_rng([int(seed), int(split_code), _STREAM, int(index), 1])
    geo = place_hand(replace(p, background=False), rng)
    points, model = mirrored(geo.points, geo.model)
    return _place(p, first, points, model, _offsets(p, rng, first.points[hand.point_index("palm")], 12))


def second_in_sequence(p: ScenePreset, first: SceneGeometry, seed: int, split_code: int, sequence: int, t: int,
                       frames: int) -> tuple[np.ndarray, Capsules]:
    """The left hand of frame ``t`` of a sequence: its own poses and turns (a plan of its own), held
    beside the right hand -- one offset for the whole sequence plus half of its plan's own motion, so
    that the two move together as two hands in front of a camera do, and moved further out in a frame
    where the two would touch. Drawn in every frame; where it leaves the image its joints are marked
    not visible."""
    plan = sequence_plan(p, int(seed), int(split_code), int(sequence) + _SEQUENCE_SHIFT, int(frames))
    rng = np.random.default_rng([int(seed), int(split_code), _STREAM, int(sequence), 2])
    palm = hand.point_index("palm")
    offset = _offsets(p, rng, first.points[palm], 1)[0]
    geo = place_hand_in_sequence(p, plan, t)
    points, model = mirrored(geo.points, geo.model)
    target = first.points[palm] + offset + 0.5 * (points[palm] - plan.palms[0])
    shift = target - points[palm]
    # never through the right hand: moved further out, in steps, while the two would touch
    out = np.array([np.sign(offset[0]) * 0.04 * p.image_size[0] * first.points[palm][2] / _abs_intrinsics(
        p.intrinsics).fx, 0.0, 0.0])
    for _ in range(12):
        if _gap(model.transformed(np.eye(3), shift), first.model) > _GAP_MM:
            break
        shift = shift + out
    return points + shift, model.transformed(np.eye(3), shift)
