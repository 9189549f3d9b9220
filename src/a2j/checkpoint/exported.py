"""Exported model files and where each kind keeps a2j's metadata, beside its reader.

- ONNX: ``metadata_props`` entry :data:`ONNX_METADATA_KEY` ("a2j"), JSON;
- TorchScript: extra file :data:`TORCHSCRIPT_METADATA_FILE` ("a2j.json") in the archive;
- OpenVINO IR: ``rt_info`` :data:`OPENVINO_METADATA_PATH` (a2j/metadata), JSON, and
  :data:`OPENVINO_PRECISION_PATH` (a2j/precision), the inference precision the export checked.

The writers (``a2j.runtime.export``, ``a2j.runtime.openvino``) store the metadata under these
names. :func:`read_exported` reads any of the three and checks the metadata as every other kind's.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from a2j.checkpoint.kinds import ModelFile, open_model_file
from a2j.checkpoint.metadata import check_metadata
from a2j.fileio import check_zip_crc
from a2j.models.state import check_finite

__all__ = [
    "ONNX_METADATA_KEY", "TORCHSCRIPT_METADATA_FILE", "OPENVINO_METADATA_PATH", "OPENVINO_PRECISION_PATH",
    "read_exported", "read_onnx", "read_torchscript", "read_openvino", "openvino_module",
]

ONNX_METADATA_KEY = "a2j"
TORCHSCRIPT_METADATA_FILE = "a2j.json"
OPENVINO_METADATA_PATH = ["a2j", "metadata"]
OPENVINO_PRECISION_PATH = ["a2j", "precision"]


def openvino_module() -> Any:
    """``import openvino`` (the optional extra ``a2j[openvino]``); ModuleNotFoundError naming the package,
    which the CLI turns into exit 1 and the extra to install."""
    try:
        import openvino
    except ImportError as err:
        raise ModuleNotFoundError("the OpenVINO backend needs the openvino package: pip install 'a2j[openvino]'",
                                  name="openvino") from err
    return openvino


def _json(text: str, path: Path, where: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: the {where} metadata is not valid JSON: {err}") from None


def read_onnx(file: ModelFile) -> tuple[Any, dict[str, Any]]:
    """(``onnx.ModelProto``, metadata) of an ONNX file; its float tensors must be finite."""
    from onnx import numpy_helper  # the optional extra a2j[onnx]; open_model_file parsed the graph with it

    proto = file.parsed
    text = next((e.value for e in proto.metadata_props if e.key == ONNX_METADATA_KEY), None)
    if text is None:
        raise ValueError(f"{file.path}: ONNX file has no '{ONNX_METADATA_KEY}' metadata_props entry; export it "
                         "with `a2j export`")
    for init in proto.graph.initializer:
        array = numpy_helper.to_array(init)
        if array.dtype.kind == "f" and not np.isfinite(array).all():
            raise ValueError(f"{file.path}: tensor {init.name!r} holds NaN or infinite values; the file is corrupt")
    return proto, _json(text, file.path, f"'{ONNX_METADATA_KEY}'")


def read_torchscript(path: str | Path) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    """(ScriptModule in eval mode on the CPU, metadata) of a TorchScript file; its tensors must be finite."""
    path = Path(path)
    check_zip_crc(path)
    extra = {TORCHSCRIPT_METADATA_FILE: ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # torch.jit deprecation notice
            module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except (RuntimeError, OSError) as err:
        raise ValueError(f"{path}: not a loadable TorchScript file: {str(err).splitlines()[0]}") from err
    if not extra[TORCHSCRIPT_METADATA_FILE]:
        raise ValueError(f"{path}: TorchScript file has no {TORCHSCRIPT_METADATA_FILE} metadata; export it with "
                         "`a2j export`")
    check_finite(dict(module.state_dict()), str(path))
    return module.eval(), _json(extra[TORCHSCRIPT_METADATA_FILE], path, TORCHSCRIPT_METADATA_FILE)


def read_openvino(path: str | Path) -> tuple[Any, dict[str, Any], str]:
    """(``openvino.Model``, metadata, checked precision "f32" | "bf16") of an IR ``.xml`` and its ``.bin``."""
    ov = openvino_module()
    path = Path(path)
    if not path.with_suffix(".bin").is_file():
        raise FileNotFoundError(f"{path}: its weights file {path.with_suffix('.bin').name} is missing")
    try:
        model = ov.Core().read_model(str(path))
    except RuntimeError as err:  # OpenVINO reports unreadable IR as RuntimeError
        raise ValueError(f"{path}: not a readable OpenVINO IR file ({str(err).splitlines()[0]})") from None
    if not model.has_rt_info(OPENVINO_METADATA_PATH):
        raise ValueError(f"{path}: IR has no a2j metadata (rt_info a2j/metadata); export it with `a2j export`")
    meta = _json(model.get_rt_info(OPENVINO_METADATA_PATH).astype(str), path, "rt_info a2j/metadata")
    precision = "f32"
    if model.has_rt_info(OPENVINO_PRECISION_PATH):
        precision = model.get_rt_info(OPENVINO_PRECISION_PATH).astype(str)
    return model, meta, precision


_WHAT = {"onnx": "an ONNX model", "torchscript": "a TorchScript archive", "openvino": "an OpenVINO IR"}


def read_exported(file: str | Path | ModelFile, kind: str) -> tuple[Any, dict[str, Any]]:
    """An exported model of ``kind`` and its checked metadata: "onnx" -> (ModelProto, meta), "torchscript"
    -> (ScriptModule, meta), "openvino" -> ((openvino.Model, precision), meta). ValueError naming the
    file when it is another kind, has no a2j metadata, a bad or missing field, or NaN/infinite weights."""
    file = open_model_file(file)
    if file.kind != kind:
        raise ValueError(f"{file.path}: not {_WHAT[kind]} (the file holds: {file.kind}); pick the backend that "
                         "fits the file")
    if kind == "onnx":
        model, meta = read_onnx(file)
    elif kind == "torchscript":
        model, meta = read_torchscript(file.path)
    else:
        ov_model, meta, precision = read_openvino(file.path)
        model = (ov_model, precision)
    return model, check_metadata(meta, file.path)
