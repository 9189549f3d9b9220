"""``--backend auto``: the fastest runtime for a checkpoint on this CPU within the accuracy rule.

A short probe, run every time (nothing is cached): each candidate — torch eager float32, ONNX
Runtime float32, OpenVINO float32 and, where the CPU computes it natively, OpenVINO bfloat16 — is
built for the checkpoint, run on ``frames`` rendered frames of its dataset, compared with eager
float32 (:func:`a2j.runtime.accuracy.joint_change`) and timed at batch 1 (median of a few runs,
the candidates taking turns). The fastest candidate that keeps the accuracy rule
(:class:`a2j.runtime.accuracy.AccuracyRule`, the one ``a2j export`` applies, on the same
labelled rendered frames) wins; the choice and the reasons (the figure that refused a candidate)
are printed. int8 is not probed (the mixed recipe takes a minute or more): export an int8 file
with ``a2j export --precision int8``, which applies the same rule, and run that file.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from a2j.checkpoint.metadata import preprocessing_of, spec_from_metadata
from a2j.data.specs import DatasetSpec
from a2j.runtime.accuracy import AccuracyRule, joint_change
from a2j.runtime.evalset import synthetic_eval_set
from a2j.runtime.openvino import cpu_has_bf16
from a2j.runtime.registry import PROBED
from a2j.runtime.runner import Runner, interleaved_ms, run_batched
from a2j.runtime.runners import build_runner

__all__ = ["fastest_runner"]


def _candidates(model: torch.nn.Module, metadata: dict, threads: int | None, workdir: Path) -> dict[str, Runner]:
    """The probed runtimes (registry ``probed``) this installation has, each built by ``build_runner``."""
    out: dict[str, Runner] = {}
    for name in PROBED:
        try:
            if name == "openvino-bf16" and not cpu_has_bf16():  # emulated bf16 is slower than float32
                continue
            out[name] = build_runner(name, model, metadata, workdir=workdir, threads=threads)
        except ImportError:  # an optional extra (onnx / onnxruntime / openvino) not installed
            continue
    return out


def fastest_runner(model: torch.nn.Module, metadata: dict, *, rule: AccuracyRule | None = None,
                   threads: int | None = None, frames: int = 100, iters: int = 7,
                   log: Callable[[str], None] = print, spec: DatasetSpec | None = None) -> Runner:
    """The runner of the fastest backend within ``rule`` (its ``name`` says which),
    judged on ``frames`` rendered frames of the model's dataset (100, not the export's 400: the probe
    runs before every ``--backend auto`` session, and float runtimes move joints by micrometres).
    ``spec``: the one the caller made from ``metadata`` (default: made here)."""
    rule = rule or AccuracyRule()
    spec = spec or spec_from_metadata(metadata)
    data = synthetic_eval_set(spec, frames, seed=1, mode=preprocessing_of(metadata))
    with tempfile.TemporaryDirectory(prefix="a2j-fastest-") as tmp:
        runs = _candidates(model.eval(), metadata, threads, Path(tmp))
    reference = run_batched(runs["torch"], data.crops)
    times = interleaved_ms(  # after a warm-up: first-call allocations, kernel selection
        runs, np.ascontiguousarray(data.crops[:1]), warmup=1, iters=iters)
    report, allowed = [], {}
    for name, run in runs.items():
        ms = times[name]
        joints = run_batched(run, data.crops)
        refusal = rule.refusal(joint_change(joints, reference, data, spec))
        report.append(f"{name} {ms:.1f} ms/frame" + ("" if refusal is None else f" (refused: {refusal})"))
        if refusal is None:
            allowed[name] = ms
    best = min(allowed, key=allowed.get)
    log(f"--backend auto: probed at batch 1, judged on {frames} rendered {spec.name} frames (rule: "
        f"{rule.describe(data.joints_xyz is not None)}): " + "; ".join(report))
    log(f"--backend auto: picked {best} ({allowed[best]:.1f} ms/frame, the fastest within the rule)")
    return runs[best]
