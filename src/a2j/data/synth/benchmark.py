"""Synthetic-data speed: frames per second on one core, a2j next to a baseline in the same run.

    python -m a2j.data.synth.benchmark --dataset nyu --frames 60 [--json OUT]

a2j renders each primitive only inside its projected bounding box; the baseline is the same
renderer casting every primitive over the whole frame (identical images, checked here). Times
are process CPU seconds (the machine may be shared), with wall-clock next to them. "write" is
the whole ``write_dataset`` (render, sensor, PNG/label files).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from a2j.data.synth import preset, render_frame, write_dataset
from a2j.data.synth.frames import frame_rng
from a2j.data.synth.writers import WRITERS
from a2j.fileio import write_json_atomic

__all__ = ["run_benchmark", "main"]


def _timed(fn) -> tuple[float, float]:
    cpu, wall = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - cpu, time.perf_counter() - wall


def run_benchmark(dataset: str = "nyu", frames: int = 60, seed: int = 0) -> dict:
    """Frames/s (CPU and wall) of a2j's renderer, the unculled baseline and a full dataset write."""
    if dataset not in WRITERS:
        raise ValueError(f"unknown dataset {dataset!r}; known: {', '.join(WRITERS)}")
    p = preset(WRITERS[dataset][0] or "custom-hand")
    out: dict = {"dataset": p.name, "frames": frames, "image_size": list(p.image_size)}
    results: dict[str, list] = {}
    for name, cull in (("a2j", True), ("baseline", False)):
        results[name] = []
        cpu, wall = _timed(lambda c=cull, r=results[name]: r.extend(
            render_frame(p, frame_rng(seed, "train", i), cull=c).depth for i in range(frames)))
        out[f"{name}_frames_per_s_cpu"] = frames / cpu
        out[f"{name}_frames_per_s_wall"] = frames / wall
    out["max_abs_diff"] = float(max(np.abs(a - b).max() for a, b in zip(results["a2j"], results["baseline"],
                                                                          strict=True)))
    with tempfile.TemporaryDirectory() as tmp:
        cpu, wall = _timed(lambda: write_dataset(dataset, tmp, frames, seed=seed, split="train", progress=False))
    out["write_frames_per_s_cpu"] = frames / cpu
    out["write_frames_per_s_wall"] = frames / wall
    out["speedup_cpu"] = out["a2j_frames_per_s_cpu"] / out["baseline_frames_per_s_cpu"]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m a2j.data.synth.benchmark", description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", default="nyu", help="synthetic preset / layout (default nyu)")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    r = run_benchmark(args.dataset, args.frames, args.seed)
    print(f"synthetic {r['dataset']} {r['image_size'][0]}x{r['image_size'][1]}, {r['frames']} frames, one core")
    print(f"  render  a2j (box-culled)      {r['a2j_frames_per_s_cpu']:7.1f} frames/s CPU "
          f"({r['a2j_frames_per_s_wall']:.1f} wall)")
    print(f"  render  baseline (full frame) {r['baseline_frames_per_s_cpu']:7.1f} frames/s CPU "
          f"({r['baseline_frames_per_s_wall']:.1f} wall)   same images: max |diff| {r['max_abs_diff']:g}")
    print(f"  write_dataset (render + files) {r['write_frames_per_s_cpu']:6.1f} frames/s CPU "
          f"({r['write_frames_per_s_wall']:.1f} wall)")
    print(f"  speed-up {r['speedup_cpu']:.1f}x")
    if args.json:
        write_json_atomic(args.json, r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
