"""a2j's checkpoint format and a loader for every checkpoint kind a user may hold.

Format: one ``.safetensors`` file. Tensors = the ``A2J`` state dict; the header's metadata
holds ``a2j_format`` ("1") and ``a2j_metadata``, a JSON object with at least:
``architecture`` (resnet18/34/50/101), ``num_joints``, ``depth``, ``dataset``, ``joint_names``,
``input_size``, ``mean``, ``std``, ``cube_xy``, ``cube_depth``, ``depth_scale``, ``kind``,
``preprocessing`` ("a2j" | "authors"), ``model`` (the ``A2JConfig`` as a dict; older files have
``model_options`` with the ablation switches instead) and optionally
``config`` (the training config). Build it with ``metadata_for``.

``load_checkpoint`` also reads a Lightning ``.ckpt`` written by ``a2j train`` (``state_dict``
with ``model.``-prefixed keys plus a plain-dict ``a2j_metadata`` entry) and the authors'
released ``.pth`` files (``dataset=`` required).
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as safetensors_bytes

from a2j.data.specs import DatasetSpec, get_spec
from a2j.fileio import atomic_write
from a2j.models.a2j import A2J, load_state
from a2j.models.config import A2JConfig
from a2j.models.official import is_official_state_dict, official_to_a2j, read_state_dict

__all__ = [
    "FORMAT_VERSION", "metadata_for", "save_checkpoint", "load_checkpoint", "read_metadata", "checkpoint_format",
]

FORMAT_VERSION = "1"
_REQUIRED = ("architecture", "num_joints", "depth")
_OPTION_KEYS = ("anchor_proposal", "shared_regression")


def metadata_for(spec: DatasetSpec | str, architecture: str, **extra: Any) -> dict[str, Any]:
    """The metadata record for a model of ``architecture`` trained for ``spec``.

    Fields come from the dataset spec (joints, crop, normalisation, depth target scale);
    ``extra`` adds or overrides fields (e.g. ``preprocessing="authors"``, ``config={...}``,
    ``model_options={"anchor_proposal": False}``).
    """
    if isinstance(spec, str):
        spec = get_spec(spec)
    meta: dict[str, Any] = {
        "architecture": architecture.removeprefix("a2j_"),
        "num_joints": spec.num_joints,
        "depth": not spec.is_2d,
        "dataset": spec.name,
        "kind": spec.kind,
        "joint_names": list(spec.joint_names),
        "skeleton": [list(edge) for edge in spec.skeleton],
        "depth_unit": spec.depth_unit,
        "input_size": spec.input_size,
        "mean": spec.mean,
        "std": spec.std,
        "cube_xy": spec.cube_xy,
        "cube_depth": spec.cube_depth,
        "depth_scale": spec.depth_scale,
        "preprocessing": "a2j",
    }
    meta.update(extra)
    return meta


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
    header = {"a2j_format": FORMAT_VERSION, "a2j_metadata": json.dumps(meta, default=_json_default)}
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    data = safetensors_bytes(tensors, metadata=header)

    with atomic_write(path, "wb", fsync=True) as f:
        f.write(data)
    return path


def checkpoint_format(path: str | Path) -> str:
    """What a file holds, from its first bytes: "safetensors", "torch" (zip or legacy pickle) or "unknown"."""
    return _file_kind(Path(path))


def _file_kind(path: Path) -> str:
    with open(path, "rb") as f:
        head = f.read(9)
    if head[:4] == b"PK\x03\x04" or head[:1] == b"\x80":  # torch zip archive / legacy pickle
        return "torch"
    if len(head) == 9 and head[8:9] == b"{":  # safetensors: u64 header length, then JSON
        return "safetensors"
    return "unknown"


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
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: a2j_metadata must be a JSON object / dict, got {type(meta).__name__}")
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise ValueError(f"{path}: a2j_metadata lacks the field(s) {', '.join(missing)}")
    return meta


def _build(meta: dict[str, Any], path: Path) -> A2J:
    """An A2J (meta device) as the metadata describes; ValueError naming ``path`` and the bad field."""
    config = A2JConfig.from_metadata(meta, source=str(path))
    with torch.device("meta"):  # skip the random init; load_state fills every tensor
        return A2J(config)


def _check_dataset(meta: dict[str, Any], dataset: str | None, path: Path) -> None:
    if dataset is None or meta.get("dataset") is None:
        return
    if get_spec(dataset).name != str(meta["dataset"]).lower().replace("_", "-"):
        raise ValueError(f"{path}: checkpoint was made for dataset {meta['dataset']!r}, not {dataset!r}")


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
    kind = _file_kind(path)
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
                    "(e.g. 'nyu', 'itop-side', 'k2hpd')"
                )
            spec = get_spec(dataset)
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
            f"{path}: unknown file type (expected a2j .safetensors, a Lightning .ckpt or an authors' .pth)"
        )
    return model.to(map_location).eval(), meta
