"""OpenVINO backend (optional extra ``a2j[openvino]``): IR files from a2j's ONNX graph, compiled
CPU sessions in float32 or bfloat16, and int8 through NNCF post-training quantisation.

- :mod:`a2j.runtime.lowprec` converts a2j's ONNX graph (decoding included, dynamic batch) with
  ``openvino.convert_model``, checks it, and :func:`save_ir` saves ``.xml`` + ``.bin`` with float32
  weights. The a2j metadata (the same dict the ONNX file carries) is stored in the IR's ``rt_info``
  (:mod:`a2j.checkpoint.exported`, which reads it back), so :class:`a2j.Predictor` runs the ``.xml``
  alone; ``a2j/precision`` records the inference precision the export checked ("f32" or "bf16"),
  which sessions use unless told otherwise.
- :func:`openvino_session` compiles for the CPU with one stream and a latency hint. The inference
  precision is always set explicitly: OpenVINO's own default on a CPU with AMX / AVX-512 BF16 is
  bfloat16, which would change results silently.
- :func:`quantize_int8` runs ``nncf.quantize`` on calibration crops, leaving named layers in float
  (the mixed recipe of :mod:`a2j.runtime.mixed`); with ``accuracy_control`` it runs
  ``nncf.quantize_with_accuracy_control`` whose validation function is minus the mean 3D distance
  (mm) between the quantised and the float32 joints, so NNCF returns layers to float until that
  mean change is within the budget (a mixed-precision model). The decoding (softmax over anchors,
  weighted sums) is never quantised: rounding thousands of anchor weights moves every joint.
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from a2j.checkpoint.exported import OPENVINO_METADATA_PATH, OPENVINO_PRECISION_PATH, openvino_module, read_openvino
from a2j.data.specs import DatasetSpec
from a2j.fileio import atomic_write
from a2j.runtime.accuracy import camera_mm
from a2j.runtime.evalset import EvalSet
from a2j.runtime.export import complete_outputs

__all__ = ["save_ir", "openvino_session", "OpenVINORunner", "quantize_int8", "cpu_has_bf16",
           "nncf_module", "PRECISIONS"]

PRECISIONS = ("f32", "bf16")


def nncf_module():
    """``import nncf``, quietened: its quantisation loads torch's C++-extension helpers, which warn
    "No CUDA runtime is found" on every CPU-only machine, and it logs every layer it leaves in float
    at INFO (a2j prints the outcome instead)."""
    logging.getLogger("torch.utils.cpp_extension").setLevel(logging.ERROR)
    import nncf

    logging.getLogger("nncf").setLevel(logging.WARNING)
    return nncf


def cpu_has_bf16() -> bool:
    """Whether OpenVINO's CPU plugin computes bfloat16 natively here (AVX-512 BF16 / AMX)."""
    ov = openvino_module()
    return "BF16" in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")


def save_ir(model: Any, out: str | Path, metadata: dict, precision: str = "f32") -> Path:
    """Write ``model`` (an ``openvino.Model``) as ``out`` (.xml) + its ``.bin``, float32 weights, with
    the a2j metadata and checked precision in rt_info. Each file goes through ``a2j.fileio.atomic_write``
    (the ``.bin`` first, so a new ``.xml`` never points at a missing ``.bin``). The pair is not replaced
    as one: an interrupt between the two renames leaves the new ``.bin`` beside an older ``.xml`` of
    the same name; export again (or to a new name) after an interrupted export."""
    ov = openvino_module()
    if precision not in PRECISIONS:
        raise ValueError(f"OpenVINO precision {precision!r}: use one of {', '.join(PRECISIONS)}")
    out = Path(out)
    if out.suffix.lower() != ".xml":
        raise ValueError(f"{out}: an OpenVINO IR file name ends in .xml (the weights go beside it as .bin)")
    model.set_rt_info(json.dumps(metadata), OPENVINO_METADATA_PATH)
    model.set_rt_info(precision, OPENVINO_PRECISION_PATH)
    with tempfile.TemporaryDirectory() as tmp:
        staged = Path(tmp) / "model.xml"
        ov.save_model(model, str(staged), compress_to_fp16=False)  # the default would halve the weights
        xml = staged.read_text(encoding="utf-8").replace('"model.bin"', f'"{out.with_suffix(".bin").name}"')
        with atomic_write(out.with_suffix(".bin")) as f:
            f.write(staged.with_suffix(".bin").read_bytes())
        with atomic_write(out, "w") as f:
            f.write(xml)
    return out


