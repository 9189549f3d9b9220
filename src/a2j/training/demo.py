"""``a2j demo``: synthetic NYU-layout hands → a small A2J trained on the CPU → test-set numbers.

For a new user with nothing downloaded: every step uses the code paths of the real commands
(``a2j synth`` writes the native NYU layout, ``a2j train`` trains, ``a2j test`` predicts), on a
budget of a few minutes on 2 CPU cores.

The trivial baseline that the demo must beat: the mean training pose in crop coordinates.
Each training frame's joints are mapped into its (un-augmented) crop — crop pixels u, v and
depth relative to the centre, exactly the network's targets — and averaged over the training
frames; that single (K, 3) pose is then mapped back through each test frame's crop (the same
centre prior the network gets) and scored with the NYU protocol.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DemoSettings", "run_demo", "mean_pose_baseline"]


@dataclass
class DemoSettings:
    out: Path = Path("a2j-demo")
    frames: int = 1200           # synthetic training frames (10 % become the validation split)
    test_frames: int = 200       # held-out synthetic test frames
    minutes: float = 10.0        # wall-clock budget for everything; training stops early if needed
    input_size: int = 96         # crop side (multiple of 16); the paper uses 176
    epochs: int = 30
    batch_size: int = 32
    decay_at: float = 0.8        # one x0.1 learning-rate decay after this fraction of the epochs or of the time
    lr: float = 1e-3
    threads: int = 2             # torch threads (the demo targets 2 CPU cores)
    architecture: str = "resnet18"
    # "auto": bfloat16 autocast where the CPU computes it natively (AVX-512 BF16 / AMX: about
    # 1.7x faster at 96 px), else float32.
    precision: str = "auto"
    seed: int = 0
    progress: bool = True


def _say(message: str) -> None:
    print(f"[a2j demo] {message}", flush=True)


def _time_decay_callback(seconds: float, at: float = 0.75, factor: float = 0.1):
    """Decay the learning rate once when ``at`` of the training time budget has passed, unless the
    epoch schedule already did: a slow (busy) machine then still gets its fine-tuning phase
    before the budget's ``max_time`` stops training."""
    from lightning.pytorch.callbacks import Callback

    class TimeBudgetDecay(Callback):
        def __init__(self) -> None:
            self.start: float | None = None
            self.done = False

        def on_train_start(self, trainer, pl_module) -> None:
            self.start = time.perf_counter()

        def on_train_epoch_start(self, trainer, pl_module) -> None:
            # the epoch schedule's own decay counts as the one decay
            sched = trainer.lr_scheduler_configs[0].scheduler
            self.done = self.done or sched.get_last_lr()[0] < sched.base_lrs[0]

        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
            if self.done or self.start is None or time.perf_counter() - self.start < at * seconds:
                return
            for group in trainer.optimizers[0].param_groups:
                group["lr"] *= factor
            self.done = True
            _say(f"training time {at:.0%} used: learning rate x{factor:g} now (epoch {trainer.current_epoch})")

    return TimeBudgetDecay()


def mean_pose_baseline(train_reader: Any, test_reader: Any, spec: Any) -> np.ndarray:
    """(N_test, K, 3) baseline predictions: the mean training pose in crop coordinates, mapped
    back through each test crop (module docstring). Crops come from the readers' centre priors."""
    from a2j.data.crop import compute_crop, crop_to_image, joints_to_crop

    def crops(reader: Any) -> np.ndarray:
        return np.stack([compute_crop(spec, center=c, intrinsics=spec.intrinsics).to_array() for c in reader.centers])

    targets = joints_to_crop(np.asarray(train_reader.joints_uvd), crops(train_reader), size=spec.input_size)
    mean = targets.mean(axis=0)  # (K, 3)
    test_crops = crops(test_reader)
    return crop_to_image(np.broadcast_to(mean, (len(test_crops), *mean.shape)), test_crops, size=spec.input_size)


