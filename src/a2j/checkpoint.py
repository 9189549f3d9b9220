"""a2j's checkpoint format, one loader for every checkpoint kind, and THE metadata -> spec function.

Format: one ``.safetensors`` file. Tensors = the ``A2J`` state dict; the header's metadata
holds ``a2j_format`` ("1") and ``a2j_metadata``, a JSON object (build it with ``metadata_for``)
with everything a command needs to use the model on frames:

- the network: ``model`` (the ``A2JConfig`` as a dict) and, for older readers, the flat
  ``architecture``, ``num_joints``, ``depth``, ``input_size``, ``model_options``;
- the frames: ``dataset``, ``kind`` ("hand" | "body"), ``joint_names``, ``skeleton``,
  ``intrinsics`` ([fx, fy, cx, cy] or null for 2D data), ``image_size`` [W, H], ``depth_unit``;
- the crop: ``preprocessing`` ("a2j" | "authors"), ``mean``, ``std``, ``cube_xy``/``cube_depth``
  (hands, mm) or ``box_margin`` (bodies, px), ``depth_scale`` μ of the depth target μ(Z − θ),
  whose offset θ follows ``kind``: the crop centre's depth for hands, 0 for bodies;
- optionally ``config`` (the training config).

``spec_from_metadata`` turns the metadata into the ``DatasetSpec`` every command uses;
``validate_metadata`` checks it when a file is read or written (a bad field is a ValueError
naming the file and the field). ``file_kind`` tells a file's kind by parsing it.

``load_checkpoint`` also reads a Lightning ``.ckpt`` written by ``a2j train`` (``state_dict``
with ``model.``-prefixed keys plus a plain-dict ``a2j_metadata`` entry) and the authors'
released ``.pth`` files (``dataset=`` required); ``read_exported`` reads exported ONNX /
TorchScript files. Weights holding NaN or infinity are refused, naming the tensor.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as safetensors_bytes

from a2j.camera import Intrinsics
from a2j.data.specs import DatasetSpec, get_spec
from a2j.fileio import atomic_write
from a2j.models.a2j import A2J, load_state
from a2j.models.config import MAX_INPUT_SIZE, A2JConfig
from a2j.models.official import is_official_state_dict, official_to_a2j, read_state_dict

__all__ = [
    "FORMAT_VERSION", "metadata_for", "save_checkpoint", "load_checkpoint", "read_metadata", "checkpoint_format",
    "file_kind", "validate_metadata", "spec_from_metadata", "preprocessing_of", "read_exported",
]

FORMAT_VERSION = "1"
_REQUIRED = ("architecture", "num_joints", "depth")
_OPTION_KEYS = ("anchor_proposal", "shared_regression")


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
    intr = spec.intrinsics
    meta: dict[str, Any] = {
        "architecture": architecture.removeprefix("a2j_"),
        "num_joints": spec.num_joints,
        "depth": not spec.is_2d,
        "dataset": spec.name,
        "kind": spec.kind,
        "joint_names": list(spec.joint_names),
        "skeleton": [list(edge) for edge in spec.skeleton],
        "intrinsics": None if intr is None else [intr.fx, intr.fy, intr.cx, intr.cy],
        "image_size": list(spec.image_size),
        "depth_unit": spec.depth_unit,
        "input_size": spec.input_size,
        "mean": spec.mean,
        "std": spec.std,
        "cube_xy": spec.cube_xy,
        "cube_depth": spec.cube_depth,
        "box_margin": spec.box_margin,
        "depth_scale": spec.depth_scale,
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


def validate_metadata(meta: Any, source: str | Path = "checkpoint") -> dict[str, Any]:
    """Check every field the metadata holds; ValueError naming ``source`` and the first bad field.

    Missing fields are not errors here (older files lack some); wrong values are: joint names
    that do not match the joint count, a non-positive or non-finite std, an input size that is
    not a multiple of 16 in 16..MAX_INPUT_SIZE, non-finite intrinsics, an unknown depth unit...
    """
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
    return meta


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
    validate_metadata(meta, source)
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


def _json_default(value: Any) -> Any:
    # NumPy scalars/arrays, paths and tuples from configs become plain JSON values.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"metadata value {value!r} ({type(value).__name__}) is not JSON-serialisable")


def save_checkpoint(path: str | Path, model: A2J, metadata: dict[str, Any]) -> Path:
    """Write ``model``'s weights and ``metadata`` to one ``.safetensors`` file, atomically.

    ``architecture``, ``num_joints`` and ``depth`` are filled from the model when absent and must
    agree with it when given; ``model_options`` records the ablation switches.
    """
    path = Path(path)
    meta = dict(metadata)
    config = model.config
    flat = {"architecture": config.backbone, "num_joints": config.num_joints, "depth": config.depth}
    for key in _REQUIRED:
        given = meta.get(key, flat[key])
        if key == "architecture" and isinstance(given, str):
            given = given.removeprefix("a2j_")
        if given != flat[key]:
            raise ValueError(f"save_checkpoint({path}): metadata {key}={given!r} but the model has {flat[key]!r}")
        meta[key] = given
    # The model config as is (A2JConfig); the flat fields above stay for older readers.
    meta["model"] = replace(config, pretrained=False).to_dict()
    meta["model_options"] = {k: getattr(config, k) for k in _OPTION_KEYS}
    meta["input_size"] = config.input_size
    validate_metadata(meta, path)  # never write a file that a2j would refuse to read
    header = {"a2j_format": FORMAT_VERSION, "a2j_metadata": json.dumps(meta, default=_json_default)}
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    data = safetensors_bytes(tensors, metadata=header)

    with atomic_write(path, "wb", fsync=True) as f:
        f.write(data)
    return path


def checkpoint_format(path: str | Path) -> str:
    """What a file holds, found by parsing it as what it claims to be: "safetensors", "torch"
    (a ``torch.save`` zip or legacy pickle), "torchscript", "onnx", "openvino" (IR .xml) or "unknown"."""
    return file_kind(path)


# torch.save's legacy (pre-1.6) format begins with a pickled magic number (torch.serialization).
_TORCH_LEGACY_MAGIC = (0x1950A86A20F9469CFC6C).to_bytes(10, "little")
_MAX_SAFETENSORS_HEADER = 100_000_000  # the safetensors library's own limit


def file_kind(path: str | Path) -> str:
    """The kind of a model file by its content, never by one byte or the suffix.

    safetensors: u64 header length + a JSON object of that length; zip: a readable archive
    (TorchScript when it holds compiled code, else ``torch.save``); legacy torch: a pickle whose
    first object is torch's magic number; ONNX: a protobuf ``ModelProto`` with a graph.
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(32)
        if len(head) >= 8:
            n = int.from_bytes(head[:8], "little")
            if 2 <= n <= min(size - 8, _MAX_SAFETENSORS_HEADER) and head[8:9] == b"{":
                f.seek(8)
                try:
                    if isinstance(json.loads(f.read(n)), dict):
                        return "safetensors"
                except (UnicodeDecodeError, json.JSONDecodeError):
                    pass
    if _is_legacy_torch(head):
        return "torch"
    if zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as archive:
                names = archive.namelist()
        except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError):
            # NotImplementedError: a corrupt header claims a zip version or method zipfile lacks
            return "unknown"
        if any("/code/" in n or n.endswith("/constants.pkl") for n in names):
            return "torchscript"
        if any(n.endswith("data.pkl") for n in names):
            return "torch"
        return "unknown"
    if head.lstrip()[:1] == b"<" and _is_openvino_ir(path):
        return "openvino"
    if _is_onnx(path):
        return "onnx"
    return "unknown"


