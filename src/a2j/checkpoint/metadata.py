"""a2j's model metadata: the one schema every model file carries, its checks, and the dataset spec it gives.

The record (build it with :func:`metadata_for`) holds everything a command needs to use a model on
frames without the dataset:

- the network: ``model`` (the ``A2JConfig`` as a dict) and the flat summary ``architecture``,
  ``num_joints``, ``depth``, ``input_size``, ``model_options`` (files written before ``model``
  existed have only these; :meth:`A2JConfig.from_metadata` reads both);
- the frames: ``dataset``, ``kind`` ("hand" | "body"), ``joint_names``, ``skeleton``,
  ``intrinsics`` ([fx, fy, cx, cy] or null for 2D data), ``image_size`` [W, H], ``depth_unit``;
- the crop: ``preprocessing`` ("a2j" | "authors"), ``mean``, ``std``, ``cube_xy``/``cube_depth``
  (hands, mm) or ``box_margin`` (bodies, px), ``depth_scale`` μ of the depth target μ(Z − θ),
  whose offset θ follows ``kind``: the crop centre's depth for hands, 0 for bodies;
- optionally ``config`` (the training config).

:func:`validate_metadata` checks it when a file is read or written (a bad field is a ValueError
naming the file and the field); :func:`spec_from_metadata` turns it into the ``DatasetSpec``
every command uses.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

from a2j.camera import Intrinsics
from a2j.data.specs import DatasetSpec, get_spec, spec_to_dict
from a2j.models.config import MAX_INPUT_SIZE

__all__ = [
    "FORMAT_VERSION", "Metadata", "REQUIRED", "OPTION_KEYS", "SPEC_FIELDS", "metadata_for", "validate_metadata",
    "check_metadata",
    "check_dataset", "spec_from_metadata", "preprocessing_of", "json_default",
]

FORMAT_VERSION = "1"
REQUIRED = ("architecture", "num_joints", "depth")
# The DatasetSpec fields a model file carries under their own names (``name`` is ``dataset``,
# ``is_2d`` is ``not depth``).
SPEC_FIELDS = ("kind", "joint_names", "skeleton", "intrinsics", "image_size", "depth_unit", "input_size", "mean",
               "std", "cube_xy", "cube_depth", "box_margin", "depth_scale")
OPTION_KEYS = ("anchor_proposal", "shared_regression")


def metadata_for(spec: DatasetSpec | str, architecture: str, **extra: Any) -> dict[str, Any]:
    """The metadata record for a model of ``architecture`` trained for ``spec``.

    It carries every fact a command needs to use the model on frames without the dataset
    (``spec_from_metadata`` turns it back into the spec): joints and skeleton, camera
    intrinsics, image size, depth unit, crop cube or box margin, normalisation, input size and
    depth-target scale. ``extra`` adds or overrides fields (e.g. ``preprocessing="authors"``,
    ``config={...}``, ``model={...}``).
    """
    if isinstance(spec, str):
        spec = get_spec(spec)
    facts = spec_to_dict(spec)
    meta: dict[str, Any] = {
        "architecture": architecture.removeprefix("a2j_"),
        "num_joints": spec.num_joints,
        "depth": not spec.is_2d,
        "dataset": spec.name,
        **{k: facts[k] for k in SPEC_FIELDS},
        "preprocessing": "a2j",
    }
    meta.update(extra)
    return meta


# ----------------------------------------------------------------------------- metadata → spec
_KINDS = ("hand", "body")
_UNITS = ("mm", "m", "uint8")
_PREPROCESSING = ("a2j", "authors")
_MAX_IMAGE_SIDE = 16384
# Facts of how the model sees a frame (they must follow the checkpoint) and facts of the frames
# themselves (camera, joints; a reader's own spec supplies them at test time).
_MODEL_FIELDS = ("input_size", "mean", "std", "cube_xy", "cube_depth", "depth_scale", "box_margin")


def _bad(source: Any, field: str, why: str) -> ValueError:
    return ValueError(f"{source}: metadata field {field!r} {why}")


def _finite(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)


def _num_joints(meta: dict[str, Any]) -> int | None:
    k = meta.get("num_joints")
    if k is None and isinstance(meta.get("model"), dict):
        k = meta["model"].get("num_joints")
    return k if isinstance(k, int) and not isinstance(k, bool) else None


class Metadata(dict):
    """Metadata that passed :func:`validate_metadata`: read-only, so that it stays valid, and not
    checked again by the functions it is handed to (a file's record is checked once, when read).
    ``dict(meta)`` is a plain, editable copy."""

    def _read_only(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("validated metadata is read-only; edit a copy (dict(meta))")

    __setitem__ = __delitem__ = update = pop = popitem = setdefault = clear = _read_only  # type: ignore[assignment]
    __ior__ = _read_only  # type: ignore[assignment]


def validate_metadata(meta: Any, source: str | Path = "checkpoint") -> Metadata:
    """Check every field the metadata holds; ValueError naming ``source`` and the first bad field.

    Missing fields are not errors here (older files lack some); wrong values are: joint names
    that do not match the joint count, a non-positive or non-finite std, an input size that is
    not a multiple of 16 in 16..MAX_INPUT_SIZE, non-finite intrinsics, an unknown depth unit...
    Returns the record as a read-only :class:`Metadata`; one that already is one is returned as is.
    """
    if isinstance(meta, Metadata):
        return meta
    if not isinstance(meta, dict):
        raise ValueError(f"{source}: a2j_metadata must be a JSON object / dict, got {type(meta).__name__}")
    k = meta.get("num_joints")
    if k is not None and (isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 1000):
        raise _bad(source, "num_joints", f"must be an integer in 1..1000, got {k!r}")
    model = meta.get("model")
    if model is not None and not isinstance(model, dict):
        raise _bad(source, "model", f"must be a JSON object (the A2JConfig), got {type(model).__name__}")
    for flat, nested in (("num_joints", "num_joints"), ("depth", "depth"), ("input_size", "input_size"),
                         ("architecture", "backbone")):
        # The network is built from 'model'; the flat copies describe it to readers: they must agree.
        if model and flat in meta and nested in model:
            a, b = meta[flat], model[nested]
            if flat == "architecture" and isinstance(a, str) and isinstance(b, str):
                a, b = a.removeprefix("a2j_"), b.removeprefix("a2j_")
            if a != b:
                raise _bad(source, flat, f"is {meta[flat]!r} but the model config ('model.{nested}') says "
                           f"{model[nested]!r}")
    k = _num_joints(meta)
    names = meta.get("joint_names")
    if names is not None:
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise _bad(source, "joint_names", "must be a non-empty list of strings")
        if k is not None and len(names) != k:
            raise _bad(source, "joint_names", f"has {len(names)} names for a model of {k} joints")
    k = k if k is not None else (len(names) if names else None)
    skeleton = meta.get("skeleton")
    if skeleton is not None and not (isinstance(skeleton, list) and all(
        isinstance(e, list | tuple) and len(e) == 2
        and all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < (k or 10**9) for i in e)
        for e in skeleton
    )):
        raise _bad(source, "skeleton", f"must be a list of [i, j] joint index pairs below {k}")
    size = meta.get("input_size")
    if size is not None and (isinstance(size, bool) or not isinstance(size, int)
                             or not 16 <= size <= MAX_INPUT_SIZE or size % 16):
        raise _bad(source, "input_size", f"must be a multiple of 16 in 16..{MAX_INPUT_SIZE}, got {size!r}")
    if meta.get("mean") is not None and not _finite(meta["mean"]):
        raise _bad(source, "mean", f"must be a finite number, got {meta['mean']!r}")
    if meta.get("std") is not None and not (_finite(meta["std"]) and meta["std"] > 0):
        raise _bad(source, "std", f"must be a finite number > 0, got {meta['std']!r}")
    for field in ("cube_xy", "cube_depth", "depth_scale"):
        value = meta.get(field)
        if value is not None and not (_finite(value) and value > 0):
            raise _bad(source, field, f"must be a finite number > 0, got {value!r}")
    margin = meta.get("box_margin")
    if margin is not None and not (_finite(margin) and margin >= 0):
        raise _bad(source, "box_margin", f"must be a finite number >= 0, got {margin!r}")
    intr = meta.get("intrinsics")
    if intr is not None and not (isinstance(intr, list | tuple) and len(intr) == 4 and all(_finite(v) for v in intr)
                                 and intr[0] != 0 and intr[1] != 0):
        raise _bad(source, "intrinsics", f"must be [fx, fy, cx, cy], finite, fx and fy != 0, got {intr!r}")
    size = meta.get("image_size")
    if size is not None and not (isinstance(size, list | tuple) and len(size) == 2 and all(
            isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= _MAX_IMAGE_SIDE for v in size)):
        raise _bad(source, "image_size", f"must be [W, H] in pixels (1..{_MAX_IMAGE_SIDE}), got {size!r}")
    for field, allowed in (("kind", _KINDS), ("depth_unit", _UNITS), ("preprocessing", _PREPROCESSING)):
        value = meta.get(field)
        if value is not None and value not in allowed:
            raise _bad(source, field, f"must be one of {', '.join(allowed)}, got {value!r}")
    if meta.get("dataset") is not None and not (isinstance(meta["dataset"], str) and meta["dataset"].strip()):
        raise _bad(source, "dataset", f"must be a dataset name, got {meta['dataset']!r}")
    if "depth" in meta and not isinstance(meta["depth"], bool):
        raise _bad(source, "depth", f"must be true or false, got {meta['depth']!r}")
    return Metadata(meta)


def _registered(name: Any) -> DatasetSpec | None:
    if not isinstance(name, str):
        return None
    try:
        return get_spec(name)
    except ValueError:
        return None


def spec_from_metadata(
    meta: dict[str, Any], *, data: DatasetSpec | None = None, dataset: str | None = None,
    source: str | Path = "checkpoint",
) -> DatasetSpec:
    """THE dataset spec of a checkpoint: what every command uses to crop, normalise and decode.

    Crop and normalisation facts (input size, mean/std, cube, box margin, depth-target scale)
    always come from the metadata, so that frames are cropped as in training. Frame facts
    (joints, skeleton, intrinsics, image size, depth unit) come from ``data`` when given — the
    spec of the frames at hand, e.g. a reader's at test time, checked to fit the model — else from
    the metadata, falling back to the registered spec of its dataset (``dataset`` for files that
    name none) for fields older files lack. A checkpoint of custom data carries them all.
    Validated first (:func:`validate_metadata`): ValueError naming ``source`` and the field.
    """
    meta = validate_metadata(meta, source)
    model_facts = {k: meta[k] for k in _MODEL_FIELDS if meta.get(k) is not None}
    k = _num_joints(meta)
    depth = meta.get("depth")
    if depth is None and isinstance(meta.get("model"), dict):
        depth = meta["model"].get("depth")
    if data is not None:
        if k is not None and k != data.num_joints:
            raise ValueError(f"{source}: the checkpoint predicts {k} joints but {data.name} has {data.num_joints}")
        if depth is not None and bool(depth) == data.is_2d:
            raise ValueError(f"{source}: a {'3D' if depth else '2D'} checkpoint does not fit {data.name} "
                             f"({'2D' if data.is_2d else '3D'} labels)")
        for field in ("kind", "depth_unit"):
            if meta.get(field) is not None and meta[field] != getattr(data, field):
                raise ValueError(f"{source}: metadata field {field!r} is {meta[field]!r} but {data.name} has "
                                 f"{getattr(data, field)!r}")
        spec = replace(data, **model_facts)
    else:
        base = _registered(meta.get("dataset")) or _registered(dataset)
        given = {
            "kind": meta.get("kind"),
            "joint_names": tuple(meta["joint_names"]) if meta.get("joint_names") else None,
            "skeleton": (tuple((int(a), int(b)) for a, b in meta["skeleton"])
                         if meta.get("skeleton") is not None else None),
            "intrinsics": Intrinsics(*(float(v) for v in meta["intrinsics"])) if meta.get("intrinsics") else None,
            "image_size": tuple(meta["image_size"]) if meta.get("image_size") else None,
            "depth_unit": meta.get("depth_unit"),
            "is_2d": None if depth is None else not depth,
        }
        given = {f: v for f, v in given.items() if v is not None}
        name = str(meta.get("dataset") or dataset or "custom")
        if base is not None:
            if "joint_names" in given and len(given["joint_names"]) != base.num_joints and "skeleton" not in given:
                given["skeleton"] = ()
            spec = replace(base, **given, **model_facts)
        else:
            needed = ("kind", "joint_names", "depth_unit", "image_size")
            missing = [f for f in needed if f not in given] + [
                f for f in ("input_size", "mean", "std") if f not in model_facts]
            if given.get("kind") == "hand":
                missing += [f for f in ("cube_xy", "cube_depth") if f not in model_facts]
            if given.get("is_2d") is False and "intrinsics" not in given:
                missing.append("intrinsics")
            if missing:
                raise ValueError(
                    f"{source}: checkpoint of dataset {name!r}, which a2j does not know, lacks the metadata "
                    f"field(s) {', '.join(missing)} needed to use it on frames (an older a2j wrote it: `a2j test "
                    "--dataset custom` takes them from the data; retrain to get a self-contained file)"
                )
            spec = DatasetSpec(name=name, skeleton=given.pop("skeleton", ()), intrinsics=given.pop("intrinsics", None),
                               **given, **model_facts)
        if k is not None and spec.num_joints != k:
            raise _bad(source, "joint_names", f"is missing and dataset {spec.name!r} has {spec.num_joints} joints, "
                       f"not the model's {k}")
    if spec.kind == "hand" and (spec.cube_xy is None or spec.cube_depth is None):
        raise _bad(source, "cube_xy", "is needed for a hand model (the crop cube, mm)")
    return spec


def preprocessing_of(meta: dict[str, Any]) -> str:
    """The crop mode a checkpoint was made for: "a2j", or "authors" for the authors' released files."""
    return str(meta.get("preprocessing") or "a2j")


def json_default(value: Any) -> Any:
    # NumPy scalars/arrays, paths and tuples from configs become plain JSON values.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"metadata value {value!r} ({type(value).__name__}) is not JSON-serialisable")


def check_metadata(meta: Any, path: str | Path) -> Metadata:
    """:func:`validate_metadata`, and the network's fields must be there (``model`` or the flat ones)."""
    meta = validate_metadata(meta, path)
    missing = [k for k in REQUIRED if k not in meta]
    if missing and "model" not in meta:
        raise ValueError(f"{path}: a2j_metadata lacks the field(s) {', '.join(missing)}")
    return meta


def check_dataset(meta: dict[str, Any], dataset: str | None, path: str | Path) -> None:
    """``dataset`` (what the user typed) must name the checkpoint's dataset; "custom" fits any
    dataset a2j does not know (the custom layout names its own)."""
    if dataset is None or meta.get("dataset") is None:
        return
    made_for = str(meta["dataset"])
    if dataset.strip().lower() == "custom":
        if _registered(made_for) is None:
            return
        raise ValueError(f"{path}: checkpoint was made for dataset {made_for!r}, not custom data")
    wanted, have = _registered(dataset), _registered(made_for)
    same = (wanted.name == have.name) if wanted and have else (
        dataset.strip().lower().replace("_", "-") == made_for.strip().lower().replace("_", "-"))
    if not same:
        raise ValueError(f"{path}: checkpoint was made for dataset {made_for!r}, not {dataset!r}")


