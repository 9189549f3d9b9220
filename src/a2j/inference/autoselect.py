"""``--backend auto``: the fastest runtime for a checkpoint on this CPU within its accuracy budget.

A short probe, run every time (nothing is cached): each candidate — torch eager float32, ONNX
Runtime float32, OpenVINO float32 and, where the CPU computes it natively, OpenVINO bfloat16 — is
built for the checkpoint, run on ``frames`` rendered frames of its dataset, compared with eager
float32 (:func:`a2j.inference.accuracy.joint_change`) and timed at batch 1 (median of a few runs,
the candidates taking turns). The fastest candidate whose change keeps the budget wins; the
choice and the reasons are printed. int8 is not probed (calibration takes tens of seconds):
export an int8 IR with ``a2j export --format openvino --precision int8``, which checks the same
budget, and run that file.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from a2j.checkpoint.metadata import preprocessing_of, spec_from_metadata
from a2j.inference.accuracy import AccuracyBudget, joint_change
from a2j.inference.backends import build_runner
from a2j.inference.evalset import synthetic_eval_set
from a2j.inference.openvino import cpu_has_bf16
from a2j.inference.registry import PROBED

__all__ = ["fastest_runner"]

Run = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _candidates(model: torch.nn.Module, metadata: dict, threads: int | None, workdir: Path) -> dict[str, Run]:
    """The probed runtimes (registry ``probed``) this installation has, each built by ``build_runner``."""
    out: dict[str, Run] = {}
    for name in PROBED:
        try:
            if name == "openvino-bf16" and not cpu_has_bf16():  # emulated bf16 is slower than float32
                continue
            out[name] = build_runner(name, model, metadata, workdir=workdir, threads=threads).outputs
        except ImportError:  # an optional extra (onnx / onnxruntime / openvino) not installed
            continue
    return out


def fastest_runner(model: torch.nn.Module, metadata: dict, *, budget: AccuracyBudget | None = None,
                   threads: int | None = None, frames: int = 16, iters: int = 7,
                   log: Callable[[str], None] = print) -> tuple[Run, str]:
    """``(run, name)``: ``run(crops) -> (joints, anchor_weights)`` of the fastest backend within ``budget``."""
    budget = budget or AccuracyBudget()
    spec = spec_from_metadata(metadata)
    data = synthetic_eval_set(spec, frames, seed=1, mode=preprocessing_of(metadata))
    with tempfile.TemporaryDirectory(prefix="a2j-fastest-") as tmp:
        runs = _candidates(model.eval(), metadata, threads, Path(tmp))
    reference = runs["torch"](data.crops)[0]
    one = np.ascontiguousarray(data.crops[:1])
    times: dict[str, list[float]] = {name: [] for name in runs}
    for run in runs.values():
        run(one)  # warm-up (first-call allocations, kernel selection)
    for _ in range(iters):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run(one)
            times[name].append(1000.0 * (time.perf_counter() - t0))
    report, allowed = [], {}
    for name, run in runs.items():
        ms = float(np.median(times[name]))
        change = joint_change(run(data.crops)[0], reference, data, spec)
        ok = change.within(budget)
        report.append(f"{name} {ms:.1f} ms/frame, {change.describe()}{'' if ok else ' — over budget'}")
        if ok:
            allowed[name] = ms
    best = min(allowed, key=allowed.get)
    log(f"--backend auto: probed on {frames} rendered {spec.name} frames at batch 1 (budget {budget.mean_mm:g} mm "
        f"mean, {budget.joint_mm:g} mm largest joint): " + "; ".join(report))
    log(f"--backend auto: picked {best} ({allowed[best]:.1f} ms/frame, the fastest within the budget)")
    return runs[best], best