def _is_openvino_ir(path: Path) -> bool:
    # An OpenVINO IR model (.xml) is XML whose root element is <net ...>; its first 4 KiB tell.
    from xml.etree.ElementTree import ParseError, XMLPullParser

    with open(path, "rb") as f:
        text = f.read(4096).lstrip()
    parser = XMLPullParser(events=("start",))
    try:
        parser.feed(text)
        return any(element.tag == "net" for _, element in parser.read_events())
    except ParseError:
        return False


def _is_legacy_torch(head: bytes) -> bool:
    # PROTO n (2..5), an optional FRAME (protocol 4+), then LONG1 of 10 bytes = the magic number.
    if len(head) < 2 or head[0] != 0x80 or not 2 <= head[1] <= 5:
        return False
    rest = head[2:]
    if rest[:1] == b"\x95":
        rest = rest[9:]
    return rest[:2] == b"\x8a\x0a" and rest[2:12] == _TORCH_LEGACY_MAGIC


def _is_onnx(path: Path) -> bool:
    try:
        import onnx
        from google.protobuf.message import DecodeError
    except ImportError:  # pragma: no cover - onnx is a core dependency
        return False
    try:
        proto = onnx.load(str(path), load_external_data=False)
    except (DecodeError, ValueError, OSError, RuntimeError, UnicodeDecodeError):
        return False
    # Protobuf parses many byte strings; a real model names its IR version and has a graph.
    return proto.ir_version > 0 and len(proto.graph.node) > 0


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The a2j metadata of a ``.safetensors`` checkpoint, without loading its weights."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            header = f.metadata() or {}
    except (SafetensorError, OSError) as err:
        raise ValueError(f"{path}: not a readable safetensors file (truncated or corrupt?): {err}") from err
    if "a2j_metadata" not in header:
        raise ValueError(f"{path}: a safetensors file without 'a2j_metadata' in its header; not an a2j checkpoint")
    try:
        meta = json.loads(header["a2j_metadata"])
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: header field 'a2j_metadata' is not valid JSON: {err}") from err
    return _check_metadata(meta, path)


