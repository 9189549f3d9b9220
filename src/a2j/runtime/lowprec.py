"""Checked low-precision exports: a bf16 or int8 file is written only when it keeps the accuracy rule.

:func:`export_checked` is what ``a2j export --precision bf16|int8`` runs, for OpenVINO IR
(``--format openvino``) and ONNX Runtime QDQ (``--format onnx``, int8 only):

- f32 / bf16 (OpenVINO): the converted IR, run in that precision, judged by the rule;
- int8, scheme ``mixed`` (the default): :func:`a2j.runtime.mixed.mixed_precision` — every
  convolution int8 when that keeps the rule, else the most sensitive layer groups in float; the
  float layers run in bf16 where the CPU computes it natively (AMX / AVX-512 BF16), f32 elsewhere;
- int8, ``every-conv``: every convolution int8, judged as it is;
- int8, ``accuracy-control`` (OpenVINO): NNCF's ``quantize_with_accuracy_control``, judged by the rule.

Judged against eager float32 on ``frames`` (labelled held-out frames: the rule on the error against
the truth; else on the joint change), calibrated on ``calibration`` (training-like crops). Over the
rule: :class:`a2j.runtime.accuracy.AccuracyRuleError` naming the figure, and nothing is written.
The file's a2j metadata gains ``quantization``: the scheme, the layers kept in float, the rule, the
frames it was judged on, its figures and its batch-1 speed beside every-conv int8's.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from a2j.checkpoint.exported import ONNX_METADATA_KEY
from a2j.checkpoint.metadata import spec_from_metadata
from a2j.fileio import atomic_write
from a2j.runtime.accuracy import AccuracyRule, AccuracyRuleError, JointChange, joint_change
from a2j.runtime.evalset import EvalSet
from a2j.runtime.export import DeployedA2J, export_onnx, onnx_outputs, onnx_session, quantize_onnx
from a2j.runtime.mixed import RESIDUAL_ADDS, layer_groups, mixed_precision
from a2j.runtime.openvino import OpenVINORunner, cpu_has_bf16, openvino_module, quantize_int8, save_ir
from a2j.runtime.registry import INT8_SCHEMES
from a2j.runtime.runner import Runner, batch1_ms, run_batched

__all__ = ["export_checked", "float_joints", "FORMATS"]

#: Formats with a checked low-precision export, and the precisions each takes.
FORMATS = {"openvino": ("f32", "bf16", "int8"), "onnx": ("int8",)}


def float_joints(model: torch.nn.Module, crops: np.ndarray, batch: int = 16) -> np.ndarray:
    """(N, K, C) joints of eager float32 ``model`` on ``crops`` (N, 1, S, S): the reference."""
    wrapper = DeployedA2J(model).eval()

    def run(part: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return wrapper(torch.from_numpy(part))[0].float().numpy()

    return run_batched(run, crops, batch)


class _OpenVINO:
    """int8 / float candidates of an OpenVINO IR converted from the ONNX graph."""

    def __init__(self, onnx_path: Path, groups: dict[str, tuple[str, ...]], calibration: EvalSet,
                 threads: int | None) -> None:
        self.ov, self.runner, self.groups, self.calibration, self.threads = (
            openvino_module(), OpenVINORunner, groups, calibration, threads)
        self.fp32 = self.ov.convert_model(str(onnx_path))
        self.float_precision = "bf16" if cpu_has_bf16() else "f32"

    def _candidate(self, model: Any, precision: str) -> Runner:
        return Runner(f"openvino-{precision}", self.runner(model, precision=precision, threads=self.threads),
                      artifact=model)

    def floating(self, precision: str) -> Runner:
        return self._candidate(self.fp32, precision)

    def quantize(self, float_groups: frozenset[str]) -> Runner:
        nodes = [n for g in float_groups for n in self.groups[g]]
        int8 = quantize_int8(self.fp32, self.calibration.crops, float_nodes=nodes)
        return self._candidate(int8, self.float_precision)

    def accuracy_control(self, reference: np.ndarray, spec: Any, max_drop_mm: float) -> Runner:
        quiet = lambda _: None  # noqa: E731 - NNCF logs its own progress
        int8 = quantize_int8(self.fp32, self.calibration, accuracy_control=True, reference=reference, spec=spec,
                             max_drop_mm=max_drop_mm, log=quiet)
        return self._candidate(int8, self.float_precision)

    def save(self, candidate: Runner, out: Path, metadata: dict, precision: str) -> Path:
        return save_ir(candidate.artifact, out, metadata, precision)


class _OnnxRuntime:
    """int8 (QDQ) candidates of the ONNX graph, each a file in ``workdir``."""

    float_precision = "f32"

    def __init__(self, onnx_path: Path, groups: dict[str, tuple[str, ...]], calibration: EvalSet,
                 threads: int | None, workdir: Path) -> None:
        self.onnx, self.groups, self.calibration, self.threads, self.workdir = (
            onnx_path, groups, calibration, threads, workdir)
        self.count = 0

    def _candidate(self, path: Path) -> Runner:
        return Runner("onnxruntime", onnx_outputs(onnx_session(path, threads=self.threads)), artifact=path)

    def floating(self, precision: str) -> Runner:
        return self._candidate(self.onnx)

    def quantize(self, float_groups: frozenset[str]) -> Runner:
        self.count += 1
        nodes = [n for g in float_groups for n in self.groups[g]]
        path = quantize_onnx(self.onnx, self.workdir / f"int8-{self.count}.onnx", self.calibration.crops,
                             float_nodes=nodes)
        return self._candidate(path)

    def save(self, candidate: Runner, out: Path, metadata: dict, precision: str) -> Path:
        import onnx

        proto = onnx.load(str(candidate.artifact))
        for prop in proto.metadata_props:
            if prop.key == ONNX_METADATA_KEY:
                prop.value = json.dumps(metadata)
        with atomic_write(out) as f:
            f.write(proto.SerializeToString())
        return out


def export_checked(model: torch.nn.Module, metadata: dict, out: str | Path, *, fmt: str = "openvino",
                   precision: str = "int8", scheme: str = "mixed", rule: AccuracyRule | None = None,
                   frames: EvalSet, calibration: EvalSet, threads: int | None = None,
                   log: Callable[[str], None] = print) -> tuple[Path, JointChange]:
    """Write ``model`` as ``fmt`` in ``precision`` to ``out`` if it keeps ``rule`` on ``frames`` (module
    docstring); returns the file and its :class:`JointChange`. ``AccuracyRuleError``: nothing written."""
    if fmt not in FORMATS or precision not in FORMATS[fmt]:
        raise ValueError(f"--precision {precision}: --format {fmt} takes {', '.join(FORMATS.get(fmt, ())) or 'none'}")
    if scheme not in INT8_SCHEMES or (scheme == "accuracy-control" and fmt != "openvino"):
        raise ValueError(f"--int8 {scheme}: use {', '.join(INT8_SCHEMES if fmt == 'openvino' else INT8_SCHEMES[:2])}")
    rule = rule or AccuracyRule()
    out = Path(out)
    spec = spec_from_metadata(metadata)
    reference = float_joints(model, frames.crops)
    with tempfile.TemporaryDirectory(prefix="a2j-export-") as tmp:
        log("exporting the float32 ONNX graph" + (" and converting it to OpenVINO IR" if fmt == "openvino" else ""))
        onnx_path = export_onnx(model, metadata, Path(tmp) / "model.onnx")
        groups = _groups(onnx_path, with_adds=fmt == "openvino")
        if fmt == "openvino":
            runtime: Any = _OpenVINO(onnx_path, groups, calibration, threads)
        else:
            runtime = _OnnxRuntime(onnx_path, groups, calibration, threads, Path(tmp))
        what = {"f32": "the float32 IR", "bf16": "bfloat16"}.get(precision, "int8")
        labelled = frames.joints_xyz is not None
        log(f"judged on {frames.source} (rule: {rule.describe(labelled)})"
            + ("" if precision != "int8" else f"; calibrated on {calibration.source}"))

        def judged(candidate: Runner) -> JointChange:
            return joint_change(run_batched(candidate, frames.crops), reference, frames, spec)

        report: dict[str, Any] = {}
        if precision != "int8":
            log(f"running {what} on the {len(frames.crops)} rule frames")
            chosen = runtime.floating(precision)
            change = judged(chosen)
            log(f"{what}: {change.describe()}")
            saved_precision = precision
        elif scheme == "mixed":
            log(f"int8, the mixed recipe: every convolution first, then {len(groups)} layer groups ranked by how far "
                "each moves the joints")
            result = mixed_precision(runtime.quantize, list(groups), calibration=calibration,
                                     calibration_reference=float_joints(model, calibration.crops), frames=frames,
                                     reference=reference, spec=spec, rule=rule, log=log)
            chosen, change, saved_precision = result.candidate, result.change, runtime.float_precision
            report = result.report()
        else:
            if scheme == "every-conv":
                chosen = runtime.quantize(frozenset())
            else:
                chosen = runtime.accuracy_control(float_joints(model, calibration.crops), spec, rule.mean_increase_mm)
            change = judged(chosen)
            log(f"int8 ({scheme}): {change.describe()}")
            saved_precision = runtime.float_precision
        refusal = rule.refusal(change)
        if refusal is not None:
            raise AccuracyRuleError(f"{out}: not written: {what} breaks the accuracy rule ({rule.describe(labelled)})"
                                    f": {refusal}")
        if precision == "int8":
            every_conv = scheme == "every-conv" or (scheme == "mixed" and not report["float_groups"])
            report.setdefault("float_groups", None if scheme == "accuracy-control" else [])  # NNCF's own choice
            report["speed_ms_batch1"] = _speeds(runtime, chosen, frames.crops[:1], every_conv, log)
        meta = {**metadata, "quantization": {
            "format": fmt, "precision": precision, "scheme": scheme if precision == "int8" else None,
            "float_precision": saved_precision, "rule": dataclasses.asdict(rule), "frames": frames.source,
            "calibration": calibration.source if precision == "int8" else None, "judged": change.to_dict(),
            **report}}
        return runtime.save(chosen, out, meta, saved_precision), change


def _groups(onnx_path: Path, *, with_adds: bool) -> dict[str, tuple[str, ...]]:
    import onnx

    groups = layer_groups(onnx.load(str(onnx_path)))
    if not with_adds:  # ONNX Runtime's QDQ quantises the convolutions only
        groups.pop(RESIDUAL_ADDS, None)
    return groups


def _speeds(runtime: Any, chosen: Runner, crop: np.ndarray, every_conv: bool, log: Callable[[str], None]) -> dict:
    """Batch-1 ms of float32, every-conv int8 and the chosen file (which ``every_conv`` may be), side by side."""
    every = chosen if every_conv else runtime.quantize(frozenset())
    ms = {"float32": batch1_ms(runtime.floating("f32"), crop), "every_conv_int8": batch1_ms(every, crop),
          "this_file": batch1_ms(chosen, crop)}
    log(f"speed at batch 1: float32 {ms['float32']:.2f} ms, every-conv int8 {ms['every_conv_int8']:.2f} ms, this "
        f"file {ms['this_file']:.2f} ms ({ms['every_conv_int8'] / ms['this_file']:.0%} of every-conv int8's speed, "
        f"{ms['float32'] / ms['this_file']:.1f}x float32)")
    return {k: round(v, 3) for k, v in ms.items()}
