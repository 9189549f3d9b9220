"""A user's own data: a folder of depth frames, a joints file per split and ``meta.json``.

Layout (documented in docs/datasets.md)::

    ROOT/meta.json            {"kind": "hand" | "body", "depth_unit": "mm" | "m",
                               "intrinsics": [fx, fy, cx, cy], "joint_names": [...],
                               optional: "skeleton", "input_size", "cube_xy", "cube_depth",
                               "mean", "std", "box_margin", "image_size": [W, H], "name"}
    ROOT/depth/<any>.png      16-bit PNG in mm (or .npy float32 in depth_unit)
    ROOT/<split>.txt          <path relative to ROOT> u1 v1 d1 ... uK vK dK   ('#' comments;
                              lines with the path only: unlabelled frames; "nan nan nan" for a
                              joint without a label: masked in training and evaluation)
    ROOT/centers_<split>.txt  optional, one "u v d" per frame; ROOT/boxes_<split>.txt "x0 y0 x1 y1"

``meta.json`` facts become the reader's ``DatasetSpec``: no dataset-specific code elsewhere.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from a2j.camera import Intrinsics, uvd_to_xyz
from a2j.data.readers.base import PathLike, Reader
from a2j.data.readers.files import check_image_size, finite_depth, read_depth_png, read_label_lines
from a2j.data.specs import DatasetSpec

__all__ = ["CustomReader", "META_KEYS", "load_meta", "read_meta", "spec_from_meta", "read_custom_depth"]

# Defaults when meta.json leaves them out (the hand values are those of HANDS2017's cube).
_DEFAULTS = {
    "hand": {"input_size": 176, "cube_xy": 100.0, "cube_depth": 150.0, "mean": 0.0, "std": 25.0},
    "body": {"input_size": 288, "mean": 0.0, "std": 1.0, "box_margin": 15.0},
}
_DEPTH_SCALE_BODY = {"m": 50.0, "mm": 0.05}  # paper: 50 per metre
META_KEYS = ("name", "kind", "depth_unit", "intrinsics", "joint_names", "skeleton", "image_size", "input_size",
             "cube_xy", "cube_depth", "mean", "std", "box_margin")


def _fail(path: Path, field: str, message: str) -> ValueError:
    return ValueError(f"{path}: field '{field}' {message}")


def _number(path: Path, meta: dict, field: str, default: float | None, positive: bool = True) -> float | None:
    value = meta.get(field, default)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise _fail(path, field, f"must be a number, got {value!r}")
    if positive and value <= 0:
        raise _fail(path, field, f"must be positive, got {value!r}")
    return float(value)


# A hand crop cube's half-sizes (hands are in mm): a hand is some 20 mm to 1 m across, so a value
# outside is in another unit (0.15 for 150 mm, written in metres into a millimetre field)
_CUBE_RANGE = {"mm": (20.0, 1000.0)}


def _cube(path: Path, meta: dict, field: str, default: float, unit: str) -> float:
    """``field`` of a hand's crop cube, checked to be a plausible size in ``unit``."""
    value = _number(path, meta, field, default)
    lo, hi = _CUBE_RANGE.get(unit, (0.0, float("inf")))
    if not lo <= value <= hi:
        hint = " (the value looks like metres)" if value < lo else ""
        raise _fail(path, field, f"is {value:g}, but a hand cube's half-size in {unit} lies in {lo:g}..{hi:g}{hint}")
    return value


def read_meta(root: PathLike) -> tuple[Path, dict]:
    """``ROOT/meta.json`` as a dict, with its path."""
    path = Path(root) / "meta.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found (the custom layout needs meta.json)")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON (line {err.lineno}: {err.msg})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected a JSON object")
    return path, meta


def _joint_names(path: Path, meta: dict) -> list[str]:
    names = meta.get("joint_names")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise _fail(path, "joint_names", f"must be a non-empty list of names, got {names!r}")
    return names


def load_meta(root: PathLike, image_size: tuple[int, int] | None = None) -> DatasetSpec:
    """``ROOT/meta.json`` -> a ``DatasetSpec`` (``image_size`` (W, H) when meta.json has none)."""
    return spec_from_meta(*read_meta(root), image_size)


