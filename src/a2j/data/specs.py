"""Dataset facts, as data: joints, skeletons, intrinsics, crop sizes, normalisation.

Every other module reads these records instead of branching on a dataset name.
Numbers come from ``shared/spec/A2J.md`` §5 (the authors' test code) and
``shared/spec/datasets.md``; where a value is not published it says so.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

from a2j.camera import Intrinsics

__all__ = ["DatasetSpec", "DATASETS", "MM_PER_UNIT", "get_spec", "dataset_names", "spec_to_dict", "spec_from_dict"]

# Millimetres per unit of the metric depth units (``DatasetSpec.depth_unit``; "uint8" levels have none).
MM_PER_UNIT = {"mm": 1.0, "m": 1000.0}


@dataclass(frozen=True)
class DatasetSpec:
    name: str                             # canonical key, e.g. "itop-side"
    kind: Literal["hand", "body"]         # hands: 3D centre + cube crop; bodies: 2D box crop
    joint_names: tuple[str, ...]
    skeleton: tuple[tuple[int, int], ...]  # edges (0-based) for drawing
    image_size: tuple[int, int]           # (W, H) of the native depth frames
    intrinsics: Intrinsics | None         # None: 2D-only data (K2HPD)
    depth_unit: Literal["mm", "m", "uint8"]  # unit of the depth map and of label d
    input_size: int                       # square crop fed to the network (176 hands, 288 bodies)
    mean: float                           # crop normalisation (x - mean) / std, in depth_unit
    std: float
    # Hands: half-size of the crop cube in mm (in-plane and depth), as in the authors' test code.
    cube_xy: float | None = None
    cube_depth: float | None = None
    # Depth target T_d = depth_scale * (Z - theta): hands 1 * (Z - centre depth) in mm,
    # bodies 50 * Z with Z in metres (paper §3.2). theta is the centre depth for hands, 0 for bodies.
    depth_scale: float = 1.0
    is_2d: bool = False                   # no depth labels: the depth branch is removed
    # ITOP reports mAP per left/right pair; tuples of joint indices grouped under a name.
    joint_groups: tuple[tuple[str, tuple[int, ...]], ...] = field(default=())
    # ITOP's "10 cm rule": a joint counts as detected when its 3D error is below this (mm).
    map_threshold_mm: float | None = None
    # K2HPD's PDJ torso diameter: distance between the mean of the first joint group and the
    # mean of the second (0-based), measured on the ground truth of each frame.
    pdj_torso: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    notes: str = ""
    # Bodies: margin (pixels) added around the joints' extent when a box prior comes from labels.
    # K2HPD: the authors' training boxes are exactly joints +/- 15 px; ITOP: same value, unverified.
    box_margin: float | None = None
    # Label files holding more joints than the protocol (NYU: 36): their names and skeleton, and
    # the index of each protocol joint (``joint_names``) among them. Empty: the labels hold K joints.
    all_joint_names: tuple[str, ...] = ()
    all_skeleton: tuple[tuple[int, int], ...] = ()
    joint_subset: tuple[int, ...] = ()
    # False where ``mean``/``std`` are placeholders (no published crop statistics): training then
    # computes them from its own training frames and stores them (``a2j.training.normalise``).
    stats_published: bool = True
    # Cross-validation protocol: the reader option that names the held-out fold, and the number of
    # folds (MSRA: leave one of 9 subjects out, ``test_subject=0..8``); None: one fixed test split.
    folds: tuple[str, int] | None = None
    # How the dataset's files store depth where the unit does not say it (MSRA's .bin: float32 mm);
    # None: 16-bit PNG millimetres, ITOP's float16 metres, 8-bit levels. Packs keep this type.
    depth_storage: Literal["uint16", "float16", "float32", "uint8"] | None = None

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)


# --------------------------------------------------------------------------- hands
_NYU_JOINTS = (
    "pinky tip", "pinky mid", "ring tip", "ring mid", "middle tip", "middle mid",
    "index tip", "index mid", "thumb tip", "thumb mid", "thumb root", "wrist back",
    "wrist", "palm",
)
# The 36 joints of NYU's joint_data.mat, in file order (the dataset's README): per finger
# (F1 pinky, F2 ring, F3 middle, F4 index, TH thumb) tip to base, A = bone neck, B = bone base;
# then PALM_1..6 (outer wrist, inner wrist, inner palm, outer palm, palm middle, wrist middle).
_NYU_FINGERS = ("F1", "F2", "F3", "F4", "TH")
_NYU_ALL_JOINTS = tuple(
    f"{f}_{k}_{c}" for f in _NYU_FINGERS for k in ("KNU3", "KNU2", "KNU1") for c in ("A", "B")
) + tuple(f"PALM_{i}" for i in range(1, 7))
_NYU_ALL_EDGES = tuple(e for f in range(5) for e in ((6 * f + i, 6 * f + i + 1) for i in range(5))) + tuple(
    (6 * f + 5, 35) for f in range(5)
)
_NYU_SUBSET = (0, 3, 6, 9, 12, 15, 18, 21, 24, 25, 27, 30, 31, 32)
_NYU_EDGES = ((13, 1), (1, 0), (13, 3), (3, 2), (13, 5), (5, 4), (13, 7), (7, 6),
              (13, 10), (10, 9), (9, 8), (13, 11), (13, 12))

_FINGERS_ICVL = ("thumb", "index", "middle", "ring", "pinky")
_ICVL_JOINTS = ("palm",) + tuple(f"{f} {p}" for f in _FINGERS_ICVL for p in ("root", "mid", "tip"))
_ICVL_EDGES = tuple(e for f in range(5) for e in ((0, 1 + 3 * f), (1 + 3 * f, 2 + 3 * f), (2 + 3 * f, 3 + 3 * f)))

_FINGERS_MSRA = ("index", "middle", "ring", "little", "thumb")
_MSRA_JOINTS = ("wrist",) + tuple(f"{f} {p}" for f in _FINGERS_MSRA for p in ("mcp", "pip", "dip", "tip"))
_MSRA_EDGES = tuple(
    e for f in range(5) for e in ((0, 1 + 4 * f), *((i, i + 1) for i in range(1 + 4 * f, 4 + 4 * f)))
)

# BigHand order (unverified upstream): wrist; MCP of thumb..pinky; then PIP, DIP, TIP per finger.
_FINGERS_BH = ("thumb", "index", "middle", "ring", "pinky")
_HANDS17_JOINTS = (
    ("wrist",) + tuple(f"{f} mcp" for f in _FINGERS_BH)
    + tuple(f"{f} {p}" for f in _FINGERS_BH for p in ("pip", "dip", "tip"))
)
_HANDS17_EDGES = tuple(
    e for f in range(5)
    for e in ((0, 1 + f), (1 + f, 6 + 3 * f), (6 + 3 * f, 7 + 3 * f), (7 + 3 * f, 8 + 3 * f))
)

# --------------------------------------------------------------------------- bodies
_ITOP_JOINTS = (
    "head", "neck", "R shoulder", "L shoulder", "R elbow", "L elbow", "R hand", "L hand",
    "torso", "R hip", "L hip", "R knee", "L knee", "R foot", "L foot",
)
_ITOP_EDGES = ((0, 1), (1, 2), (1, 3), (2, 4), (3, 5), (4, 6), (5, 7), (1, 8), (8, 9), (8, 10),
               (9, 11), (10, 12), (11, 13), (12, 14))
_ITOP_GROUPS = (
    ("head", (0,)), ("neck", (1,)), ("shoulders", (2, 3)), ("elbows", (4, 5)), ("hands", (6, 7)),
    ("torso", (8,)), ("hips", (9, 10)), ("knees", (11, 12)), ("feet", (13, 14)),
)
# ITOP's own projection X = (u-160) Z 0.0035, Y = (120-v) Z 0.0035, i.e. f = 1/0.0035 with y up.
_ITOP_INTRINSICS = Intrinsics(1 / 0.0035, -1 / 0.0035, 160.0, 120.0)

# K2HPD joint names are not in the spec; PDJ's torso diameter uses joint 1 and the midpoint of
# joints 9 and 12 (0-based). The names below are INFERRED from the median layout of the authors'
# 55,943 training labels (k2hpd_keypoints_train.mat, relative to joint 1) and may be revised:
# "R" is the image-left side of a person facing the camera.
_K2HPD_JOINTS = (
    "head", "neck", "mid spine", "R shoulder", "R elbow", "R wrist", "L shoulder", "L elbow", "L wrist",
    "R hip", "R knee", "R ankle", "L hip", "L knee", "L ankle", "upper spine", "pelvis", "R hand", "L hand",
)
_K2HPD_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 15), (15, 2), (2, 16), (15, 3), (3, 4), (4, 5), (5, 17), (15, 6), (6, 7), (7, 8), (8, 18),
    (16, 9), (9, 10), (10, 11), (16, 12), (12, 13), (13, 14),
)

DATASETS: dict[str, DatasetSpec] = {
    "nyu": DatasetSpec(
        name="nyu", kind="hand", joint_names=_NYU_JOINTS, skeleton=_NYU_EDGES,
        image_size=(640, 480), intrinsics=Intrinsics(588.03, -587.07, 320.0, 240.0),
        depth_unit="mm", input_size=176, mean=-0.66877532, std=28.32958208,
        cube_xy=110.0, cube_depth=150.0,
        all_joint_names=_NYU_ALL_JOINTS, all_skeleton=_NYU_ALL_EDGES, joint_subset=_NYU_SUBSET,
    ),
    "icvl": DatasetSpec(
        name="icvl", kind="hand", joint_names=_ICVL_JOINTS, skeleton=_ICVL_EDGES,
        image_size=(320, 240), intrinsics=Intrinsics(240.99, 240.96, 160.0, 120.0),
        depth_unit="mm", input_size=176, mean=4.82706137, std=16.29524411,
        cube_xy=95.0, cube_depth=150.0,
    ),
    "msra": DatasetSpec(
        name="msra", kind="hand", joint_names=_MSRA_JOINTS, skeleton=_MSRA_EDGES,
        image_size=(320, 240), intrinsics=Intrinsics(241.42, -241.42, 160.0, 120.0),
        depth_unit="mm", input_size=176, mean=0.0, std=25.0,
        cube_xy=100.0, cube_depth=150.0, stats_published=False, folds=("test_subject", 9), depth_storage="float32",
        notes="Not in the paper: mean/std are not published (training computes them from its training "
              "subjects); the cube is a2j's choice (100 mm, about ICVL's 95 mm: same sensor, similar hands).",
    ),
    "hands2017": DatasetSpec(
        name="hands2017", kind="hand", joint_names=_HANDS17_JOINTS, skeleton=_HANDS17_EDGES,
        image_size=(640, 480),
        intrinsics=Intrinsics(475.065948, 475.065857, 315.944855, 245.287079),
        depth_unit="mm", input_size=176, mean=-6.39239157, std=25.00686072,
        cube_xy=100.0, cube_depth=150.0,
    ),
    "itop-side": DatasetSpec(
        name="itop-side", kind="body", joint_names=_ITOP_JOINTS, skeleton=_ITOP_EDGES,
        image_size=(320, 240), intrinsics=_ITOP_INTRINSICS, depth_unit="m", input_size=288,
        mean=3.44405131, std=0.54039816, depth_scale=50.0, joint_groups=_ITOP_GROUPS,
        map_threshold_mm=100.0, box_margin=15.0,
    ),
    "itop-top": DatasetSpec(
        name="itop-top", kind="body", joint_names=_ITOP_JOINTS, skeleton=_ITOP_EDGES,
        image_size=(320, 240), intrinsics=_ITOP_INTRINSICS, depth_unit="m", input_size=288,
        mean=2.14307806, std=0.60997053, depth_scale=50.0, joint_groups=_ITOP_GROUPS,
        map_threshold_mm=100.0, box_margin=15.0,
    ),
    "k2hpd": DatasetSpec(
        name="k2hpd", kind="body", joint_names=_K2HPD_JOINTS, skeleton=_K2HPD_EDGES,
        image_size=(256, 212), intrinsics=None, depth_unit="uint8", input_size=288,
        mean=88.00896856, std=67.12190293, depth_scale=1.0, is_2d=True,
        pdj_torso=((1,), (9, 12)), box_margin=15.0,
    ),
}


def dataset_names() -> list[str]:
    return list(DATASETS)


def get_spec(name: str) -> DatasetSpec:
    """Look up a dataset by name; ``itop_side``, ``ITOP-side`` and ``itop-side`` are the same."""
    key = name.strip().lower().replace("_", "-")
    try:
        return DATASETS[key]
    except KeyError:
        raise ValueError(f"unknown dataset {name!r}; known: {', '.join(DATASETS)}") from None


def spec_to_dict(spec: DatasetSpec) -> dict[str, Any]:
    """Every field of ``spec`` as JSON-able values (intrinsics as [fx, fy, cx, cy], tuples as lists).

    The one conversion: packs store it whole, checkpoint metadata and the weights enums a part."""
    values = asdict(spec)
    if spec.intrinsics is not None:
        i = spec.intrinsics
        values["intrinsics"] = [i.fx, i.fy, i.cx, i.cy]
    return _lists(values)


def _lists(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    return [_lists(v) for v in value] if isinstance(value, list | tuple) else value


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list | tuple) else value


def spec_from_dict(values: dict[str, Any]) -> DatasetSpec:
    """Inverse of :func:`spec_to_dict` (fields it does not know are ignored)."""
    known = {f.name for f in fields(DatasetSpec)}
    kw = {k: _tuples(v) for k, v in values.items() if k in known}
    if kw.get("intrinsics") is not None:
        kw["intrinsics"] = Intrinsics(*kw["intrinsics"])
    return DatasetSpec(**kw)
