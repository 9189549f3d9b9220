"""Export a trained A2J to ONNX or TorchScript with the decoding (anchor aggregation) inside.

The exported graph maps a normalised crop ``crop`` (B, 1, S, S) to

- ``joints`` (B, K, 3) u, v crop pixels and d in depth-target units ((B, K, 2) in 2D mode),
- ``anchor_weights`` (B, A, K): softmax of the anchor responses over the anchors,
- ``presence`` (B,): the presence head's probability that the crop holds a hand (person), only for
  a model with that head (:mod:`a2j.models.presence`),
- ``joint_spread`` (B, K): how far the anchors' votes for each joint lie from it, crop pixels
  (:func:`a2j.codec.joint_spread`: the per-joint confidence),

with a dynamic batch dimension B. What a graph lacks (no presence head; a file exported before
``joint_spread`` existed) is NaN after :func:`complete_outputs`, so every runner returns the four.
The a2j checkpoint metadata (dataset, input size, normalisation, preprocessing mode) travels
with the file under the names of :mod:`a2j.checkpoint.exported`, which reads it back, so that
:class:`a2j.Predictor` can run it alone.
OpenVINO IR files are written by :mod:`a2j.runtime.openvino` from this module's ONNX graph.

Int8 ONNX (:func:`quantize_onnx`): ONNX Runtime static quantisation (QDQ format), calibrated on
crops. Only the convolutions are quantised (per-channel int8 weights, uint8 activations: the pair
ONNX Runtime's x86 VNNI/AMX kernels run fastest; int8 activations ran 2.6x slower); the decoding
(softmax, weighted sums) stays in float32, because its inputs are a few thousand values per joint
and rounding the anchor weights would move every joint. The activation ranges are the 99.999th
percentile of the calibration values, not their min/max: a few extreme values (the depth crop's
background, mostly at the stem) otherwise stretch the scale for everything else. Measured on the
demo's checkpoint (docs/benchmarks.md): mean joint change 1.11 mm against 3.77 with min/max, at the
same speed; keeping the stem in float instead gave 1.84 mm at 10 % less speed.

Sessions (:func:`onnx_session`) do not spin-wait: ONNX Runtime's idle intra-op threads otherwise
keep their cores busy after each run, which slowed the runtime timed next to it by up to 2.5x and
takes the cores from a2j's own frame work (reading, finding, cropping) in ``predict`` and ``live``;
alone, it costs ONNX Runtime 2-10 % of its own latency at 2 threads.

ONNX path: ``torch.onnx.export(..., dynamo=True)`` (the default exporter of torch 2.x; it
traces with ``torch.export`` and handles the dynamic batch through ``dynamic_shapes``). The
legacy TorchScript-based exporter (``dynamo=False``) is kept as a fallback option because it is
faster to run; both give the same graph outputs within float32 rounding (checked by
:func:`check_export`).
"""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
import warnings
from collections.abc import Callable, Collection, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch
from torch import nn

from a2j.checkpoint.exported import ONNX_METADATA_KEY, TORCHSCRIPT_METADATA_FILE, read_torchscript
from a2j.codec import anchor_weights, joint_spread
from a2j.fileio import atomic_write

if TYPE_CHECKING:
    import onnxruntime

__all__ = ["DeployedA2J", "export_onnx", "export_torchscript", "check_export", "onnx_session", "onnx_outputs",
           "quantize_onnx", "complete_outputs", "OUTPUT_NAMES"]

OUTPUT_NAMES = ("joints", "anchor_weights", "presence", "joint_spread")