def spec_from_meta(path: Path, meta: dict, image_size: tuple[int, int] | None = None) -> DatasetSpec:
    """Validate the meta.json fields (each wrong one is named) and build the ``DatasetSpec``."""
    unknown = sorted(set(meta) - set(META_KEYS))
    if unknown:  # a typo ("cube_xyz", "mean ") would otherwise leave its default silently in place
        raise ValueError(f"{path}: unknown field(s) {', '.join(map(repr, unknown))}; known: {', '.join(META_KEYS)}")
    kind = meta.get("kind")
    if kind not in ("hand", "body"):
        raise _fail(path, "kind", f"must be 'hand' or 'body', got {kind!r}")
    unit = meta.get("depth_unit", "mm")
    if unit not in ("mm", "m"):
        raise _fail(path, "depth_unit", f"must be 'mm' or 'm', got {unit!r}")
    if kind == "hand" and unit != "mm":
        # The hand cube, the depth target and the normalisation are all defined in millimetres.
        raise _fail(path, "depth_unit", "must be 'mm' for hands (PNG frames are mm; .npy frames must be too)")
    intr = meta.get("intrinsics")
    if (not isinstance(intr, list) or len(intr) != 4 or not all(isinstance(v, int | float) for v in intr)
            or intr[0] == 0 or intr[1] == 0):
        raise _fail(path, "intrinsics", f"must be [fx, fy, cx, cy] with fx, fy != 0, got {intr!r}")
    names = _joint_names(path, meta)
    K = len(names)
    skeleton = meta.get("skeleton", [])
    if not isinstance(skeleton, list) or not all(
        isinstance(e, list) and len(e) == 2 and all(isinstance(i, int) and 0 <= i < K for i in e) for e in skeleton
    ):
        raise _fail(path, "skeleton", f"must be a list of [i, j] joint index pairs below {K}")
    size = meta.get("image_size", image_size)
    if not isinstance(size, list | tuple) or len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size):
        raise _fail(path, "image_size", f"must be [W, H] in pixels, got {size!r}")
    defaults = _DEFAULTS[kind]
    input_size = meta.get("input_size", defaults["input_size"])
    if not isinstance(input_size, int) or input_size <= 0 or input_size % 16:
        raise _fail(path, "input_size", f"must be a positive multiple of 16, got {input_size!r}")
    hand = kind == "hand"
    stated = "mean" in meta and "std" in meta
    notes = "" if stated else "meta.json has no mean/std: training computes them; or run `a2j data stats`."
    return DatasetSpec(
        name=str(meta.get("name", "custom")), kind=kind, joint_names=tuple(names),
        skeleton=tuple((int(a), int(b)) for a, b in skeleton), image_size=(int(size[0]), int(size[1])),
        intrinsics=Intrinsics(*(float(v) for v in intr)), depth_unit=unit, input_size=input_size,
        mean=_number(path, meta, "mean", defaults["mean"], positive=False),
        std=_number(path, meta, "std", defaults["std"]),
        cube_xy=_cube(path, meta, "cube_xy", defaults["cube_xy"], unit) if hand else None,
        cube_depth=_cube(path, meta, "cube_depth", defaults["cube_depth"], unit) if hand else None,
        depth_scale=1.0 if hand else _DEPTH_SCALE_BODY[unit], stats_published=stated,
        box_margin=None if hand else _number(path, meta, "box_margin", defaults["box_margin"], positive=False),
        notes=notes,
    )


def read_custom_depth(path: Path, unit: str, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """A custom frame: 16-bit PNG in mm (converted to ``unit``) or .npy float32 already in ``unit``."""
    suffix = path.suffix.lower()
    if suffix == ".png":
        depth = read_depth_png(path, image_size)
        return depth / np.float32(1000.0) if unit == "m" else depth
    if suffix == ".npy":
        if not path.is_file():
            raise FileNotFoundError(f"{path}: file not found")
        try:
            depth = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as err:
            raise ValueError(f"{path}: not a readable .npy file ({err})") from None
        if depth.ndim != 2 or depth.dtype.kind != "f":
            raise ValueError(f"{path}: expected an (H, W) float array, got {depth.dtype} with shape {depth.shape}")
        check_image_size(path, depth, image_size)
        return finite_depth(depth)
    raise ValueError(f"{path}: unsupported depth file type {suffix!r} (use a 16-bit .png in mm or a float .npy)")


def _frame_size(path: Path) -> tuple[int, int]:
    """(W, H) of one frame, to fill in the spec when meta.json does not say."""
    H, W = read_custom_depth(path, "mm").shape
    return W, H


def _missing_as_nan(path: Path, uvd: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """``nan`` marks a joint without a label (any of its three numbers: the whole joint); an
    infinite number is an error naming its line."""
    inf = np.isinf(uvd)
    if inf.any():
        frame, joint, _ = np.argwhere(inf)[0]
        raise ValueError(f"{path}, line {int(lines[frame])}: joint {int(joint)} has an infinite value; "
                         "write nan for a joint without a label")
    missing = np.isnan(uvd).any(axis=-1)
    uvd[missing] = np.nan
    return uvd


class CustomReader(Reader):
    """Frames of a user's dataset in the custom layout; any split with a ``<split>.txt``."""

    center_files = ("centers_{split}.txt",)
    box_files = ("boxes_{split}.txt",)

    def __init__(
        self,
        root: PathLike,
        split: str = "test",
        *,
        centers: PathLike | None = None,
        boxes: PathLike | None = None,
        label_priors: bool = True,
    ) -> None:
        root = Path(root)
        meta_path, meta = read_meta(root)
        list_file = root / f"{split}.txt"
        K = len(_joint_names(meta_path, meta))
        names, values, lines = read_label_lines(list_file, 3 * K, allow_unlabelled=True)
        if not names:
            raise ValueError(f"{list_file}: no frames listed")
        size = None if "image_size" in meta else _frame_size(root / names[0])
        spec = spec_from_meta(meta_path, meta, size)
        uvd = xyz = None
        if values is not None:
            uvd = _missing_as_nan(list_file, values.reshape(len(names), spec.num_joints, 3), lines)
            xyz = uvd_to_xyz(uvd, spec.intrinsics)
        super().__init__(root, split, spec, names, joints_uvd=uvd, joints_xyz=xyz,
                         centers=centers, boxes=boxes, label_priors=label_priors)

    def load_depth(self, index: int) -> np.ndarray:
        return read_custom_depth(self.path(index), self.spec.depth_unit, self.spec.image_size)