def _generate(s: DemoSettings, root: Path) -> float:
    from a2j.data.synth import write_dataset

    marker = root.parent / "a2j-demo-data.json"  # beside, not inside, the synth output folder
    wanted = {"frames": s.frames, "test_frames": s.test_frames, "seed": s.seed}
    if marker.is_file() and json.loads(marker.read_text()) == wanted:
        _say(f"1/5 synthetic data: reusing {root} ({s.frames} training + {s.test_frames} test frames)")
        return 0.0
    _say(f"1/5 synthetic data: rendering {s.frames} training + {s.test_frames} test hand frames in the NYU "
         f"layout (640x480 depth PNGs, joint_data.mat, centre files) into {root} ...")
    start = time.perf_counter()
    summary = write_dataset("nyu", root, frames=s.frames, test_frames=s.test_frames, seed=s.seed,
                            progress=s.progress)
    marker.write_text(json.dumps(wanted))
    _say(summary.line())
    return time.perf_counter() - start


def cpu_precision(choice: str = "auto") -> str:
    """The Lightning precision for CPU training: ``auto`` picks bf16-mixed where oneDNN has bf16."""
    import torch

    if choice != "auto":
        return choice
    try:
        native = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        native = False
    return "bf16-mixed" if native else "32-true"


def _train_config(s: DemoSettings, root: Path, run_dir: Path, max_seconds: float):
    from a2j.training.config import load_config

    decay = max(1, int(round(s.decay_at * s.epochs)))  # one decay late in the run
    overrides = [
        f"data.root={root}", f"data.input_size={s.input_size}", f"data.batch_size={s.batch_size}",
        "data.num_workers=1", "data.cache_frames=true", "data.val_fraction=0.1", f"data.val_seed={s.seed}",
        f"model.architecture={s.architecture}", "model.pretrained=false",
        f"optim.lr={s.lr}", f"optim.epochs={s.epochs}", f"optim.decay_every={decay}", "optim.decay_factor=0.1",
        f"trainer.run_dir={run_dir}", "trainer.accelerator=cpu", "trainer.devices=1", f"trainer.seed={s.seed}",
        f"trainer.progress_bar={str(s.progress).lower()}", "trainer.log_every_n_steps=10",
        f"trainer.max_minutes={max_seconds / 60:.3f}", f"trainer.precision={cpu_precision(s.precision)}",
    ]
    return load_config("synth-hand", overrides)


def _figures(out: Path, spec: Any, results: dict[str, dict], preds: Any, test_reader: Any, n_show: int) -> None:
    """``success_rate.png`` (demo vs baseline) and ``predictions.png`` (first test frames)."""
    from a2j.camera import uvd_to_xyz
    from a2j.evaluation.report import MethodResult, plot_curves
    from a2j.inference.draw import draw_overlay, write_png
    from a2j.models.anchors import anchor_grid

    plot_curves(spec, [MethodResult(name, out / "metrics.json", m) for name, m in results.items()],
                out / "success_rate.png", highlight=["A2J (demo)"])
    S = spec.input_size
    gt = np.asarray(test_reader.joints_uvd, dtype=np.float64)
    errors = np.linalg.norm(uvd_to_xyz(preds.uvd, spec.intrinsics) - uvd_to_xyz(gt, spec.intrinsics), axis=-1)
    anchors = anchor_grid(S, S).numpy().astype(np.float64)  # (A, 2) crop pixels
    tiles = []
    for i in range(min(n_show, 0 if preds.anchor_weights is None else len(preds.anchor_weights))):
        x0, y0, x1, y1, cd = preds.crops[i, :5]
        anchors_img = anchors * [(x1 - x0) / S, (y1 - y0) / S] + [x0, y0]
        uvd = preds.uvd[i]
        j = int(np.argmin(uvd[:, 1]))  # the joint highest in the image: usually a fingertip
        w = preds.anchor_weights[i][:, j]
        keep = w > 0.02  # the paper's informative anchors
        pad = 0.15 * (x1 - x0)
        err = errors[i].mean()
        tiles.append(draw_overlay(
            test_reader[i].load_depth(), uvd[:, :2], spec.skeleton, anchors_uv=anchors_img[keep],
            anchor_weights=w[keep], highlight=j, crop_box=[x0, y0, x1, y1],
            depth_range=(cd - spec.cube_depth, cd + spec.cube_depth),
            region=[x0 - pad, y0 - pad, x1 + pad, y1 + pad], out_size=360,
            label=f"frame {i}: {err:.1f} mm, anchors of {spec.joint_names[j]}"))
    if tiles:
        import cv2

        h = min(t.shape[0] for t in tiles)
        write_png(out / "predictions.png", cv2.hconcat([t[:h] for t in tiles]))


