"""`a2j benchmark model`: speed of A2J per backbone, input size, batch size and backend.

Per row: the paper's latency split — reading + cropping one frame (file read from disk, crop
around the given prior, normalisation) and forward + decoding (network and anchor
aggregation) — frames per second, GFLOP per frame (counted by ``FlopCounterMode``: a
multiply-add is 2 FLOP) and the achieved GFLOP/s next to the machine's float32 ceiling timed in
the same run: the faster of a large matrix product (MKL) and a ResNet-sized 3x3 convolution
(oneDNN, the library the CPU runtimes convolve with), as a matrix product alone understates CPUs
whose convolution kernels outrun their sgemm. Each backend's joints are compared with eager
float32 on the same crops (``max_abs_diff_px``) and with a float64 evaluation of the same
network (``max_abs_diff_fp64_px``; eager float32's own distance from it is the float32 noise
floor), and on a labelled synthetic test set (frames
rendered by ``a2j.data.synth``, cropped around their label-derived prior) each backend's mean 3D
error (``mean_error_mm``) and its change against eager (``mean_error_delta_mm``). The int8
calibration uses other rendered frames of the same kind.

Models are randomly initialised (seeded) unless ``--checkpoint`` is given: speed does not depend
on the weights, but int8 accuracy does, so int8 numbers on random weights are only indicative.
"""

from __future__ import annotations

import copy
import dataclasses
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from a2j.checkpoint import load_checkpoint
from a2j.checkpoint.metadata import metadata_for, preprocessing_of, spec_from_metadata
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.frames import read_depth
from a2j.data.specs import DATASETS, DatasetSpec
from a2j.data.synth import synth_frame
from a2j.data.synth.scene import preset_for_spec
from a2j.fileio import write_json_atomic, write_png
from a2j.models import build_a2j
from a2j.runtime.accuracy import AccuracyRule, AccuracyRuleError, joint_change
from a2j.runtime.evalset import EvalSet, synthetic_eval_set
from a2j.runtime.registry import BACKENDS, CUDA_BACKENDS, RULE_FRAMES
from a2j.runtime.runner import interleaved_ms, run_batched, time_call
from a2j.runtime.runners import available_cpu_backends, build_runner

__all__ = ["ModelBenchmarkSettings", "benchmark_rows", "write_json", "count_gflop", "matmul_gflops", "conv_gflops",
           "float32_ceiling",
           "format_table", "float64_joints"]


@dataclass(frozen=True)
class ModelBenchmarkSettings:
    """What ``a2j benchmark model`` measures (its options, parsed by ``a2j.cli.benchmark``)."""

    backbones: tuple[str, ...] = ("resnet18", "resnet50")
    sizes: tuple[int, ...] = (176, 288)
    batches: tuple[int, ...] = (1, 8)
    backends: tuple[str, ...] | None = None  # None: every CPU backend installed, plus CUDA ones with a GPU
    joints: int | None = None                # K; None: that of the first dataset with the input size
    checkpoint: str | None = None            # a trained checkpoint instead of random weights
    threads: int = 1
    warmup: int = 3
    iters: int = 10
    eval_crops: int = 16
    calibration: int = 32

    def __post_init__(self) -> None:
        for name in ("threads", "iters", "eval_crops", "calibration"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.warmup < 0 or any(b < 1 for b in self.batches) or any(s < 16 or s % 16 for s in self.sizes):
            raise ValueError("--warmup must be >= 0, --batches >= 1 and --sizes multiples of 16")
        unknown = [b for b in self.backends or () if b not in BACKENDS]
        if unknown:
            raise ValueError(f"unknown backend(s) {', '.join(unknown)}; known: {', '.join(BACKENDS)}")


def matmul_gflops(n: int = 2048, *, device: str = "cpu", iters: int = 5) -> float:
    """Achieved GFLOP/s of an n×n float32 matrix product (2n³ FLOP): the ceiling for the table."""
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)

    def run() -> None:
        a @ b
        if device == "cuda":
            torch.cuda.synchronize()

    seconds = time_call(run, warmup=2, iters=iters)
    return 2.0 * n**3 / seconds / 1e9


