"""a2j's checkpoint file (``.safetensors``: the ``A2J`` state dict + metadata) and the one loader of
every PyTorch checkpoint kind.

Format: tensors = the state dict; the header's metadata holds ``a2j_format`` ("1") and
``a2j_metadata``, the JSON record of :mod:`a2j.checkpoint.metadata`.

:func:`load_checkpoint` also reads a Lightning ``.ckpt`` written by ``a2j train`` (``state_dict``
with ``model.``-prefixed keys plus a plain-dict ``a2j_metadata`` entry) and the authors' released
``.pth`` files (``dataset=`` required). Weights holding NaN or infinity are refused, naming the tensor.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as safetensors_bytes

from a2j.checkpoint.exported import read_exported
from a2j.checkpoint.kinds import EXPORTED_KINDS, ModelFile, authors_dataset, open_model_file
from a2j.checkpoint.metadata import (
    FORMAT_VERSION,
    OPTION_KEYS,
    REQUIRED,
    check_dataset,
    check_metadata,
    json_default,
    metadata_for,
    validate_metadata,
)
from a2j.data.specs import DATASETS, get_spec
from a2j.fileio import atomic_write
from a2j.models.a2j import A2J, from_state
from a2j.models.config import A2JConfig
from a2j.models.official import is_official_state_dict, read_official
from a2j.models.state import module_state, read_state_dict

__all__ = ["save_checkpoint", "load_checkpoint", "read_metadata", "stored_dataset"]


def save_checkpoint(path: str | Path, model: A2J, metadata: dict[str, Any]) -> Path:
    """Write ``model``'s weights and ``metadata`` to one ``.safetensors`` file, atomically.

    ``architecture``, ``num_joints`` and ``depth`` are filled from the model when absent and must
    agree with it when given; ``model_options`` records the ablation switches.
    """
    path = Path(path)
    meta = dict(metadata)
    config = model.config
    flat = {"architecture": config.backbone, "num_joints": config.num_joints, "depth": config.depth}
    for key in REQUIRED:
        given = meta.get(key, flat[key])
        if key == "architecture" and isinstance(given, str):
            given = given.removeprefix("a2j_")
        if given != flat[key]:
            raise ValueError(f"save_checkpoint({path}): metadata {key}={given!r} but the model has {flat[key]!r}")
        meta[key] = given
    # The model config as is (A2JConfig). The flat fields summarise it for tools that read the JSON
    # header without a2j (and a2j reads files whose metadata has only them).
    meta["model"] = replace(config, pretrained=False).to_dict()
    meta["model_options"] = {k: getattr(config, k) for k in OPTION_KEYS}
    meta["input_size"] = config.input_size
    validate_metadata(meta, path)  # never write a file that a2j would refuse to read
    header = {"a2j_format": FORMAT_VERSION, "a2j_metadata": json.dumps(meta, default=json_default)}
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    data = safetensors_bytes(tensors, metadata=header)

    with atomic_write(path, "wb", fsync=True) as f:
        f.write(data)
    return path


def read_metadata(path: str | Path | ModelFile) -> dict[str, Any]:
    """The a2j metadata of a ``.safetensors`` checkpoint, checked, without loading its weights."""
    file = open_model_file(path)
    if file.kind != "safetensors":
        raise ValueError(f"{file.path}: not a readable safetensors file (the file holds: {file.kind})")
    header = file.parsed.get("__metadata__") or {}
    if not isinstance(header, dict) or "a2j_metadata" not in header:
        raise ValueError(f"{file.path}: a safetensors file without 'a2j_metadata' in its header; not an a2j "
                         "checkpoint")
    try:
        meta = json.loads(header["a2j_metadata"])
    except (TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"{file.path}: header field 'a2j_metadata' is not valid JSON: {err}") from err
    return check_metadata(meta, file.path)


def stored_dataset(path: str | Path) -> str | None:
    """The dataset a model file was made for, read without loading a network where the file allows:
    an authors' file by its published name (``NYU.pth``, ``A2J_ResNet50_Weights.NYU``), an a2j
    ``.safetensors`` or an exported file by its metadata, as a reader's name (``"custom"`` for a
    dataset of the custom layout, which the metadata names by its own name); None for a file that
    names none (a Lightning ``.ckpt``, read whole only by the loader; an authors' ``.pth`` renamed)."""
    named = authors_dataset(path)
    if named is not None:
        return named
    file = open_model_file(path)
    if file.kind == "safetensors":
        meta = read_metadata(file)
    elif file.kind in EXPORTED_KINDS:
        meta = read_exported(file, file.kind)[1]
    else:
        return None
    dataset = meta.get("dataset")
    if not dataset:
        return None
    key = str(dataset).strip().lower().replace("_", "-")
    return key if key in DATASETS else "custom"


def load_checkpoint(
    path: str | Path | ModelFile, *, dataset: str | None = None, map_location: str | torch.device = "cpu"
) -> tuple[A2J, dict[str, Any]]:
    """Load any a2j-usable checkpoint → (model in eval mode on ``map_location``, metadata).

    Accepts a2j ``.safetensors``, a Lightning ``.ckpt`` from ``a2j train`` and the authors'
    ``.pth`` files (then ``dataset`` names the dataset, e.g. "nyu", and ``preprocessing`` is
    "authors"). For the first two, ``dataset`` (when given) must match the metadata.
    """
    file = open_model_file(path)
    if file.kind in EXPORTED_KINDS:
        raise ValueError(
            f"{file.path}: an exported {EXPORTED_KINDS[file.kind]} model; it runs in a2j predict, test and live, but "
            "this needs the PyTorch checkpoint it was exported from (.safetensors, .ckpt, .pth)"
        )
    if file.kind == "safetensors":
        meta = read_metadata(file)
        check_dataset(meta, dataset, file.path)
        state = _safetensors_state(file.path)
    elif file.kind == "torch":
        meta, state = _torch_file(file.path, dataset)
    else:
        raise ValueError(
            f"{file.path}: unknown file type, not a model a2j can read (expected a2j .safetensors, a Lightning "
            ".ckpt, an authors' .pth, or an exported .onnx / TorchScript file); truncated or corrupt?"
        )
    model = from_state(A2JConfig.from_metadata(meta, source=str(file.path)), state, str(file.path))
    return model.to(map_location), meta


def _safetensors_state(path: Path) -> dict[str, torch.Tensor]:
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            return {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError) as err:
        raise ValueError(f"{path}: could not read the tensors (truncated or corrupt?): {err}") from err


def _torch_file(path: Path, dataset: str | None) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """(metadata, a2j state dict) of a Lightning ``.ckpt`` of ``a2j train`` or an authors' ``.pth``."""
    obj = read_state_dict(path)
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict) and "a2j_metadata" in obj:
        meta = check_metadata(obj["a2j_metadata"], path)
        check_dataset(meta, dataset, path)
        state = module_state(obj["state_dict"])
        if not state:
            raise ValueError(f"{path}: Lightning checkpoint has no 'model.*' entries in its state_dict")
        return meta, state
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        raise ValueError(f"{path}: a Lightning checkpoint without 'a2j_metadata'; was it written by `a2j train`?")
    if not is_official_state_dict(obj):
        raise ValueError(f"{path}: a PyTorch file that is neither an a2j Lightning checkpoint nor an authors' A2J")
    dataset = dataset or authors_dataset(path)
    if dataset is None:
        raise ValueError(f"{path}: an authors' A2J checkpoint does not record its dataset; pass dataset= "
                         "(CLI: --dataset; e.g. nyu, itop-side, k2hpd)")
    try:
        spec = get_spec(dataset)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    try:
        arch, state = read_official(obj, spec.num_joints, not spec.is_2d, source=str(path))
    except ValueError as err:
        # Say which dataset asked for those joints: the user typed a dataset, not a joint count.
        kind = "2D" if spec.is_2d else "3D"
        raise ValueError(f"{err} (dataset {spec.name!r}: {spec.num_joints} joints, {kind})") from None
    return check_metadata(metadata_for(spec, arch, preprocessing="authors", source=path.name), path), state
