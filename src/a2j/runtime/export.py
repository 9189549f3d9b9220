"""Export a trained A2J to ONNX or TorchScript with the decoding (anchor aggregation) inside.

The exported graph maps a normalised crop ``crop`` (B, 1, S, S) to

- ``joints`` (B, K, 3) u, v crop pixels and d in depth-target units ((B, K, 2) in 2D mode),
- ``anchor_weights`` (B, A, K): softmax of the anchor responses over the anchors,

with a dynamic batch dimension B. The a2j checkpoint metadata (dataset, input size,
normalisation, preprocessing mode) travels with the file under the names of
:mod:`a2j.checkpoint.exported`, which reads it back, so that :class:`a2j.Predictor` can run it alone.
OpenVINO IR files are written by :mod:`a2j.runtime.openvino` from this module's ONNX graph.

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

from a2j.checkpoint.exported import ONNX_METADATA_KEY, TORCHSCRIPT_METADATA_FILE, read_torchscript
from a2j.fileio import atomic_write
from a2j.models.codec import anchor_weights

if TYPE_CHECKING:
    import onnxruntime

__all__ = ["DeployedA2J", "export_onnx", "export_torchscript", "check_export", "onnx_session", "OUTPUT_NAMES"]

OUTPUT_NAMES = ("joints", "anchor_weights")


class DeployedA2J(nn.Module):
    """``crop`` (B, 1, S, S) -> (joints (B, K, 3|2), anchor_weights (B, A, K)): forward + decoding."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, crop: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model(crop)
        return out.joints, anchor_weights(out.anchor_logits)


def _example(input_size: int, batch: int = 2) -> torch.Tensor:
    # Batch 2, not 1: torch.export specialises dimensions equal to 0 or 1.
    return torch.randn(batch, 1, input_size, input_size, generator=torch.Generator().manual_seed(0))


def export_onnx(model: nn.Module, metadata: dict, out: str | Path, *, opset: int | None = None,
                dynamo: bool = True) -> Path:
    """Write ``model`` (with decoding) as ONNX with a dynamic batch; metadata in ``metadata_props``."""
    import onnx  # the optional extra a2j[onnx]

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
    entry.key, entry.value = ONNX_METADATA_KEY, json.dumps(metadata)
    with atomic_write(out) as f:  # temporary file + rename, normal file permissions
        f.write(proto.SerializeToString())  # A2J stays far below protobuf's 2 GB limit
    return out


def export_torchscript(model: nn.Module, metadata: dict, out: str | Path) -> Path:
    """Trace ``model`` (with decoding) to TorchScript; metadata stored as extra file ``a2j.json``."""
    out = Path(out)
    wrapper = DeployedA2J(model).eval()
    example = _example(int(metadata["input_size"]))
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit deprecation notices
        traced = torch.jit.trace(wrapper, example, check_trace=False)
        with atomic_write(out) as f:
            torch.jit.save(traced, f, _extra_files={TORCHSCRIPT_METADATA_FILE: json.dumps(metadata)})
    return out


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