def conv_gflops(*, channels: int = 256, size: int = 28, batch: int = 4, device: str = "cpu", iters: int = 5) -> float:
    """Achieved GFLOP/s of a float32 3x3 convolution, ``channels`` in and out, stride 1, on a
    (``batch``, ``channels``, ``size``, ``size``) tensor: 2 x 9 C² H W B FLOP (the work of a ResNet
    stage); on the CPU, torch runs it through oneDNN."""
    conv = torch.nn.Conv2d(channels, channels, 3, padding=1, bias=False).to(device).eval()
    x = torch.randn(batch, channels, size, size, device=device)

    def run() -> None:
        with torch.no_grad():
            conv(x)
        if device == "cuda":
            torch.cuda.synchronize()

    seconds = time_call(run, warmup=2, iters=iters)
    return 2.0 * 9 * channels**2 * size**2 * batch / seconds / 1e9


def float32_ceiling(device: str = "cpu") -> tuple[float, str]:
    """The faster of :func:`matmul_gflops` and :func:`conv_gflops` on ``device``, and which it was."""
    matmul, conv = matmul_gflops(device=device), conv_gflops(device=device)
    return (conv, "3x3 convolution") if conv > matmul else (matmul, "2048^3 matmul")


def count_gflop(model: torch.nn.Module, input_size: int) -> float:
    """GFLOP of one forward pass + decoding at batch 1 (multiply-add = 2 FLOP)."""
    from torch.utils.flop_counter import FlopCounterMode

    x = torch.zeros(1, 1, input_size, input_size)
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        model.eval()(x)
    return counter.get_total_flops() / 1e9


def _spec_for(size: int, joints: int | None) -> DatasetSpec:
    """The first dataset whose network input is ``size`` (hands 176, bodies 288), resized if needed."""
    spec = next((s for s in DATASETS.values() if s.input_size == size), None)
    if spec is None:  # an unusual size: borrow the hand facts, change only the input size
        spec = dataclasses.replace(next(iter(DATASETS.values())), input_size=size)
    if joints is not None and joints != spec.num_joints:
        spec = dataclasses.replace(spec, joint_names=tuple(f"joint {i}" for i in range(joints)), skeleton=())
    return spec


def _prep_ms(spec: DatasetSpec, workdir: Path, *, warmup: int, iters: int) -> float:
    """ms per frame to read a native-size frame file and crop it around its prior (as the paper's 1.5 ms)."""
    frame = synth_frame(preset_for_spec(spec), 3, "test", 0)
    center, box = frame.center, frame.box  # hands: centre; bodies: box
    path = _write_native(spec, frame.depth, workdir)

    def run() -> None:
        frame = read_depth(path)
        crop = compute_crop(spec, center=center, box=box)
        crop_depth(frame, crop, spec)

    return 1000.0 * time_call(run, warmup=warmup, iters=iters)


def _write_native(spec: DatasetSpec, depth: np.ndarray, workdir: Path) -> Path:
    """The frame in its dataset's usual file: 16-bit PNG (mm), ITOP-style HDF5 (m), 8-bit PNG (uint8)."""

    if spec.depth_unit == "m":
        import h5py

        path = workdir / f"{spec.name}_depth_map.h5"
        with h5py.File(path, "w") as f:
            f.create_dataset("data", data=depth[None].astype(np.float16))
        return path
    path = workdir / f"{spec.name}.png"
    dtype = np.uint16 if spec.depth_unit == "mm" else np.uint8
    return write_png(path, np.round(depth).astype(dtype))


def _load_model(settings: ModelBenchmarkSettings, backbone: str,
                size: int) -> tuple[torch.nn.Module, dict, DatasetSpec]:
    if settings.checkpoint:
        model, meta = load_checkpoint(settings.checkpoint, dataset=getattr(settings, "dataset", None))
        spec = spec_from_metadata(meta, source=settings.checkpoint)  # custom-data checkpoints too
        return model.eval(), meta, spec
    spec = _spec_for(size, settings.joints)
    torch.manual_seed(0)
    model = build_a2j(backbone, num_joints=spec.num_joints, depth=not spec.is_2d, input_size=size).eval()
    # the full metadata of a checkpoint: the int8 backends export and read back a file carrying it
    meta = metadata_for(spec, backbone, input_size=size)
    return model, meta, spec


