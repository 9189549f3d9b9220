"""``a2j benchmark accuracy``: every low-precision backend of trained models, judged by the accuracy rule.

Models are trained by the caller's ``train`` function (``a2j benchmark accuracy`` hands over the
demo's pipeline: ``a2j synth`` frames, ``a2j train``, a fixed number of epochs) unless checkpoints
are given. Each backend runs on rendered, labelled test frames of the model's dataset (seed 2; 400
by default, as the rule wants) and is compared with eager float32 on the same crops
(:func:`a2j.runtime.accuracy.joint_change`): the growth of the mean and p95 error against the
labels, which the rule (:class:`a2j.runtime.accuracy.AccuracyRule`) judges, and the joint change
itself. int8 calibrates on other rendered frames (seed 1). A mixed-recipe backend whose export
refuses the model gets a row saying so.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from a2j.checkpoint import load_checkpoint
from a2j.checkpoint.metadata import preprocessing_of, spec_from_metadata
from a2j.runtime.accuracy import AccuracyRule, AccuracyRuleError, joint_change
from a2j.runtime.evalset import mean_error_mm, synthetic_eval_set
from a2j.runtime.registry import RULE_FRAMES
from a2j.runtime.runner import batch1_ms, run_batched
from a2j.runtime.runners import available_cpu_backends, build_runner

__all__ = ["AccuracySettings", "accuracy_report", "format_accuracy", "LOW_PRECISION_BACKENDS"]

LOW_PRECISION_BACKENDS = ("onnxruntime", "onnxruntime-int8", "onnxruntime-int8-all", "openvino", "openvino-bf16",
                          "openvino-int8", "openvino-int8-all", "openvino-int8-ac")


@dataclass(frozen=True)
class AccuracySettings:
    checkpoints: tuple[str, ...] = ()
    train: tuple[str, ...] = ("resnet50:176", "resnet18:64")   # BACKBONE:SIZE, trained when no checkpoints
    frames: int = 300
    epochs: int = 3
    workdir: str = "a2j-accuracy"
    backends: tuple[str, ...] | None = None    # None: every low-precision CPU backend installed
    test_frames: int = RULE_FRAMES
    calibration: int = 64
    rule: AccuracyRule = field(default_factory=AccuracyRule)
    threads: int = 1

    def __post_init__(self) -> None:
        if min(self.frames, self.epochs, self.test_frames, self.calibration, self.threads) < 1:
            raise ValueError("--frames, --epochs, --test-frames, --calibration and --threads must be >= 1")
        for item in self.train:
            name, _, size = item.partition(":")
            if not name or not size.isdigit() or int(size) % 16:
                raise ValueError(f"--train {item!r}: expected BACKBONE:SIZE with SIZE a multiple of 16")


# train(backbone, input_size, frames, epochs, threads, folder) -> the trained checkpoint
Trainer = Callable[[str, int, int, int, int, Path], Path]


def _train(settings: AccuracySettings, train: Trainer | None, log: Callable[[str], None]) -> list[Path]:
    if train is None:
        raise ValueError("no checkpoints given and no trainer to make them (pass train=)")
    out = []
    for item in settings.train:
        backbone, _, size = item.partition(":")
        folder = Path(settings.workdir) / f"{backbone}-{size}"
        log(f"training {backbone} at {size}x{size} on {settings.frames} synthetic hands, {settings.epochs} epochs "
            f"({folder})")
        out.append(train(backbone, int(size), settings.frames, settings.epochs, settings.threads, folder))
    return out


def _backends(settings: AccuracySettings) -> list[str]:
    if settings.backends is not None:
        return list(settings.backends)
    available = set(available_cpu_backends())
    return [b for b in LOW_PRECISION_BACKENDS if b in available]


def accuracy_report(settings: AccuracySettings, log: Callable[[str], None] = print, *,
                    train: Trainer | None = None) -> list[dict]:
    """One row per (checkpoint, backend): its figures against eager float32, and the rule's verdict.
    Without ``settings.checkpoints``, ``train`` makes one per ``settings.train`` entry."""
    torch.set_num_threads(settings.threads)
    checkpoints = [Path(c) for c in settings.checkpoints] or _train(settings, train, log)
    backends = _backends(settings)
    rows: list[dict] = []
    for ckpt in checkpoints:
        model, meta = load_checkpoint(ckpt)
        model.eval()
        spec = spec_from_metadata(meta)
        mode = preprocessing_of(meta)
        test = synthetic_eval_set(spec, settings.test_frames, seed=2, mode=mode)
        calib = synthetic_eval_set(spec, settings.calibration, seed=1, mode=mode)
        with tempfile.TemporaryDirectory(prefix="a2j-accuracy-") as tmp:
            eager = build_runner("torch", model, meta, workdir=Path(tmp), threads=settings.threads)
            reference = run_batched(eager, test.crops, 8)
            eager_error = mean_error_mm(test, reference, spec)
            eager_ms = batch1_ms(eager, test.crops[:1], warmup=3, iters=30)
            log(f"{ckpt}: {meta['architecture']} at {meta['input_size']}, eager float32 error on "
                f"{len(test.crops)} rendered test frames: {_fmt(eager_error)} mm")
            for backend in backends:
                row = {"checkpoint": str(ckpt), "backbone": meta["architecture"],
                       "input_size": int(meta["input_size"]), "backend": backend,
                       "eager_error_mm": None if eager_error is None else round(eager_error, 3)}
                try:
                    runner = build_runner(backend, model, meta, workdir=Path(tmp), threads=settings.threads,
                                          calibration=calib, spec=spec, log=lambda _: None)
                except AccuracyRuleError as err:  # the mixed recipe found no int8 file within the rule
                    rows.append({**row, "rule": f"refused: {str(err).split(': ', 2)[-1]}"})
                else:
                    change = joint_change(run_batched(runner, test.crops, 8), reference, test, spec)
                    refusal = settings.rule.refusal(change)
                    ms = batch1_ms(runner, test.crops[:1], warmup=3, iters=30)
                    rows.append({**row, **change.to_dict(), "ms_batch1": round(ms, 3),
                                 "x_eager": round(eager_ms / ms, 2), "rule": "ok" if refusal is None else refusal})
                log(format_accuracy([rows[-1]], header=len(rows) == 1))
    return rows


def _fmt(value: float | None, spec: str = "{:.2f}") -> str:
    return "-" if value is None else spec.format(value)


_COLUMNS = (("backbone", "backbone", "{}", 18), ("input_size", "S", "{}", 4), ("backend", "backend", "{}", 20),
            ("eager_error_mm", "fp32 err mm", "{:.2f}", 11), ("mean_error_delta_mm", "d mean err", "{:+.3f}", 10),
            ("p95_error_delta_mm", "d p95 err", "{:+.3f}", 9), ("mean_mm", "mean d mm", "{:.3f}", 9),
            ("p95_mm", "p95 d mm", "{:.3f}", 8), ("max_joint_mm", "max d mm", "{:.1f}", 8),
            ("ms_batch1", "ms B=1", "{:.2f}", 7), ("x_eager", "x eager", "{:.2f}", 7), ("rule", "rule", "{}", 0))


def format_accuracy(rows: Sequence[dict], header: bool = True) -> str:
    """Fixed-width table of accuracy rows."""
    lines = [" ".join(f"{t:>{w}}" if w else f" {t}" for _, t, _, w in _COLUMNS)] if header else []
    for row in rows:
        cells = []
        for key, _, fmt, w in _COLUMNS:
            value = row.get(key)
            text = _fmt(value, fmt)
            cells.append(f"{text:>{w}}" if w else f" {text}")
        lines.append(" ".join(cells))
    return "\n".join(lines)
