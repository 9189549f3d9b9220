"""``a2j demo``'s steps: render, train, test, figures, metrics."""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from a2j.checkpoint import load_checkpoint
from a2j.data.readers import open_dataset
from a2j.data.synth import write_dataset
from a2j.data.synth.generate import default_workers
from a2j.demo.callbacks import progress_callback, slowdown_callback
from a2j.demo.config import demo_config
from a2j.demo.cpuload import cores_in_use, load_average
from a2j.demo.figures import write_figures
from a2j.demo.settings import DemoSettings
from a2j.evaluation.baseline import mean_pose_baseline
from a2j.fileio import atomic_write, lock_folder, write_json_atomic
from a2j.inference.predictor import Predictor
from a2j.inference.split import SplitPredictions, predict_split, score_presence, score_split, write_predictions
from a2j.models.backbone import fetch_imagenet
from a2j.training.run import train

__all__ = ["run_demo"]


def _say(message: str) -> None:
    print(f"[a2j demo] {message}", flush=True)


def _generate(s: DemoSettings, root: Path) -> float:
    marker = root.parent / "a2j-demo-data.json"  # beside, not inside, the synth output folder
    wanted = {"frames": s.frames, "test_frames": s.test_frames, "seed": s.seed,
              **({"empty_fraction": s.empty_fraction} if s.presence else {})}
    try:
        reuse = json.loads(marker.read_text()) == wanted
    except (OSError, ValueError):  # absent, or unreadable: render again
        reuse = False
    if reuse:
        _say(f"1/5 synthetic data: reusing {root} ({s.frames} training + {s.test_frames} test frames)")
        return 0.0
    frames, test_frames = s.rendered(s.frames), s.rendered(s.test_frames)
    empty = ", a quarter of them without a hand (for the presence head)" if s.presence else ""
    _say(f"1/5 synthetic data: rendering {frames} training + {test_frames} test hand frames{empty} in the NYU "
         f"layout (640x480 depth PNGs, joint_data.mat, centre files) into {root} ...")
    start = time.perf_counter()
    # Remove the marker first, so that a render interrupted half-way is never taken for a finished one.
    marker.unlink(missing_ok=True)
    summary = write_dataset("nyu", root, frames=frames, test_frames=test_frames, seed=s.seed,
                            progress=s.progress, workers=default_workers(), empty_fraction=s.empty_fraction)
    write_json_atomic(marker, wanted)
    _say(summary.line())
    return time.perf_counter() - start


def run_demo(s: DemoSettings) -> dict[str, Any]:
    """Run every step; returns the metrics dict written to ``out/metrics.json``."""
    if s.frames < 10 or s.test_frames < 1 or s.epochs < 1 or s.threads < 1 or not s.lr > 0:
        raise ValueError("demo: frames must be >= 10, test frames, epochs and threads >= 1, lr > 0")
    with lock_folder(s.out, "demo") as out:
        return _run(s, out)