def openvino_session(model: Any, *, precision: str = "f32", threads: int | None = None, device: str = "CPU") -> Any:
    """A compiled model (``openvino.CompiledModel``) for latency: one stream, ``threads`` threads,
    inference precision ``precision`` ("f32" | "bf16"; int8 layers of a quantised model stay int8)."""
    ov = openvino_module()
    if precision not in PRECISIONS:
        raise ValueError(f"OpenVINO precision {precision!r}: use one of {', '.join(PRECISIONS)}")
    core = ov.Core()
    if isinstance(model, (str, Path)):
        model = read_openvino(model)[0]
    config: dict[str, Any] = {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": "1", "INFERENCE_PRECISION_HINT": precision}
    if threads:
        config["INFERENCE_NUM_THREADS"] = int(threads)
    return core.compile_model(model, device, config)


class OpenVINORunner:
    """``runner(crops (B, 1, S, S) float32) -> (joints (B, K, 3|2), anchor_weights (B, A, K), presence (B,),
    joint_spread (B, K))``; what the IR lacks is NaN (:func:`a2j.runtime.export.complete_outputs`)."""

    def __init__(self, model: Any, *, precision: str = "f32", threads: int | None = None) -> None:
        self.compiled = openvino_session(model, precision=precision, threads=threads)
        self.request = self.compiled.create_infer_request()
        self._joints = self.compiled.output("joints")
        self._weights = self.compiled.output("anchor_weights")
        names = {name for port in self.compiled.outputs for name in port.get_names()}
        self._more = [self.compiled.output(n) for n in ("presence", "joint_spread") if n in names]

    def __call__(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        result = self.request.infer({0: np.ascontiguousarray(crops, dtype=np.float32)})
        return complete_outputs([np.array(result[port], dtype=np.float32)
                                 for port in (self._joints, self._weights, *self._more)])

    def joints(self, crops: np.ndarray) -> np.ndarray:
        return self(crops)[0]


def _ignored_scope(model: Any, float_nodes: Collection[str] = ()):
    """NNCF ignored scope: the decoding (softmax over anchors, weighted sums, anchor offsets), found
    as every node that is not a convolution and feeds no convolution, plus the nodes converted from
    the ONNX nodes ``float_nodes`` (an OpenVINO node keeps its ONNX name, ``/suffix`` added when one
    ONNX node became several). Residual additions of the trunk feed later convolutions and stay
    quantisable unless named; the heads' output convolutions too."""
    nncf = nncf_module()

    ops = list(model.get_ordered_ops())  # topological order
    feeds_conv: dict[str, bool] = {}
    for node in reversed(ops):
        consumers = [t.get_node() for out in node.outputs() for t in out.get_target_inputs()]
        feeds_conv[node.get_friendly_name()] = any(
            c.get_type_name() == "Convolution" or feeds_conv.get(c.get_friendly_name(), False) for c in consumers)
    wanted = set(float_nodes)
    names = [n.get_friendly_name() for n in ops
             if n.get_type_name() not in ("Parameter", "Result", "Constant")
             and ((n.get_type_name() != "Convolution" and not feeds_conv[n.get_friendly_name()])
                  or n.get_friendly_name().split("/")[0] in wanted)]
    return nncf.IgnoredScope(names=names, validate=False)


def quantize_int8(model: Any, calibration: np.ndarray | EvalSet, *, float_nodes: Collection[str] = (),
                  accuracy_control: bool = False, reference: np.ndarray | None = None,
                  spec: DatasetSpec | None = None, max_drop_mm: float = 0.3, max_iterations: int = 30,
                  log: Callable[[str], None] = print) -> Any:
    """An int8 copy of ``model`` (``openvino.Model``, float32) calibrated on ``calibration``: crops
    (N, 1, S, S), or labelled frames (an ``EvalSet``). ``float_nodes``: ONNX node names whose
    OpenVINO nodes stay in float (the mixed recipe's float groups).

    ``accuracy_control`` (NNCF's own mixed precision) validates on the calibration frames, an
    ``EvalSet`` of ``spec``'s model, against their float32 joints ``reference`` (N, K, C): layers go
    back to float until the mean 3D distance (mm; crop coordinates for 2D models) to ``reference``
    is within ``max_drop_mm`` or ``max_iterations`` groups were tried.
    """
    nncf = nncf_module()
    from nncf.quantization.advanced_parameters import AdvancedAccuracyRestorerParameters

    frames = calibration if isinstance(calibration, EvalSet) else None
    calibration = calibration.crops if frames is not None else calibration
    preset = nncf.QuantizationPreset.MIXED  # asymmetric activations: depth crops are not centred on 0
    first = lambda item: item[0]  # noqa: E731 - NNCF feeds the crop, the index stays for validation
    calib = nncf.Dataset([(calibration[i : i + 1].astype(np.float32), i) for i in range(len(calibration))], first)
    scope = _ignored_scope(model, float_nodes)
    if not accuracy_control:
        return nncf.quantize(model, calib, preset=preset, subset_size=len(calibration), ignored_scope=scope)
    val = calibration
    if frames is None or spec is None:
        raise ValueError("accuracy control needs labelled calibration frames (an EvalSet) and the model's spec")
    if reference is None or len(reference) != len(val):
        raise ValueError("accuracy control needs the float32 joints of every validation crop (reference=)")

    def convert(joints: np.ndarray, rows: np.ndarray) -> np.ndarray:
        mm = camera_mm(joints, frames, spec, rows)
        return joints if mm is None else mm

    ref = convert(np.asarray(reference, dtype=np.float64), np.arange(len(val)))

    def validate(compiled: Any, items: Sequence[Any]) -> tuple[float, list[float]]:
        # Minus each crop's mean 3D joint distance from float32: higher is better, 0 at float32.
        out = compiled.output("joints")
        scores = []
        for crop, i in items:
            joints = convert(np.asarray(compiled(crop)[out], dtype=np.float64), np.array([i]))[0]
            scores.append(-float(np.linalg.norm(joints - ref[i], axis=-1).mean()))
        return float(np.mean(scores)), scores

    val_items = nncf.Dataset([(val[i : i + 1].astype(np.float32), i) for i in range(len(val))], first)
    log(f"NNCF accuracy control: budget {max_drop_mm:g} mm mean joint change on {len(val)} validation crops")
    return nncf.quantize_with_accuracy_control(
        model, calib, val_items, validate, max_drop=max_drop_mm, drop_type=nncf.DropType.ABSOLUTE,
        preset=preset, subset_size=len(calibration), ignored_scope=scope,
        advanced_accuracy_restorer_parameters=AdvancedAccuracyRestorerParameters(max_num_iterations=max_iterations),
    )
