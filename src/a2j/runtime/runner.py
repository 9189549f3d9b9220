"""What every runtime gives: a :class:`Runner`, run over many crops by :func:`run_batched`, timed by
:func:`time_call`.

A runner's ``outputs(crops (B, 1, S, S) float32) -> (joints (B, K, 3|2), anchor_weights (B, A, K),
presence (B,), joint_spread (B, K))`` gives NumPy arrays in crop coordinates (presence: the probability
of a hand in the crop, NaN for a model without a presence head; joint_spread: how far the anchors'
votes lie from each joint, NaN for a file exported before it) (``runner(crops)``: the joints alone),
with the work finished when it returns (CUDA synchronised), so wall-clock timing of the call is the
latency. The decoding runs inside every graph (:class:`a2j.runtime.export.DeployedA2J`); mapping to
the image is the codec's (:class:`a2j.codec.A2JCodec`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Outputs", "Runner", "run_batched", "time_call", "batch1_ms", "interleaved_ms"]

# joints (B, K, 3|2), anchor weights (B, A, K), presence (B,), joint spread (B, K)
Outputs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass
class Runner:
    """A backend ready to run. ``from_file``: its graph was read from a file (a failure is the file's);
    ``artifact``: what it runs (an int8 candidate's ONNX path or OpenVINO model, kept to be saved)."""

    name: str
    fn: Callable[[np.ndarray], Outputs]
    device: str = "cpu"
    from_file: bool = False
    artifact: Any = None

    def __call__(self, crops: np.ndarray) -> np.ndarray:
        """Joints (B, K, 3|2) of crops (B, 1, S, S)."""
        return self.fn(crops)[0]

    def outputs(self, crops: np.ndarray) -> Outputs:
        """(joints (B, K, 3|2), anchor weights (B, A, K), presence (B,), joint spread (B, K)) of crops (B, 1, S, S)."""
        return self.fn(crops)


def run_batched(run: Callable[[np.ndarray], Any], crops: np.ndarray, batch: int = 16) -> Any:
    """``run`` over ``crops`` (N, 1, S, S) in batches of ``batch``, the outputs concatenated along the
    first axis: an array for a function of arrays (a :class:`Runner`), a tuple of arrays for one of
    tuples (``Runner.outputs``)."""
    crops = np.ascontiguousarray(crops, dtype=np.float32)
    parts = [run(crops[i : i + batch]) for i in range(0, len(crops), max(1, int(batch)))]
    if parts and isinstance(parts[0], tuple):
        return tuple(np.concatenate(p) for p in zip(*parts, strict=True))
    return np.concatenate(parts)


def time_call(fn: Callable[[], object], *, warmup: int = 1, iters: int = 20) -> float:
    """Median wall-clock seconds of ``fn()`` over ``iters`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, iters)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def batch1_ms(run: Callable[[np.ndarray], object], crop: np.ndarray, *, warmup: int = 1, iters: int = 20) -> float:
    """Median ms of ``run(crop)`` on one crop (1, 1, S, S)."""
    return 1000.0 * time_call(lambda: run(crop), warmup=warmup, iters=iters)


def interleaved_ms(runs: dict[str, Callable[[np.ndarray], object]], x: np.ndarray, *, warmup: int = 1,
                   iters: int = 10) -> dict[str, float]:
    """Median ms per call of each of ``runs`` on ``x``, taking turns, so that a change in the machine's
    load (other processes) hits every runtime alike."""
    for run in runs.values():
        for _ in range(warmup):
            run(x)
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(max(1, iters)):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run(x)
            times[name].append(1000.0 * (time.perf_counter() - t0))
    return {name: float(np.median(t)) for name, t in times.items()}
