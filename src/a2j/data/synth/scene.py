"""Scene presets: which model, camera, distances, background and sensor each synthetic
dataset uses. Camera facts (intrinsics, image size, depth unit) come from
:mod:`a2j.data.specs`; only the synthetic choices (how far, what background, how noisy)
live here, as data.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from a2j.camera import Intrinsics
from a2j.data.specs import DatasetSpec, get_spec
from a2j.data.synth.joints import CUSTOM_HAND_NAMES
from a2j.data.synth.sensor import SensorModel

__all__ = ["ScenePreset", "PRESET_NAMES", "preset", "preset_for_spec"]


@dataclass(frozen=True)
class ScenePreset:
    """Everything the generator needs for one synthetic dataset.

    ``distance_mm``: hands — depth of the palm; front/side views — distance of the person;
    top view — height of the camera above the floor."""

    name: str
    kind: Literal["hand", "body"]
    view: Literal["front", "side", "top"]
    joint_set: str
    intrinsics: Intrinsics
    image_size: tuple[int, int]                 # (W, H)
    depth_unit: Literal["mm", "m", "uint8"]
    distance_mm: tuple[float, float]
    sensor: SensorModel
    background: bool = True                     # False: the hand alone (MSRA ships segmented hands)
    uint8_range_mm: float = 4500.0              # 8-bit depth: value = 255 * z / range (unverified for K2HPD)
    invalid_every: int = 0                      # every n-th frame (from frame 1) flagged invalid (ITOP)
    require_all_joints: bool = False            # bodies: keep every labelled joint inside the image
    spec_name: str | None = None                # the a2j.data.specs record, where there is one
    sequence_frames: int = 0                    # > 0: continuous sequences of this many frames (a2j.data.synth.motion)
    empty_fraction: float = 0.0                 # share of frames without the hand / person (a2j.data.synth.frames)
    second_fraction: float = 0.0                # share of frames (sequences) with a left hand / second person (.second)


_HAND_SENSOR = SensorModel(min_range_mm=150.0, max_range_mm=3000.0, noise_mm=0.6, noise_quad=1.5)
_BODY_SENSOR = SensorModel(min_range_mm=400.0, max_range_mm=6000.0, noise_mm=2.0, noise_quad=3.0,
                           edge_jump_mm=80.0, blob_radius_px=4.0)
# Kinect v2 depth intrinsics at half resolution (K2HPD ships 256x212 frames without intrinsics).
_K2HPD_CAMERA = Intrinsics(182.7, 182.7, 128.0, 106.0)
# A RealSense-like camera for the custom layout (fy > 0: image y down).
_CUSTOM_CAMERA = Intrinsics(385.0, 385.0, 320.0, 240.0)

# name -> (spec record or None, synthetic choices)
_PRESETS: dict[str, tuple[str | None, dict]] = {
    "nyu": ("nyu", dict(kind="hand", view="front", joint_set="nyu", distance_mm=(350.0, 900.0),
                        sensor=_HAND_SENSOR)),
    "icvl": ("icvl", dict(kind="hand", view="front", joint_set="icvl", distance_mm=(230.0, 450.0),
                          sensor=_HAND_SENSOR)),
    "msra": ("msra", dict(kind="hand", view="front", joint_set="msra", distance_mm=(220.0, 450.0),
                          sensor=replace(_HAND_SENSOR, blobs=0), background=False)),
    "hands2017": ("hands2017", dict(kind="hand", view="front", joint_set="hands2017", distance_mm=(300.0, 650.0),
                                    sensor=_HAND_SENSOR)),
    "itop-side": ("itop-side", dict(kind="body", view="side", joint_set="itop", distance_mm=(1800.0, 4000.0),
                                    sensor=_BODY_SENSOR, invalid_every=16, require_all_joints=True)),
    "itop-top": ("itop-top", dict(kind="body", view="top", joint_set="itop", distance_mm=(2600.0, 3400.0),
                                  sensor=_BODY_SENSOR, invalid_every=16, require_all_joints=True)),
    "k2hpd": ("k2hpd", dict(kind="body", view="side", joint_set="k2hpd", distance_mm=(2000.0, 4000.0),
                            sensor=replace(_BODY_SENSOR, max_range_mm=4500.0), intrinsics=_K2HPD_CAMERA,
                            require_all_joints=True)),
    "custom-hand": (None, dict(kind="hand", view="front", joint_set="custom-hand", distance_mm=(300.0, 700.0),
                               sensor=_HAND_SENSOR, intrinsics=_CUSTOM_CAMERA, image_size=(640, 480),
                               depth_unit="mm")),
    "custom-body": (None, dict(kind="body", view="side", joint_set="custom-body", distance_mm=(1800.0, 4000.0),
                               sensor=_BODY_SENSOR, intrinsics=_CUSTOM_CAMERA, image_size=(640, 480),
                               depth_unit="mm", require_all_joints=True)),
}
PRESET_NAMES: tuple[str, ...] = tuple(_PRESETS)


def preset(name: str) -> ScenePreset:
    """The preset called ``name`` (a dataset name of :mod:`a2j.data.specs`, or ``custom-hand`` /
    ``custom-body``); ``_`` and ``-`` are interchangeable."""
    key = name.strip().lower().replace("_", "-")
    if key not in _PRESETS:
        raise ValueError(f"no synthetic preset {name!r}; known: {', '.join(_PRESETS)}")
    spec_name, params = _PRESETS[key]
    facts: dict = {}
    if spec_name is not None:
        spec = get_spec(spec_name)
        facts = dict(image_size=spec.image_size, depth_unit=spec.depth_unit, spec_name=spec.name)
        if spec.intrinsics is not None:
            facts["intrinsics"] = spec.intrinsics
    return ScenePreset(name=key, **{**facts, **params})


def preset_for_spec(spec: DatasetSpec) -> ScenePreset:
    """The preset of a dataset record: known datasets by name; any other spec (e.g. the custom
    reader's) whose joints are those of the custom hand or body, with the spec's camera."""
    key = spec.name.strip().lower().replace("_", "-")
    if key in _PRESETS:
        return preset(key)
    if spec.intrinsics is not None and spec.depth_unit in ("mm", "m"):
        if spec.kind == "hand" and tuple(spec.joint_names) == CUSTOM_HAND_NAMES:
            base = preset("custom-hand")
        elif spec.kind == "body" and tuple(spec.joint_names) == get_spec("itop-side").joint_names:
            base = preset("custom-body")
        else:
            base = None
        if base is not None:
            return replace(base, name=key, intrinsics=spec.intrinsics, image_size=tuple(spec.image_size),
                           depth_unit=spec.depth_unit)
    raise ValueError(f"no synthetic model for dataset {spec.name!r}: known presets {', '.join(_PRESETS)}, or a "
                     "custom spec with the joints of the custom hand (21) or of ITOP (15) and intrinsics")
