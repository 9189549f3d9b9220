"""Export a trained A2J to ONNX or TorchScript with the decoding (anchor aggregation) inside.

The exported graph maps a normalised crop ``crop`` (B, 1, S, S) to

- ``joints`` (B, K, 3) u, v crop pixels and d in depth-target units ((B, K, 2) in 2D mode),
- ``anchor_weights`` (B, A, K): softmax of the anchor responses over the anchors,

with a dynamic batch dimension B. The a2j checkpoint metadata (dataset, input size,
normalisation, preprocessing mode) travels with the file — ONNX ``metadata_props`` key
``a2j``, TorchScript extra file ``a2j.json``, OpenVINO IR rt_info ``a2j/metadata`` (see
:mod:`a2j.inference.openvino`) — so that :class:`a2j.Predictor` can run it alone.

ONNX path: ``torch.onnx.export(..., dynamo=True)`` (the default exporter of torch 2.x; it
traces with ``torch.export`` and handles the dynamic batch through ``dynamic_shapes``). The
legacy TorchScript-based exporter (``dynamo=False``) is kept as a fallback option because it is
faster to run; both give the same graph outputs within float32 rounding (checked by
:func:`check_export`).
"""

from __future__ import annotations

import io
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch
from torch import nn

from a2j.fileio import check_zip_crc

if TYPE_CHECKING:
    import onnxruntime

__all__ = ["DeployedA2J", "export_onnx", "export_torchscript", "export_model", "check_export",
           "read_onnx_metadata", "read_torchscript", "onnx_session", "METADATA_KEY"]

METADATA_KEY = "a2j"
OUTPUT_NAMES = ("joints", "anchor_weights")