def complete_outputs(outputs: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A graph's (joints, anchor_weights[, presence][, joint_spread]) -> all four, in that order; what
    the graph does not give is NaN (no score, never a made-up one). The two optional outputs are told
    apart by their shapes, (B,) and (B, K), so a file of any age reads right."""
    joints, weights, *rest = outputs
    batch, k = joints.shape[:2]
    presence = next((o for o in rest if o.ndim == 1), None)
    spread = next((o for o in rest if o.ndim == 2), None)
    return (joints, weights, np.full(batch, np.nan, np.float32) if presence is None else presence,
            np.full((batch, k), np.nan, np.float32) if spread is None else spread)


class DeployedA2J(nn.Module):
    """``crop`` (B, 1, S, S) -> (joints (B, K, 3|2), anchor_weights (B, A, K)[, presence (B,)], joint_spread
    (B, K)): forward + decoding; presence, the sigmoid of the presence head's logit, only for a model with
    that head (a constant NaN output would be a NaN tensor in the file, which the readers refuse as
    corrupt)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    @property
    def output_names(self) -> tuple[str, ...]:
        if getattr(self.model, "presence_head", None) is not None:
            return OUTPUT_NAMES
        return tuple(n for n in OUTPUT_NAMES if n != "presence")

    def forward(self, crop: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.model(crop)
        anchors = self.model.anchors_for(crop.shape[-2], crop.shape[-1])
        spread = joint_spread(anchors, out.anchor_logits, out.offsets, out.joints).to(out.joints.dtype)
        if out.presence_logit is None:
            return out.joints, anchor_weights(out.anchor_logits), spread
        presence = torch.sigmoid(out.presence_logit.to(out.joints.dtype))
        return out.joints, anchor_weights(out.anchor_logits), presence, spread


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
                wrapper, (example,), dynamo=True, input_names=["crop"], output_names=list(wrapper.output_names),
                dynamic_shapes=({0: torch.export.Dim("batch", min=1, max=4096)},), opset_version=opset,
                verbose=False,
            )
            proto = program.model_proto
        else:
            buffer = io.BytesIO()
            torch.onnx.export(
                wrapper, (example,), buffer, dynamo=False, input_names=["crop"],
                output_names=list(wrapper.output_names), opset_version=opset or 17,
                dynamic_axes={"crop": {0: "batch"}, **{name: {0: "batch"} for name in wrapper.output_names}},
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
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # see the module docstring
    try:
        return ort.InferenceSession(str(path), options, providers=list(providers or ["CPUExecutionProvider"]))
    except (ort.capi.onnxruntime_pybind11_state.InvalidProtobuf, ort.capi.onnxruntime_pybind11_state.InvalidGraph,
            ort.capi.onnxruntime_pybind11_state.Fail) as err:  # a damaged file, not a bug of ours
        raise ValueError(f"{path}: ONNX Runtime cannot load the model ({' '.join(str(err).split())[:200]})") from None


def onnx_outputs(session: onnxruntime.InferenceSession) -> Callable[[np.ndarray], tuple[np.ndarray, ...]]:
    """``run(crops) -> (joints, anchor_weights, presence, joint_spread)`` of an a2j ONNX session; what
    the file lacks is NaN (:func:`complete_outputs`)."""
    names = [o.name for o in session.get_outputs()]
    wanted = [n for n in OUTPUT_NAMES if n in names]

    def run(crops: np.ndarray) -> tuple[np.ndarray, ...]:
        return complete_outputs(session.run(wanted, {"crop": crops}))

    return run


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


class _Reader:
    """ONNX Runtime ``CalibrationDataReader``: one crop at a time."""

    def __init__(self, crops: np.ndarray, input_name: str):
        self._iter: Iterator[dict] = iter({input_name: crops[i : i + 1]} for i in range(len(crops)))

    def get_next(self) -> dict | None:
        return next(self._iter, None)


#: Activation ranges: this percentile of the calibration values (module docstring).
CALIBRATION_PERCENTILE = 99.999


def quantize_onnx(fp32_path: str | Path, out: str | Path, calibration: np.ndarray, *,
                  per_channel: bool = True, float_nodes: Collection[str] = ()) -> Path:
    """Write a static-QDQ int8 copy of an exported A2J ``.onnx`` calibrated on ``calibration`` (N, 1, S, S);
    the nodes named in ``float_nodes`` stay in float (the mixed recipe of :mod:`a2j.runtime.mixed`)."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(_Reader, CalibrationDataReader):
        pass

    out = Path(out)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        # Shape inference + graph cleanup first, as ONNX Runtime's quantisation guide recommends.
        # (without ONNX Runtime's graph rewrite, which renames nodes: ``float_nodes`` name the export's)
        quant_pre_process(str(fp32_path), str(prepared), skip_symbolic_shape=True, skip_optimization=True)
        with contextlib.redirect_stdout(io.StringIO()):  # the histogram calibrator prints its progress
            quantize_static(
                str(prepared), str(out), Reader(calibration.astype(np.float32), "crop"),
                quant_format=QuantFormat.QDQ, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                per_channel=per_channel, op_types_to_quantize=["Conv"], nodes_to_exclude=sorted(float_nodes),
                calibrate_method=CalibrationMethod.Percentile,
                extra_options={"ActivationSymmetric": False, "WeightSymmetric": True,
                               "CalibPercentile": CALIBRATION_PERCENTILE},
            )
    _copy_metadata(Path(fp32_path), out)
    return out


def _copy_metadata(src: Path, dst: Path) -> None:
    """Carry the a2j metadata_props over (the quantiser writes a fresh model proto)."""
    import onnx

    source = onnx.load(str(src), load_external_data=False)
    target = onnx.load(str(dst))
    keys = {p.key for p in target.metadata_props}
    for prop in source.metadata_props:
        if prop.key not in keys:
            target.metadata_props.add(key=prop.key, value=prop.value)
    with atomic_write(dst) as f:
        f.write(target.SerializeToString())