def _run(s: DemoSettings, out: Path) -> dict[str, Any]:
    t_start = time.perf_counter()
    torch.set_num_threads(s.threads)
    root, run_dir = out / "data", out / "run"

    in_use = cores_in_use()
    if s.threads > 1 and in_use is not None and in_use >= 0.5:
        # OpenMP threads wait for each other at every barrier when other processes take cores; load
        # that comes later is seen by the slowdown note instead
        _say(f"note: the CPU is busy (other processes use {in_use:.1f} of {os.cpu_count()} cores now); "
             f"{s.threads} torch threads then wait for each other and training is several times slower: "
             "--threads 1 is faster on a busy machine")
    if s.pretrained:
        # Fetch the ImageNet weights before rendering, so that an offline machine fails in seconds.
        fetch_imagenet(s.backbone)
    gen_seconds = _generate(s, root)

    config = demo_config(s, root, run_dir)
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a fresh run each time; the data are reused
    trunk = f"{s.backbone} (ImageNet-initialised)" if s.pretrained else s.backbone
    _say(f"2/5 training: A2J {trunk} at {s.input_size}x{s.input_size} with {s.head_channels}-channel heads, "
         f"{s.epochs} epochs, batch "
         f"{s.batch_size}, Adam lr {s.lr:g} ({s.schedule} schedule), in-plane loss factor {config.loss.alpha:.4g}, "
         f"{config.trainer.precision}, {s.threads} CPU threads (logs and checkpoints in {run_dir})")
    t_train = time.perf_counter()
    callbacks = (slowdown_callback(s.threads), *((progress_callback(),) if s.progress else ()))
    result = train(config, log=_say, callbacks=callbacks)
    train_seconds_used = time.perf_counter() - t_train
    weights = result.exported.get("best") or result.exported.get("last")
    if weights is None:
        raise RuntimeError(f"training wrote no weights into {run_dir}")
    checkpoint = out / "a2j_demo.safetensors"
    with open(weights, "rb") as src, atomic_write(checkpoint, "wb", fsync=True) as dst:
        shutil.copyfileobj(src, dst)
    best = float("nan") if result.best_score is None else result.best_score
    _say(f"training done in {train_seconds_used / 60:.1f} min ({train_seconds_used / s.epochs:.1f} s per epoch), "
         f"{result.global_step} steps; best validation {result.monitor} = {best:.2f}")

    model, meta = load_checkpoint(checkpoint)
    test_reader = open_dataset("nyu", root, split="test")
    hands = int(test_reader.present.sum())
    empty = "" if hands == len(test_reader) else f" ({hands} with a hand, {len(test_reader) - hands} without)"
    _say(f"3/5 testing on the {len(test_reader)} held-out synthetic test frames{empty} ...")
    train_reader = open_dataset("nyu", root, split="train")
    preds = predict_split(model, meta, test_reader, batch_size=32, keep_anchors=6, progress=s.progress)
    write_predictions(out / "predictions_test.txt", preds, "uvd-txt")
    a2j = score_split(preds, test_reader)[0]
    baseline = SplitPredictions(mean_pose_baseline(train_reader, test_reader, preds.spec), None, preds.crops,
                                preds.spec, preds.frames)
    base = score_split(baseline, test_reader)[0]
    presence = None
    if s.presence:
        presence = score_presence(Predictor(checkpoint, device="cpu"), test_reader, progress=s.progress)

    _say("4/5 figures: success-rate curve and predictions with informative anchors ...")
    write_figures(out, preds.spec, {"A2J (demo)": a2j, "mean training pose": base}, preds, test_reader, 4)

    total = time.perf_counter() - t_start
    metrics = {
        "mean_error_mm": a2j["mean_error_mm"],
        "baseline_mean_error_mm": base["mean_error_mm"],
        "improvement_factor": base["mean_error_mm"] / a2j["mean_error_mm"],
        "baseline": "mean training pose in crop coordinates (u, v crop px, d - centre depth), mapped back "
                    "through each test frame's crop",
        "per_joint_error_mm": a2j["per_joint_error_mm"],
        "joint_confidence": a2j["joint_confidence"],
        "success_rate": a2j["success_rate"],
        "baseline_success_rate": base["success_rate"],
        "test_frames": a2j["num_frames"],
        "epochs": s.epochs,
        "steps": result.global_step,
        "seconds": {"generate": round(gen_seconds, 1), "train": round(train_seconds_used, 1),
                    "train_per_epoch": round(train_seconds_used / s.epochs, 2), "total": round(total, 1)},
        "load_average_1min": load_average(),
        "settings": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(s).items()},
        "checkpoint": checkpoint.name,
        **({"presence": presence} if presence else {}),
    }
    write_json_atomic(out / "metrics.json", metrics)
    _say(f"5/5 results: mean error {metrics['mean_error_mm']:.2f} mm, mean-pose baseline "
         f"{metrics['baseline_mean_error_mm']:.1f} mm ({metrics['improvement_factor']:.1f}x better), after "
         f"{s.epochs} epochs in {total / 60:.1f} min (the figure depends on the settings and seed only, the time "
         f"on the machine's load: 1-minute load average now {metrics['load_average_1min']})")
    conf = metrics["joint_confidence"]
    _say(f"joint confidence: Spearman {conf['spearman']:+.3f} with the joint's error; the {100 * conf['share']:.0f} % "
         f"least confident joints err {conf['least_confident_error']:.1f} mm, the rest {conf['rest_error']:.1f} mm")
    if presence:
        _say(f"presence: ROC AUC {presence['roc_auc']:.4f}, false positives at 99 % recall "
             f"{100 * presence['fpr_at_99_recall']:.1f} %, at the threshold {presence['threshold']:g} "
             f"{100 * presence['fpr_at_threshold']:.1f} % with {100 * presence['recall_at_threshold']:.1f} % of the "
             f"hands kept ({presence['frames_without_hand']} test frames without a hand, each cropped where the "
             "automatic detector looks)")
    _say(f"wrote {out}/metrics.json, success_rate.png, predictions.png, predictions_test.txt, {checkpoint.name}")
    _say(f"next: a2j test --dataset nyu --data-root {root} --checkpoint {checkpoint} --out {out}/test.txt")
    return metrics