def _check_metadata(meta: Any, path: Path) -> dict[str, Any]:
    validate_metadata(meta, path)
    missing = [k for k in _REQUIRED if k not in meta]
    if missing and "model" not in meta:
        raise ValueError(f"{path}: a2j_metadata lacks the field(s) {', '.join(missing)}")
    return meta


_EXPORTED = {"onnx": "ONNX", "torchscript": "TorchScript", "openvino": "OpenVINO"}


def _build(meta: dict[str, Any], path: Path) -> A2J:
    """An A2J (meta device) as the metadata describes; ValueError naming ``path`` and the bad field."""
    config = A2JConfig.from_metadata(meta, source=str(path))
    with torch.device("meta"):  # skip the random init; load_state fills every tensor
        return A2J(config)


def _check_dataset(meta: dict[str, Any], dataset: str | None, path: Path) -> None:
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


def load_checkpoint(
    path: str | Path, *, dataset: str | None = None, map_location: str | torch.device = "cpu"
) -> tuple[A2J, dict[str, Any]]:
    """Load any a2j-usable checkpoint → (model in eval mode on ``map_location``, metadata).

    Accepts a2j ``.safetensors``, a Lightning ``.ckpt`` from ``a2j train`` and the authors'
    ``.pth`` files (then ``dataset`` names the dataset, e.g. "nyu", and ``preprocessing`` is
    "authors"). For the first two, ``dataset`` (when given) must match the metadata.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    kind = file_kind(path)
    if kind in _EXPORTED:
        raise ValueError(
            f"{path}: an exported {_EXPORTED[kind]} model; it runs in a2j predict, test and live, but this needs "
            "the PyTorch checkpoint it was exported from (.safetensors, .ckpt, .pth)"
        )
    if kind == "safetensors":
        meta = read_metadata(path)
        _check_dataset(meta, dataset, path)
        model = _build(meta, path)
        try:
            with safe_open(str(path), framework="pt", device="cpu") as f:
                state = {k: f.get_tensor(k) for k in f.keys()}
        except (SafetensorError, OSError) as err:
            raise ValueError(f"{path}: could not read the tensors (truncated or corrupt?): {err}") from err
        load_state(model, state, str(path))
    elif kind == "torch":
        obj = read_state_dict(path)
        if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict) and "a2j_metadata" in obj:
            meta = _check_metadata(obj["a2j_metadata"], path)
            _check_dataset(meta, dataset, path)
            # torch.compile'd modules add "_orig_mod." after the attribute name.
            state = {
                k[len("model."):].removeprefix("_orig_mod."): v
                for k, v in obj["state_dict"].items()
                if k.startswith("model.")
            }
            if not state:
                raise ValueError(f"{path}: Lightning checkpoint has no 'model.*' entries in its state_dict")
            model = _build(meta, path)
            load_state(model, state, str(path))
        elif isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
            raise ValueError(f"{path}: a Lightning checkpoint without 'a2j_metadata'; was it written by `a2j train`?")
        elif is_official_state_dict(obj) or is_official_state_dict(
            {k.removeprefix("module."): v for k, v in obj.items()} if isinstance(obj, dict) else None
        ):
            if dataset is None:
                raise ValueError(
                    f"{path}: an authors' A2J checkpoint does not record its dataset; pass dataset= "
                    "(CLI: --dataset; e.g. nyu, itop-side, k2hpd)"
                )
            try:
                spec = get_spec(dataset)
            except ValueError as err:
                raise ValueError(f"{path}: {err}") from None
            try:
                arch, state = official_to_a2j(obj, spec.num_joints, not spec.is_2d, source=str(path))
            except ValueError as err:
                # Say which dataset asked for those joints: the user typed a dataset, not a joint count.
                kind = "2D" if spec.is_2d else "3D"
                raise ValueError(f"{err} (dataset {spec.name!r}: {spec.num_joints} joints, {kind})") from None
            meta = metadata_for(spec, arch, preprocessing="authors", source=path.name)
            model = _build(meta, path)
            load_state(model, state, str(path))
        else:
            raise ValueError(f"{path}: a PyTorch file that is neither an a2j Lightning checkpoint nor an authors' A2J")
    else:
        raise ValueError(
            f"{path}: unknown file type, not a model a2j can read (expected a2j .safetensors, a Lightning "
            ".ckpt, an authors' .pth, or an exported .onnx / TorchScript file); truncated or corrupt?"
        )
    return model.to(map_location).eval(), meta


def read_exported(path: str | Path, kind: str) -> tuple[Any, dict[str, Any]]:
    """An exported model and its a2j metadata, validated: ``kind`` "onnx" -> (ModelProto, meta),
    "torchscript" -> (ScriptModule, meta). ValueError naming the file when it is not that kind, has
    no a2j metadata, a bad field, or NaN/infinite weights (named)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    found = file_kind(path)
    if found != kind:
        what = {"onnx": "an ONNX model", "torchscript": "a TorchScript archive"}[kind]
        raise ValueError(f"{path}: not {what} (the file holds: {found}); pick the backend that fits the file")
    from a2j.inference.export import METADATA_KEY, read_torchscript

    if kind == "onnx":
        import onnx
        from onnx import numpy_helper

        model = onnx.load(str(path), load_external_data=False)
        text = next((e.value for e in model.metadata_props if e.key == METADATA_KEY), None)
        if text is None:
            raise ValueError(f"{path}: ONNX file has no '{METADATA_KEY}' metadata_props entry; export it with "
                             "`a2j export`")
        for init in model.graph.initializer:
            array = numpy_helper.to_array(init)
            if array.dtype.kind == "f" and not np.isfinite(array).all():
                raise ValueError(f"{path}: tensor {init.name!r} holds NaN or infinite values; the file is corrupt")
    else:
        try:
            model, meta = read_torchscript(path)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: the a2j.json metadata is not valid JSON: {err}") from None
        except (RuntimeError, OSError) as err:
            raise ValueError(f"{path}: not a loadable TorchScript file: {str(err).splitlines()[0]}") from err
        text = None
    if text is not None:
        try:
            meta = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: the '{METADATA_KEY}' metadata is not valid JSON: {err}") from None
    return model, _check_metadata(meta, path)