def run_demo(s: DemoSettings) -> dict[str, Any]:
    """Run every step; returns the metrics dict written to ``out/metrics.json``."""
    import shutil

    import torch

    from a2j.checkpoint import load_checkpoint
    from a2j.data.readers import open_dataset
    from a2j.evaluation.protocol import evaluate
    from a2j.fileio import write_json_atomic
    from a2j.inference.split import predict_split, write_predictions
    from a2j.training.run import train

    t_start = time.perf_counter()
    torch.set_num_threads(max(1, s.threads))
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    root, run_dir = out / "data", out / "run"

    gen_seconds = _generate(s, root)

    # Leave about a minute of the budget for start-up, testing and figures.
    budget = s.minutes * 60.0
    train_seconds = max(30.0, budget - (time.perf_counter() - t_start) - min(60.0, 0.15 * budget))
    config = _train_config(s, root, run_dir, train_seconds)
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a fresh run each time; the data are reused
    _say(f"2/5 training: A2J {s.architecture} at {s.input_size}x{s.input_size}, {s.epochs} epochs, batch "
         f"{s.batch_size}, Adam lr {s.lr:g}, {config.trainer.precision}, {s.threads} CPU threads; at most "
         f"{train_seconds / 60:.1f} min (logs and checkpoints in {run_dir})")
    t_train = time.perf_counter()
    result = train(config, log=_say, callbacks=(_time_decay_callback(train_seconds, at=s.decay_at),))
    train_seconds_used = time.perf_counter() - t_train
    weights = result.exported.get("best") or result.exported.get("last")
    if weights is None:
        raise RuntimeError(f"training wrote no weights into {run_dir}")
    checkpoint = out / "a2j_demo.safetensors"
    shutil.copyfile(weights, checkpoint)
    best = float("nan") if result.best_score is None else result.best_score
    _say(f"training done in {train_seconds_used / 60:.1f} min at epoch {result.epoch}, step {result.global_step}; "
         f"best validation {result.monitor} = {best:.2f}")

    _say(f"3/5 testing on the {s.test_frames} held-out synthetic test frames ...")
    model, meta = load_checkpoint(checkpoint)
    test_reader = open_dataset("nyu", root, split="test")
    train_reader = open_dataset("nyu", root, split="train")
    preds = predict_split(model, meta, test_reader, batch_size=32, keep_anchors=6, progress=s.progress)
    write_predictions(out / "predictions_test.txt", preds, "uvd-txt")
    a2j = evaluate(preds.spec, preds.uvd, test_reader.joints_uvd)
    base = evaluate(preds.spec, mean_pose_baseline(train_reader, test_reader, preds.spec), test_reader.joints_uvd)

    _say("4/5 figures: success-rate curve and predictions with informative anchors ...")
    _figures(out, preds.spec, {"A2J (demo)": a2j, "mean training pose": base}, preds, test_reader, 4)

    total = time.perf_counter() - t_start
    metrics = {
        "mean_error_mm": a2j["mean_error_mm"],
        "baseline_mean_error_mm": base["mean_error_mm"],
        "improvement_factor": base["mean_error_mm"] / a2j["mean_error_mm"],
        "baseline": "mean training pose in crop coordinates (u, v crop px, d - centre depth), mapped back "
                    "through each test frame's crop",
        "per_joint_error_mm": a2j["per_joint_error_mm"],
        "success_rate": a2j["success_rate"],
        "baseline_success_rate": base["success_rate"],
        "test_frames": a2j["num_frames"],
        "epochs_completed": result.epoch,
        "steps": result.global_step,
        "seconds": {"generate": round(gen_seconds, 1), "train": round(train_seconds_used, 1),
                    "total": round(total, 1)},
        "settings": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(s).items()},
        "checkpoint": checkpoint.name,
    }
    write_json_atomic(out / "metrics.json", metrics)
    _say(f"5/5 results: mean error {metrics['mean_error_mm']:.1f} mm, mean-pose baseline "
         f"{metrics['baseline_mean_error_mm']:.1f} mm ({metrics['improvement_factor']:.1f}x better), in "
         f"{total / 60:.1f} min")
    _say(f"wrote {out}/metrics.json, success_rate.png, predictions.png, predictions_test.txt, {checkpoint.name}")
    _say(f"next: a2j test --dataset nyu --data-root {root} --checkpoint {checkpoint} --out {out}/test.txt")
    return metrics
