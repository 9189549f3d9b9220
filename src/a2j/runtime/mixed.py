"""int8 with the layers that move the joints most kept in float: the recipe behind ``--precision int8``.

Measured on trained A2J models (docs/benchmarks.md, issue 24), sensitivity to int8 is concentrated:
the stem convolution and the first stage move the joints most, the heads little. So the recipe

1. quantises every convolution (and, in OpenVINO, the residual additions) and judges the file by
   the accuracy rule (:class:`a2j.runtime.accuracy.AccuracyRule`) on the rule frames; if it
   passes, that file is the result;
2. otherwise ranks the layer groups (:func:`layer_groups`: the stem, each stage, each head, the
   residual additions) by how far quantising that group alone moves the joints on the calibration
   frames (mean 3D joint change, mm; crop px in 2D);
3. keeps the most sensitive groups in float, one more at a time, until the rule holds; the fewest
   that meet it win. When every group would have to stay float there is no int8 file to give:
   :class:`a2j.runtime.accuracy.AccuracyRuleError`, naming the figure.

The runtime-specific part (OpenVINO / NNCF, ONNX Runtime QDQ) is a ``quantize(float_groups)``
function handed in by :mod:`a2j.runtime.openvino` and :func:`a2j.runtime.export.quantize_onnx`; the decoding
(softmax over anchors, weighted sums) is never quantised by either.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from a2j.data.specs import DatasetSpec
from a2j.runtime.accuracy import AccuracyRule, AccuracyRuleError, JointChange, joint_change
from a2j.runtime.evalset import EvalSet
from a2j.runtime.runner import Runner, run_batched

__all__ = ["layer_groups", "RESIDUAL_ADDS", "MixedResult", "mixed_precision"]

#: The group of the trunk's residual additions (their own group: NNCF quantises both inputs of each add).
RESIDUAL_ADDS = "residual adds"
_STEM = ("conv1", "bn1", "relu", "maxpool")
_SCOPES = "pkg.torch.onnx.name_scopes"


def _module_of(node: Any) -> str | None:
    """The deepest a2j module (``backbone.layer1.0.conv1``) an ONNX node of the dynamo exporter came from."""
    text = next((p.value for p in node.metadata_props if p.key == _SCOPES), None)
    if text is None:
        return None
    try:
        scopes = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return None
    modules = [s[len("model."):] for s in scopes if isinstance(s, str) and s.startswith("model.")]
    return max(modules, key=len) if modules else None


def _group_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "backbone":
        return parts[0] if parts[0].endswith("_head") else None  # None: the decoding
    if len(parts) < 2 or parts[1] in _STEM:
        return "stem"
    if parts[1] == "features" and len(parts) > 2:  # MobileNetV3: one group per block
        return "stem" if parts[2] == "0" else f"features.{parts[2]}"
    return parts[1]


def layer_groups(proto: Any) -> dict[str, tuple[str, ...]]:
    """Group name -> ONNX node names of an A2J graph from ``a2j.runtime.export.export_onnx``
    (dynamo exporter), in network order: ``stem``, ``layer1`` … ``layer4`` (``features.N`` for
    MobileNetV3), ``offset_head``, ``depth_head``, ``proposal_head``, and :data:`RESIDUAL_ADDS` (the
    trunk's additions of two computed tensors). Decoding nodes belong to no group."""
    constants = {i.name for i in proto.graph.initializer}
    constants |= {o for n in proto.graph.node if n.op_type == "Constant" for o in n.output}
    groups: dict[str, list[str]] = {}
    convs = 0
    for node in proto.graph.node:
        module = _module_of(node)
        group = None if module is None else _group_of(module)
        convs += node.op_type == "Conv"
        if group is None:
            continue
        if node.op_type == "Add" and module.startswith("backbone") and not constants & set(node.input):
            group = RESIDUAL_ADDS
        groups.setdefault(group, []).append(node.name)
    if convs and not groups:
        raise RuntimeError("the ONNX graph carries no module scopes (pkg.torch.onnx.name_scopes): a2j's mixed "
                           "int8 recipe needs the graph of torch.onnx.export(dynamo=True)")
    return {g: tuple(names) for g, names in groups.items()}


@dataclass
class MixedResult:
    """The file the recipe chose: ``float_groups`` kept in float (network order), its ``change`` on the
    rule frames, every-convolution int8's ``every_conv`` change, and each group's ``sensitivity``."""

    candidate: Runner
    float_groups: tuple[str, ...]
    change: JointChange
    every_conv: JointChange
    sensitivity: dict[str, float] = field(default_factory=dict)

    def report(self) -> dict:
        """What goes into the file's metadata (``quantization``)."""
        return {"float_groups": list(self.float_groups),
                "sensitivity": {g: round(v, 4) for g, v in self.sensitivity.items()},
                "change": self.change.to_dict(), "every_conv": self.every_conv.to_dict()}


def _change_figure(change: JointChange) -> float:
    return change.mean_mm if change.mean_mm is not None else change.mean_px


def mixed_precision(quantize: Callable[[frozenset[str]], Runner], groups: Sequence[str], *,
                    calibration: EvalSet, calibration_reference: np.ndarray, frames: EvalSet,
                    reference: np.ndarray, spec: DatasetSpec, rule: AccuracyRule,
                    log: Callable[[str], None] = print) -> MixedResult:
    """Run the recipe (module docstring). ``quantize(float_groups)`` returns the int8 model with those
    groups in float; ``*reference``: float32 joints (N, K, C) of the calibration and rule ``frames``."""
    def judge(candidate: Runner, what: str) -> JointChange:
        change = joint_change(run_batched(candidate, frames.crops), reference, frames, spec)
        verdict = rule.refusal(change)
        log(f"int8 {what}: {change.describe()} — {'within the rule' if verdict is None else verdict}")
        return change

    every = quantize(frozenset())
    every_change = judge(every, "every layer group")
    if rule.within(every_change):
        return MixedResult(every, (), every_change, every_change)
    sensitivity: dict[str, float] = {}
    for i, group in enumerate(groups, start=1):  # a line per group: each takes seconds to calibrate
        alone = quantize(frozenset(groups) - {group})
        moved = joint_change(run_batched(alone, calibration.crops), calibration_reference, calibration, spec)
        sensitivity[group] = _change_figure(moved)
        log(f"int8 sensitivity {i}/{len(groups)}: {group} alone in int8 moves the joints by "
            f"{sensitivity[group]:.3f} {'mm' if moved.mean_mm is not None else 'crop px'}")
    ranked = sorted(groups, key=lambda g: -sensitivity[g])
    unit = "mm" if every_change.mean_mm is not None else "crop px"
    log("int8 sensitivity (mean joint change when only this group is int8, calibration frames): "
        + ", ".join(f"{g} {sensitivity[g]:.3f} {unit}" for g in ranked))
    last = every_change
    for k in range(1, len(ranked)):
        kept = frozenset(ranked[:k])
        candidate = quantize(kept)
        ordered = tuple(g for g in groups if g in kept)
        change = judge(candidate, f"with {', '.join(ordered)} in float")
        if rule.within(change):
            return MixedResult(candidate, ordered, change, every_change, sensitivity)
        last = change
    raise AccuracyRuleError(f"int8 breaks the accuracy rule even with every layer group but "
                            f"{ranked[-1]} in float: {rule.refusal(last)}")