class DeployedA2J(nn.Module):
    """``crop`` (B, 1, S, S) -> (joints (B, K, 3|2), anchor_weights (B, A, K)): forward + decoding."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, crop: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model(crop)
        return out.joints, torch.softmax(out.anchor_logits, dim=1)


def _example(input_size: int, batch: int = 2) -> torch.Tensor:
    # Batch 2, not 1: torch.export specialises dimensions equal to 0 or 1.
    return torch.randn(batch, 1, input_size, input_size, generator=torch.Generator().manual_seed(0))


def export_onnx(model: nn.Module, metadata: dict, out: str | Path, *, opset: int | None = None,
                dynamo: bool = True) -> Path:
    """Write ``model`` (with decoding) as ONNX with a dynamic batch; metadata in ``metadata_props``."""
    import onnx

    from a2j.fileio import atomic_write

    out = Path(out)
    wrapper = DeployedA2J(model).eval()
    example = _example(int(metadata["input_size"]))
    with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # exporter chatter (deprecations, onnxscript notes)
        if dynamo:
            program = torch.onnx.export(
                wrapper, (example,), dynamo=True, input_names=["crop"], output_names=list(OUTPUT_NAMES),
                dynamic_shapes=({0: torch.export.Dim("batch", min=1, max=4096)},), opset_version=opset,
                verbose=False,
            )
            proto = program.model_proto
        else:
            buffer = io.BytesIO()
            torch.onnx.export(
                wrapper, (example,), buffer, dynamo=False, input_names=["crop"],
                output_names=list(OUTPUT_NAMES), opset_version=opset or 17,
                dynamic_axes={"crop": {0: "batch"}, "joints": {0: "batch"}, "anchor_weights": {0: "batch"}},
            )
            proto = onnx.load_from_string(buffer.getvalue())
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(metadata)
    with atomic_write(out) as f:  # temporary file + rename, normal file permissions
        f.write(proto.SerializeToString())  # A2J stays far below protobuf's 2 GB limit
    return out


def export_torchscript(model: nn.Module, metadata: dict, out: str | Path) -> Path:
    """Trace ``model`` (with decoding) to TorchScript; metadata stored as extra file ``a2j.json``."""
    from a2j.fileio import atomic_write

    out = Path(out)
    wrapper = DeployedA2J(model).eval()
    example = _example(int(metadata["input_size"]))
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit deprecation notices
        traced = torch.jit.trace(wrapper, example, check_trace=False)
        with atomic_write(out) as f:
            torch.jit.save(traced, f, _extra_files={"a2j.json": json.dumps(metadata)})
    return out


def export_model(model: nn.Module, metadata: dict, out: str | Path,
                 fmt: Literal["onnx", "torchscript", "openvino"], **options) -> Path:
    """Write ``model`` as ``fmt``; ``options`` go to :func:`export_onnx` (opset, dynamo) or to
    :func:`a2j.inference.openvino.export_checked` (precision, accuracy_control, budget, calibration, log)."""
    if fmt == "onnx":
        return export_onnx(model, metadata, out, **options)
    if fmt == "torchscript":
        return export_torchscript(model, metadata, out)
    if fmt == "openvino":
        from a2j.inference.openvino import export_checked

        return export_checked(model, metadata, out, **options)[0]
    raise ValueError(f"unknown export format {fmt!r}; use onnx, torchscript or openvino")


def read_onnx_metadata(path: str | Path) -> dict:
    """The a2j metadata dict stored in an exported ``.onnx`` file."""
    import onnx

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such ONNX file")
    try:
        proto = onnx.load(str(path), load_external_data=False)
    except Exception as err:  # protobuf's DecodeError and friends: a damaged or non-ONNX file
        raise ValueError(f"{path}: not a readable ONNX file ({type(err).__name__})") from None
    for entry in proto.metadata_props:
        if entry.key == METADATA_KEY:
            try:
                return json.loads(entry.value)
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}: metadata entry '{METADATA_KEY}' is not JSON ({err})") from None
    raise ValueError(f"{path}: ONNX file has no '{METADATA_KEY}' metadata_props entry; export it with `a2j export`")


def onnx_session(path: str | Path, *, threads: int | None = None,
                 providers: Sequence[str] | None = None) -> onnxruntime.InferenceSession:
    """An ONNX Runtime session with full graph optimisation (``threads`` intra-op threads)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 4  # fatal only: its errors reach the user as exceptions, with the file named
    if threads:
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(str(path), options, providers=list(providers or ["CPUExecutionProvider"]))
    except (ort.capi.onnxruntime_pybind11_state.InvalidProtobuf, ort.capi.onnxruntime_pybind11_state.InvalidGraph,
            ort.capi.onnxruntime_pybind11_state.Fail) as err:  # a damaged file, not a bug of ours
        raise ValueError(f"{path}: ONNX Runtime cannot load the model ({' '.join(str(err).split())[:200]})") from None


def read_torchscript(path: str | Path) -> tuple[torch.jit.ScriptModule, dict]:
    """Load an exported TorchScript file and its a2j metadata."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such TorchScript file")
    check_zip_crc(path)
    extra = {"a2j.json": ""}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # torch.jit deprecation notice
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    if not extra["a2j.json"]:
        raise ValueError(f"{path}: TorchScript file has no a2j.json metadata; export it with `a2j export`")
    return module.eval(), json.loads(extra["a2j.json"])


def check_export(path: str | Path, model: nn.Module, fmt: Literal["onnx", "torchscript"], input_size: int,
                 batches: Sequence[int] = (1, 3)) -> float:
    """Max |joints_exported - joints_eager| over random crops of each batch size (crop pixels / depth units).

    ONNX files run in ONNX Runtime, TorchScript files are reloaded from disk.
    """
    wrapper = DeployedA2J(model).eval()
    if fmt == "onnx":
        session = onnx_session(path)

        def run(x: torch.Tensor) -> np.ndarray:
            return session.run(["joints"], {"crop": x.numpy()})[0]
    else:
        module, _ = read_torchscript(path)

        def run(x: torch.Tensor) -> np.ndarray:
            with torch.no_grad():
                return module(x)[0].numpy()
    worst = 0.0
    for b in batches:
        x = _example(input_size, b)
        with torch.no_grad():
            ref = wrapper(x)[0].numpy()
        got = run(x)
        if got.shape != ref.shape:
            raise RuntimeError(f"{path}: exported joints have shape {got.shape} for batch {b}, expected {ref.shape}")
        worst = max(worst, float(np.abs(got - ref).max()))
    return worst
