"""One synthetic frame: place the model, render the depth map, add sensor effects, and
compute the labels (joints, visibility, hand centre or body box) in the dataset's units."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from a2j.camera import uvd_to_xyz, xyz_to_uvd
from a2j.data.specs import DatasetSpec
from a2j.data.synth import body, hand
from a2j.data.synth.body_motion import body_plan, place_body_in_sequence, second_person_in_sequence
from a2j.data.synth.geometry import Capsules, random_rotation
from a2j.data.synth.joints import joint_set
from a2j.data.synth.motion import place_hand_in_sequence, sequence_plan
from a2j.data.synth.people import LABEL_SECOND, second_person
from a2j.data.synth.placement import LABEL_BACKGROUND, LABEL_DISTRACTOR, SceneGeometry, place_body, place_hand
from a2j.data.synth.render import DepthCanvas
from a2j.data.synth.scene import ScenePreset, preset, preset_for_spec
from a2j.data.synth.second import LABEL_LEFT_HAND, has_second, second_hand, second_in_sequence
from a2j.data.synth.sensor import apply_sensor

__all__ = ["SynthFrame", "OtherLabels", "render_frame", "synth_frame", "render_hand_frame", "render_body_frame",
           "frame_rng", "is_empty_frame", "SPLIT_CODES", "EMPTY_SCENES"]

SPLIT_CODES = {"train": 0, "test": 1}
_VISIBLE_TOLERANCE_MM = {"hand": 10.0, "body": 60.0}
_EMPTY_STREAM = 4_801  # keeps the empty-frame draw apart from the frames' own generators
#: What an empty frame shows where the hand (person) would be, and how often: the confusers a
#: depth hand detector meets (a forearm whose hand is out of view, a ball, a box), or the scene alone.
EMPTY_SCENES = {"hand": {"forearm": 0.3, "ball": 0.25, "box": 0.25, "scene": 0.2},
                "body": {"box": 0.5, "scene": 0.5}}


@dataclass
class OtherLabels:
    """Another hand (``a2j synth --two-hands``) or person (``--two-people``) of a frame, in the frame's
    label units: ``joints_uvd`` (K, 3; K, 2 for 8-bit 2D data), ``joints_xyz`` (K, 3), ``visible`` (K,);
    a hand's ``center`` (3,) u, v, d of its pixels and ``handedness``; a person's ``box`` (4,)."""

    joints_uvd: np.ndarray
    joints_xyz: np.ndarray
    visible: np.ndarray
    center: np.ndarray | None = None
    box: np.ndarray | None = None
    handedness: str | None = None


@dataclass
class SynthFrame:
    """A rendered frame and its labels, in the preset's units.

    - ``depth`` (H, W) float32: the sensor's reading (``depth_unit``; 0 = no measurement);
    - ``surface`` (H, W) float32: the noise-free rendered depth, 0 where no surface was hit;
    - ``label`` (H, W) int16: -1 background; hands 1 hand, 2 forearm, 3 torso behind;
      bodies the ITOP part index 0..14 (a second person's ``LABEL_SECOND`` + part);
    - ``joints_uvd`` (K, 3) u, v px and d (K, 2 for 8-bit 2D data); ``joints_xyz`` (K, 3)
      camera coordinates (m for metre datasets, mm otherwise); ``points_xyz`` (P, 3) all model points;
    - ``visible`` (K,) bool: inside the image and not hidden behind another surface;
    - ``center`` (3,) u, v, d of the hand pixels' centre of mass (hands); ``box`` (4,)
      x0, y0, x1, y1 (end-exclusive) of the person's pixels (bodies);
    - ``valid``: False for frames flagged invalid (their labels are deliberately wrong);
    - ``present``: False for an empty frame (``a2j synth --empty-frames``): the hand (person) was placed
      but not drawn, so its labels are those of an unseen model, and ``visible`` is all False;
    - ``second``: the left hand's labels in a frame that shows one (``a2j synth --two-hands``; the
      labels above are the right hand's), or the second person's (``--two-people``)."""

    depth: np.ndarray
    surface: np.ndarray
    label: np.ndarray
    joints_uvd: np.ndarray
    joints_xyz: np.ndarray
    points_xyz: np.ndarray
    visible: np.ndarray
    center: np.ndarray | None
    box: np.ndarray | None
    valid: bool = True
    present: bool = True
    second: OtherLabels | None = None


def _unit_scale(p: ScenePreset) -> float:
    """Factor from mm to the frame's xyz / depth unit."""
    return 1e-3 if p.depth_unit == "m" else 1.0


def _encode_depth(depth_mm: np.ndarray, p: ScenePreset) -> np.ndarray:
    """(H, W) mm (0 or inf = none) -> (H, W) float32 in the preset's depth unit."""
    d = np.where(np.isfinite(depth_mm), depth_mm, 0.0)
    if p.depth_unit == "uint8":
        code = np.clip(np.round(d * 255.0 / p.uint8_range_mm), 1, 255)
        return np.where(d > 0, code, 0.0).astype(np.float32)
    return (d * _unit_scale(p)).astype(np.float32)


def frame_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The generator of frame ``index`` of ``split``: frames do not depend on how many are made."""
    return np.random.default_rng([int(seed), SPLIT_CODES[split], int(index)])


def is_empty_frame(p: ScenePreset, seed: int, split: str, index: int) -> bool:
    """Whether frame ``index`` of ``split`` is an empty frame: a draw of its own, so the other frames
    keep their bytes, and a larger ``p.empty_fraction`` only adds empty frames."""
    if p.empty_fraction <= 0.0:
        return False
    draw = np.random.default_rng([int(seed), SPLIT_CODES[split], _EMPTY_STREAM, int(index)]).random()
    return bool(draw < p.empty_fraction)


def _confuser(p: ScenePreset, geo: SceneGeometry, rng: np.random.Generator) -> Capsules:
    """What an empty frame draws in place of the model (``EMPTY_SCENES``), in OpenCV camera mm."""
    kinds = EMPTY_SCENES[p.kind]
    what = str(rng.choice(list(kinds), p=list(kinds.values())))
    if p.kind == "hand":
        at = geo.points[hand.point_index("palm")]
        size, label = 1.0, LABEL_DISTRACTOR
    else:  # where the person would stand, at hip height
        at = geo.points.mean(axis=0)
        size, label = 4.0, LABEL_BACKGROUND
    if what == "forearm":  # the arm alone: its hand is hidden or out of view
        keep = geo.model.label == hand.LABEL_FOREARM
        return Capsules(geo.model.a[keep], geo.model.b[keep], geo.model.radius[keep], geo.model.label[keep])
    if what == "ball":
        return Capsules.build([(at, at, float(rng.uniform(35.0, 70.0)), label)])
    if what == "box":  # a rounded block of parallel bars, 120-200 mm wide (x4 for a body scene)
        width, radius = rng.uniform(120.0, 200.0) * size, rng.uniform(25.0, 40.0) * size
        axis = random_rotation(rng)
        bars = []
        for k in range(4):
            offset = axis @ np.array([0.0, (k - 1.5) * radius * 1.2, 0.0])
            half = axis @ np.array([width / 2, 0.0, 0.0])
            bars.append((at + offset - half, at + offset + half, radius, label))
        return Capsules.build(bars)
    return Capsules.empty()


def render_frame(p: ScenePreset, rng: np.random.Generator, *, extended: tuple[bool, ...] | None = None,
                 full_rotation: bool = False, cull: bool = True, geometry: SceneGeometry | None = None,
                 empty: bool = False, second: tuple[np.ndarray, Capsules] | None = None) -> SynthFrame:
    """Render one random frame of preset ``p``. ``extended`` (5 bools, thumb first) fixes which
    fingers are open; ``full_rotation`` lets a hand take any orientation; ``cull=False`` renders
    without bounding boxes (same frame, slower; the benchmark's baseline); ``geometry``: the scene
    to render instead of a random one (a frame of a sequence); ``empty``: the model is placed but
    not drawn, and a confuser (``EMPTY_SCENES``) takes its place; ``second``: the left hand's points
    and capsules (:mod:`a2j.data.synth.second`), drawn beside the model and labelled in ``.second``."""
    if geometry is not None:
        geo = geometry
        radii = (hand.POINT_RADII * 1.15) if p.kind == "hand" else (body.POINT_RADII * 1.2)
    elif p.kind == "hand":
        geo = place_hand(p, rng, extended=extended, full_rotation=full_rotation)
        radii = hand.POINT_RADII * 1.15
    else:
        geo = place_body(p, rng)
        radii = body.POINT_RADII * 1.2
    intr = p.intrinsics
    flip = np.array([np.sign(intr.fx), np.sign(intr.fy), 1.0])  # OpenCV axes -> a2j's signed focal lengths
    canvas = DepthCanvas(intr, p.image_size)
    for point, normal, lab in geo.planes:
        canvas.draw_plane(point * flip, normal * flip, lab, max_depth=2.0 * p.sensor.max_range_mm)
    canvas.draw_capsules(geo.others.scaled_axes(flip), cull)
    canvas.draw_capsules((_confuser(p, geo, rng) if empty else geo.model).scaled_axes(flip), cull)
    if second is not None:
        canvas.draw_capsules(second[1].scaled_axes(flip), cull)
    noisy_mm = apply_sensor(canvas.depth, p.sensor, rng)

    points = geo.points * flip
    js = joint_set(p.joint_set)
    w, h = p.image_size

    def labels(points: np.ndarray, label: int) -> tuple[np.ndarray, ...]:
        joints = js.apply(points)
        uvd = xyz_to_uvd(joints, intr)
        ui, vi = np.round(uvd[:, 0]).astype(int), np.round(uvd[:, 1]).astype(int)
        inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
        surf = canvas.depth[np.clip(vi, 0, h - 1), np.clip(ui, 0, w - 1)]
        visible = inside & (surf >= uvd[:, 2] - js.weights @ radii - _VISIBLE_TOLERANCE_MM[p.kind])
        if p.kind != "hand":
            return joints, uvd, visible, None
        rows, cols = np.nonzero((canvas.label == label) & (noisy_mm > 0))
        if len(rows):
            pix = np.stack([cols, rows, noisy_mm[rows, cols]], axis=1)
            return joints, uvd, visible, xyz_to_uvd(uvd_to_xyz(pix, intr).mean(axis=0), intr)
        return joints, uvd, visible, xyz_to_uvd(points[hand.point_index("palm")], intr)

    joints, uvd, visible, center = labels(points, hand.LABEL_HAND)
    visible &= not empty
    box = None
    s = _unit_scale(p)
    scaled = np.array([1.0, 1.0, s])
    other = None

    def pixel_box(mask: np.ndarray) -> np.ndarray:
        rows, cols = np.nonzero(mask & (noisy_mm > 0))
        if len(rows):
            return np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], dtype=np.float64)
        return np.array([0.0, 0.0, w, h])

    if second is not None and p.kind == "hand":
        j2, uvd2, visible2, center2 = labels(second[0] * flip, LABEL_LEFT_HAND)
        other = OtherLabels(joints_uvd=uvd2 * scaled, joints_xyz=j2 * s, visible=visible2, center=center2 * scaled,
                            handedness="left")
    elif second is not None:
        j2, uvd2, visible2, _ = labels(second[0] * flip, LABEL_SECOND)
        other = OtherLabels(joints_uvd=uvd2[:, :2].copy() if p.depth_unit == "uint8" else uvd2 * scaled,
                            joints_xyz=j2 * s, visible=visible2, box=pixel_box(canvas.label >= LABEL_SECOND))
    if p.kind != "hand":
        box = pixel_box((canvas.label >= 0) & (canvas.label < LABEL_SECOND))

    joints_uvd = uvd.copy()
    if p.depth_unit == "uint8":
        joints_uvd = uvd[:, :2].copy()   # 2D labels only
    else:
        joints_uvd[:, 2] *= s
    if center is not None:
        center = center * np.array([1.0, 1.0, s])
    return SynthFrame(
        depth=_encode_depth(noisy_mm, p), surface=_encode_depth(canvas.depth, p), label=canvas.label,
        joints_uvd=joints_uvd, joints_xyz=joints * s, points_xyz=points * s, visible=visible,
        center=center, box=box, present=not empty, second=other,
    )


def synth_frame(p: ScenePreset, seed: int, split: str, index: int, **hints) -> SynthFrame:
    """Frame ``index`` of ``split`` for ``seed`` (deterministic); ``hints`` go to :func:`render_frame`.

    With ``p.invalid_every = n``, frames ``index % n == 1`` are flagged invalid and their labels
    are displaced by ~0.3 m, as badly annotated frames are in ITOP."""
    rng = frame_rng(seed, split, index)
    code = SPLIT_CODES[split]
    empty = is_empty_frame(p, seed, split, index)
    if empty:
        hints = {**hints, "empty": True}
    if p.sequence_frames:
        sequence, t = divmod(int(index), int(p.sequence_frames))
        n = int(p.sequence_frames)
        if p.kind == "hand":
            hints = {**hints, "geometry": place_hand_in_sequence(p, sequence_plan(p, int(seed), code, sequence, n), t)}
            if has_second(p, seed, code, sequence):
                hints["second"] = second_in_sequence(p, hints["geometry"], seed, code, sequence, t, n)
        else:
            hints = {**hints, "geometry": place_body_in_sequence(p, body_plan(p, int(seed), code, sequence, n), t)}
            if has_second(p, seed, code, sequence):
                hints["second"] = second_person_in_sequence(p, int(seed), code, sequence, t, n)
    elif p.kind == "hand" and not empty and has_second(p, seed, code, index):
        # the first hand placed as render_frame would place it (same draws), then the left one beside it
        geo = place_hand(p, rng, extended=hints.pop("extended", None), full_rotation=hints.pop("full_rotation", False))
        hints = {**hints, "geometry": geo, "second": second_hand(p, geo, seed, code, index)}
    elif p.kind == "body" and not empty and has_second(p, seed, code, index):
        geo = place_body(p, rng)  # as render_frame would place it, then the second person beside it
        hints = {**hints, "geometry": geo, "second": second_person(p, geo, seed, code, index)}
    frame = render_frame(p, rng, **hints)
    if p.invalid_every and index % p.invalid_every == 1 and not p.sequence_frames:  # a sequence has no gaps
        frame.valid = False
        frame.joints_xyz = frame.joints_xyz + rng.normal(0.0, 300.0, frame.joints_xyz.shape) * _unit_scale(p)
        uvd = xyz_to_uvd(frame.joints_xyz, p.intrinsics)
        frame.joints_uvd = uvd[:, : frame.joints_uvd.shape[1]]
        frame.visible = np.zeros_like(frame.visible)
    return frame


def render_hand_frame(spec: DatasetSpec | str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random hand frame of a hand dataset: depth (H, W) float32 in ``spec.depth_unit``,
    joints_uvd (K, 3) and joints_xyz (K, 3) in the dataset's joint order."""
    p = preset(spec) if isinstance(spec, str) else preset_for_spec(spec)
    if p.kind != "hand":
        raise ValueError(f"render_hand_frame: {p.name!r} is a body dataset; use render_body_frame")
    f = render_frame(p, rng)
    return f.depth, f.joints_uvd, f.joints_xyz


def render_body_frame(spec: DatasetSpec | str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random body frame: depth (H, W) float32 in ``spec.depth_unit``, joints_uvd (K, 3) — (K, 2)
    for 8-bit 2D data — and joints_xyz (K, 3) (m for ITOP)."""
    p = preset(spec) if isinstance(spec, str) else preset_for_spec(spec)
    if p.kind != "body":
        raise ValueError(f"render_body_frame: {p.name!r} is a hand dataset; use render_hand_frame")
    f = render_frame(p, rng)
    return f.depth, f.joints_uvd, f.joints_xyz