def float64_joints(model: torch.nn.Module, crops: np.ndarray, chunk: int = 8) -> np.ndarray:
    """(N, K, 3|2) joints of ``model`` on ``crops`` computed in float64: trunk and heads in float64,
    the aggregation redone here in NumPy float64 (the model's own aggregation runs in float32)."""
    m64 = copy.deepcopy(model).double().eval()
    anchors = m64.anchors.double().numpy()                                       # (A, 2)
    out = []
    with torch.no_grad():
        for i in range(0, len(crops), chunk):
            o = m64(torch.from_numpy(crops[i : i + chunk]).double())
            logits = o.anchor_logits.double().numpy()                            # (B, A, K)
            w = np.exp(logits - logits.max(axis=1, keepdims=True))
            w /= w.sum(axis=1, keepdims=True)
            uv = np.einsum("bak,bakc->bkc", w, anchors[None, :, None, :] + o.offsets.double().numpy())
            if o.depths is not None:
                uv = np.concatenate([uv, np.einsum("bak,bak->bk", w, o.depths.double().numpy())[..., None]], -1)
            out.append(uv)
    return np.concatenate(out)


def _tile(crops: np.ndarray, batch: int) -> np.ndarray:
    reps = -(-batch // len(crops))
    return np.ascontiguousarray(np.concatenate([crops] * reps)[:batch])


def benchmark_rows(settings: ModelBenchmarkSettings, log: Callable[[str], None] = print) -> list[dict]:
    """Run the whole grid; one dict per (backbone, size, batch, backend)."""
    torch.set_num_threads(settings.threads)
    if settings.backends is None:
        backends = list(available_cpu_backends() + (CUDA_BACKENDS if torch.cuda.is_available() else ()))
    else:
        backends = list(settings.backends)
    if not torch.cuda.is_available():
        skipped = [b for b in backends if b in CUDA_BACKENDS]
        if skipped:
            log(f"no CUDA device: skipping {', '.join(skipped)}")
        backends = [b for b in backends if b not in CUDA_BACKENDS]
    batches = list(settings.batches)
    grid = [(None, None)] if settings.checkpoint else [(b, s) for b in settings.backbones for s in settings.sizes]
    ceiling, by = float32_ceiling()
    gpu_ceiling, gpu_by = float32_ceiling("cuda") if any(b in CUDA_BACKENDS for b in backends) else (None, "")
    log(f"threads={settings.threads}  float32 ceiling: {ceiling:.1f} GFLOP/s (CPU, {by})"
        + (f", {gpu_ceiling:.1f} GFLOP/s (CUDA, {gpu_by})" if gpu_ceiling else ""))
    if settings.eval_crops < RULE_FRAMES:
        log(f"note: the rule column is judged on --eval-crops {settings.eval_crops} frames; the rule's p95 wants "
            f"{RULE_FRAMES} (a2j export and a2j benchmark accuracy judge on {RULE_FRAMES})")
    rows: list[dict] = []
    for backbone, size in grid:
        model, meta, spec = _load_model(settings, backbone, size)
        backbone, size = meta["architecture"], int(meta["input_size"])
        gflop = count_gflop(model, size)
        with tempfile.TemporaryDirectory(prefix="a2j-bench-") as tmp:
            workdir = Path(tmp)
            prep = _prep_ms(spec, workdir, warmup=settings.warmup, iters=max(settings.iters, 20))
            mode = preprocessing_of(meta)
            evalset = synthetic_eval_set(spec, settings.eval_crops, seed=2, mode=mode)
            calibration = synthetic_eval_set(spec, settings.calibration, seed=1, mode=mode)
            crops = evalset.crops
            exact = float64_joints(model, crops)
            runners, setup_s = {}, {}
            for backend in ["torch"] + [b for b in backends if b != "torch"]:  # torch eager: always, the reference
                t0 = time.perf_counter()
                try:
                    runners[backend] = build_runner(backend, model, meta, workdir=workdir, threads=settings.threads,
                                                    calibration=calibration, spec=spec, log=lambda _: None)
                except AccuracyRuleError as err:  # the mixed int8 recipe found no file within the rule
                    log(f"{backbone} {size}: {backend}: no row: {err}")
                    continue
                setup_s[backend] = time.perf_counter() - t0
            for batch in batches:
                joints = {name: run_batched(run, crops, batch) for name, run in runners.items()}
                ms = interleaved_ms(runners, _tile(crops, batch), warmup=settings.warmup, iters=settings.iters)
                for backend in [b for b in runners if b in backends]:
                    rows.append(_row(spec, meta, backend, batch, prep, ms[backend] / batch, gflop, ceiling,
                                     gpu_ceiling, joints[backend], joints["torch"], ms["torch"] / batch,
                                     setup_s[backend], settings.threads, evalset, exact))
                    log(format_table([rows[-1]], header=len(rows) == 1))
            del runners
    return rows


def _row(spec: DatasetSpec, meta: dict, backend: str, batch: int, prep: float, fwd: float, gflop: float,
         ceiling: float, gpu_ceiling: float | None, joints: np.ndarray, ref: np.ndarray, eager_fwd: float,
         setup_s: float, threads: int, evalset: EvalSet, exact: np.ndarray) -> dict:
    diff = np.abs(joints.astype(np.float64) - ref.astype(np.float64))
    diff64 = np.abs(joints.astype(np.float64) - exact)
    row = {
        "backbone": meta["architecture"], "input_size": int(meta["input_size"]), "num_joints": int(ref.shape[1]),
        "batch": batch, "backend": backend, "device": "cuda" if backend in CUDA_BACKENDS else "cpu",
        "threads": threads, "read_crop_ms": round(prep, 3), "forward_decode_ms": round(fwd, 3),
        "fps": round(1000.0 / (prep + fwd), 2), "model_fps": round(1000.0 / fwd, 2),
        "speedup_vs_eager": round(eager_fwd / fwd, 3), "gflop_per_frame": round(gflop, 3),
        "achieved_gflops": round(gflop * 1000.0 / fwd, 2),
        "ceiling_gflops": round(gpu_ceiling if backend in CUDA_BACKENDS else ceiling, 2),
        "max_abs_diff_px": float(diff[..., :2].max()),
        "max_abs_diff_depth": float(diff[..., 2].max()) if diff.shape[-1] == 3 else None,
        "max_abs_diff_fp64_px": float(diff64[..., :2].max()),
        "eager_fp64_diff_px": float(np.abs(ref.astype(np.float64) - exact)[..., :2].max()),
        "setup_s": round(setup_s, 2),
    }
    change = joint_change(joints, ref, evalset, spec)
    if change.mean_error_mm is not None:
        row["mean_error_mm"] = round(change.mean_error_mm, 4)
        row["mean_error_delta_mm"] = round(change.mean_error_delta_mm, 4)
        row["p95_error_delta_mm"] = round(change.p95_error_delta_mm, 4)
    if change.mean_mm is not None:  # mean 3D distance between this backend's joints and eager's
        row["mean_diff_mm"] = round(change.mean_mm, 4)
    refusal = AccuracyRule().refusal(change)
    row["rule"] = "ok" if refusal is None else refusal
    return row


_COLUMNS = (("backbone", "backbone", "{}"), ("input_size", "S", "{}"), ("batch", "B", "{}"),
            ("backend", "backend", "{}"), ("read_crop_ms", "read+crop ms", "{:.2f}"),
            ("forward_decode_ms", "fwd+dec ms", "{:.2f}"), ("fps", "FPS", "{:.1f}"),
            ("model_fps", "model FPS", "{:.1f}"), ("speedup_vs_eager", "x eager", "{:.2f}"),
            ("gflop_per_frame", "GFLOP/frame", "{:.2f}"), ("achieved_gflops", "GFLOP/s", "{:.1f}"),
            ("ceiling_gflops", "f32 peak GFLOP/s", "{:.1f}"), ("max_abs_diff_px", "max|d| px", "{:.2e}"),
            ("max_abs_diff_fp64_px", "vs fp64 px", "{:.2e}"),
            ("mean_error_mm", "err mm", "{:.2f}"), ("mean_error_delta_mm", "d err mm", "{:+.4f}"),
            ("p95_error_delta_mm", "d p95 mm", "{:+.3f}"), ("rule", "rule", "{}"))
_WIDTHS = (18, 4, 3, 20, 12, 10, 7, 9, 7, 11, 8, 16, 9, 10, 8, 9, 8, 0)


def format_table(rows: Sequence[dict], header: bool = True) -> str:
    """Fixed-width text table of benchmark rows."""
    lines = []
    if header:
        lines.append(" ".join(f"{title:>{w}}" if w else f" {title}"
                              for (_, title, _), w in zip(_COLUMNS, _WIDTHS, strict=True)))
    for row in rows:
        cells = []
        for (key, _, fmt), w in zip(_COLUMNS, _WIDTHS, strict=True):
            value = row.get(key)
            text = "-" if value is None else fmt.format(value)
            cells.append(f"{text:>{w}}" if w else f" {text}")
        lines.append(" ".join(cells))
    return "\n".join(lines)


def write_json(path: str | Path, rows: list[dict], settings: ModelBenchmarkSettings) -> None:
    """``{"rows": [...], "settings": ..., versions}`` written atomically."""
    write_json_atomic(path, {"rows": rows, "command": "a2j benchmark model", "settings": dataclasses.asdict(settings),
                             "torch": torch.__version__, "cuda": torch.cuda.is_available()})
