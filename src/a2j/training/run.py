"""Build the Lightning trainer (callbacks, loggers, atomic checkpoints) and run ``a2j train``.

Run directory (``trainer.run_dir``)::

    config.json                 the resolved config (also inside every checkpoint)
    checkpoints/last.ckpt       every ``trainer.checkpoint_every_n_steps`` steps and each epoch end
    checkpoints/best-*.ckpt     best validation metric so far (Lightning's ModelCheckpoint)
    csv/version_N/metrics.csv   CSV log (one version per start or resume)
    tensorboard/version_N/      TensorBoard log (when tensorboard is installed)
    best.safetensors, last.safetensors   a2j checkpoints exported at the end

Every checkpoint file is written to a temporary file in the same folder and renamed over the
target (``os.replace``), so a run killed at any moment (``kill -9`` included) leaves either the
previous or the new file, never half of one; ``--resume`` continues from ``last.ckpt``.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import pickle
import warnings
import zipfile
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, TQDMProgressBar
from lightning.pytorch.callbacks.callback import Callback

from a2j.checkpoint import load_checkpoint, save_checkpoint
from a2j.fileio import check_zip_crc, lock_folder, write_json_atomic
from a2j.training.callbacks import AtomicCheckpointIO, LastCheckpoint, Summary, Throughput, stop_on_sigint
from a2j.training.config import TrainConfig, parse_devices
from a2j.training.datamodule import A2JDataModule
from a2j.training.module import A2JModule, checkpoint_metadata

__all__ = [
    "TrainResult", "build_trainer", "train", "config_from_checkpoint",
    "last_checkpoint_path", "cpu_precision", "config_changes",
]


def cpu_precision(choice: str = "auto") -> str:
    """The Lightning precision for CPU training: ``auto`` picks bf16-mixed where the CPU computes
    bfloat16 natively (AVX-512 BF16 or AMX), else 32-true. oneDNN also "supports" bf16 on plain
    AVX-512 by emulation, which trains 2.5x slower than float32 (measured on an AVX-512 Xeon
    without BF16), so that support is not enough."""
    if choice != "auto":
        return choice
    try:
        native = bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except (AttributeError, RuntimeError):  # private helpers: absent in other torch versions
        native = False
    return "bf16-mixed" if native else "32-true"


def _loggers(run_dir: Path, tensorboard: bool) -> list:
    from lightning.pytorch.loggers import CSVLogger

    loggers: list = [CSVLogger(save_dir=str(run_dir), name="csv")]
    if tensorboard:
        try:
            import tensorboard as _tb  # noqa: F401 - optional dependency: CSV only without it
            from lightning.pytorch.loggers import TensorBoardLogger

            loggers.append(TensorBoardLogger(save_dir=str(run_dir), name="tensorboard", default_hp_metric=False))
        except ImportError:
            pass
    return loggers


def _accelerator(name: str) -> str:
    """``trainer.accelerator`` (a name the config has checked): a GPU this machine lacks is an OSError
    (exit 1, one line), before Lightning's own traceback."""
    if name in ("gpu", "cuda") and not torch.cuda.is_available():
        raise OSError(errno.ENODEV, "no CUDA GPU is usable on this machine (use trainer.accelerator=cpu or auto)",
                      f"trainer.accelerator={name}")
    return name


def last_checkpoint_path(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints" / "last.ckpt"


class _NoAdverts(logging.Filter):
    """Drops Lightning's "💡 Tip: try installing ..." lines (adverts for its cloud services)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("💡 Tip")


def _quiet_lightning() -> None:
    # On the handlers, not the loggers: the lines come from child loggers (…utilities.rank_zero), and
    # a logger's own filters do not see records that propagate up from its children.
    for name in ("lightning.pytorch", "lightning.fabric"):
        for handler in logging.getLogger(name).handlers:
            if not any(isinstance(f, _NoAdverts) for f in handler.filters):
                handler.addFilter(_NoAdverts())
    # raised inside Lightning by its own use of a torch API that torch deprecated; nothing a user can act on
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)` is deprecated")
    # Lightning cannot see that a2j's loader resumes: the epoch sampler continues after the batches the
    # checkpoint counts (a2j_position), and any number of kills resumes to the same weights
    # (tests/test_train_resume.py), so its "not resumable ... unreliable results" warning is wrong here.
    warnings.filterwarnings("ignore", message=r"You're resuming from a checkpoint that ended before the epoch ended")
    # a2j logs every trainer.log_every_n_steps steps and at every epoch end, so a short epoch is logged
    # anyway: Lightning's advice to lower the interval for it is noise in a short run
    warnings.filterwarnings("ignore", message=r"The number of training batches \(\d+\) is smaller than the logging")
    # the validation metric is missing only when a run ends before its first validation; _train then
    # validates the final weights itself, so the "could not find the monitored key" warning misleads
    warnings.filterwarnings("ignore", message=r"`ModelCheckpoint\(monitor='val/.*could not find the monitored key")


def build_trainer(config: TrainConfig, module: A2JModule, *, validate: bool = True,
                  callbacks: tuple[Callback, ...] = ()) -> L.Trainer:
    """The Lightning ``Trainer`` for ``config``: DDP/precision from ``trainer.*``, best (when
    ``validate``) + last checkpoints, CSV (+ TensorBoard) logs, a progress bar with loss and samples/s."""
    _quiet_lightning()
    t = config.trainer
    run_dir = Path(t.run_dir)
    ckpt_dir = run_dir / "checkpoints"
    all_callbacks: list[Callback] = [Throughput(), LearningRateMonitor(logging_interval="epoch"),
                                     Summary(max_depth=1)]
    if validate:
        all_callbacks.append(ModelCheckpoint(
            dirpath=str(ckpt_dir), filename="best-epoch{epoch:03d}-step{step}", monitor=module.monitor,
            mode=module.monitor_mode, save_top_k=1, save_last=False, auto_insert_metric_name=False,
            enable_version_counter=False,
        ))
    all_callbacks += [LastCheckpoint(ckpt_dir / "last.ckpt", t.checkpoint_every_n_steps), *callbacks]
    if t.progress_bar:
        all_callbacks.append(TQDMProgressBar(refresh_rate=1))
    limit = t.limit_train_batches
    return L.Trainer(
        accelerator=_accelerator(t.accelerator), devices=parse_devices(t.devices), num_nodes=t.num_nodes,
        strategy=t.strategy,
        precision=t.precision, sync_batchnorm=t.sync_batchnorm, max_epochs=config.optim.epochs,
        max_steps=t.max_steps, max_time=timedelta(minutes=t.max_minutes) if t.max_minutes > 0 else None,
        # None for "all": an explicit 1.0 makes Lightning print a line about it
        limit_train_batches=int(limit) if limit > 1 else (None if limit == 1 else limit),
        default_root_dir=str(run_dir), logger=_loggers(run_dir, t.tensorboard), callbacks=all_callbacks,
        plugins=[AtomicCheckpointIO()], log_every_n_steps=t.log_every_n_steps,
        enable_progress_bar=t.progress_bar, num_sanity_val_steps=0, enable_model_summary=t.progress_bar,
        limit_val_batches=None if validate else 0,
        # A2JDataModule's EpochSampler shards for DDP itself (and keeps the exact-resume order).
        use_distributed_sampler=False,
    )


@dataclass
class TrainResult:
    run_dir: Path
    last_checkpoint: Path | None
    best_checkpoint: Path | None
    best_score: float | None
    monitor: str
    epoch: int                 # epochs completed
    global_step: int
    exported: dict[str, Path]
    # where a run that stopped inside an epoch (trainer.max_steps, max_minutes) stopped: (epoch index,
    # batches done, batches in the epoch); None when it ended at an epoch's end
    stopped_in: tuple[int, int, int] | None = None


def _clean_partial_files(ckpt_dir: Path) -> None:
    # Left by a kill during a save; the real checkpoints are intact (atomic rename).
    for tmp in ckpt_dir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def config_changes(saved: dict[str, Any], current: dict[str, Any], prefix: str = "") -> list[str]:
    """``"key: old -> new"`` for every dotted key whose value differs between two config dicts."""
    out = []
    for key in sorted(set(saved) | set(current)):
        a, b = saved.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict) and key != "reader_options":
            out += config_changes(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} -> {b!r}")
    return out


def read_resume_checkpoint(path: Path, *, mmap: bool = False) -> dict[str, Any]:
    """``last.ckpt`` loaded (``weights_only``; ``mmap``: tensors mapped, not read), or a ValueError
    naming the file when it is not one."""
    try:
        check_zip_crc(path)
    except ValueError as err:
        raise ValueError(f"--resume: {err}") from None
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except (EOFError, RuntimeError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile, KeyError) as err:
        text = " ".join(str(err).split())
        reason = ("its zip directory is missing: the file is truncated, e.g. an interrupted copy"
                  if "central directory" in text else f"{type(err).__name__}: {text.split('. ')[0].rstrip('.')}")
        raise ValueError(f"--resume: {path} is not a readable training checkpoint ({reason})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "loops" not in ckpt:
        raise ValueError(f"--resume: {path} is not an a2j training checkpoint (no Lightning state_dict/loops)")
    return ckpt


def config_from_checkpoint(path: Path) -> dict[str, Any]:
    """The training config a checkpoint of ``a2j train`` carries (its ``a2j_config``); ValueError naming
    the file when it has none. Memory-mapped: the weights are not read."""
    values = read_resume_checkpoint(path, mmap=True).get("a2j_config")
    if not isinstance(values, dict):
        raise ValueError(f"--resume: {path} carries no a2j training config (a2j_config); pass --config as well")
    return values


def _check_resumable(module: A2JModule, ckpt: dict[str, Any], path: Path) -> None:
    """The checkpoint's weights must fit the network of the (possibly overridden) config."""
    try:
        module.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        detail = " ".join(first[1:3]).strip() if len(first) > 1 else first[0]
        raise ValueError(f"--resume: {path} does not fit the configured network ({detail[:300]}); "
                         "resume with the run's own model settings") from None


def train(config: TrainConfig, *, resume: bool = False, callbacks: tuple[Callback, ...] = (),
          log: Any = print) -> TrainResult:
    """Train (or with ``resume`` continue) the run described by ``config``.

    Raises FileNotFoundError / ValueError for a missing data root or prior file, an empty dataset,
    a run folder that already holds checkpoints without ``resume`` (or none with it), a
    ``last.ckpt`` that is not a checkpoint or does not fit the config, and ``NonFiniteLossError``
    when the loss diverges (the last good checkpoint stays). Nothing in the run folder is written
    before the data, the config and (on resume) the checkpoint are known to load.
    """
    run_dir = Path(config.trainer.run_dir)
    with _run_dir_lock(run_dir):
        return _train(config, run_dir, resume, callbacks, log)


def _launching_process() -> bool:
    """Whether this is the process a user started, not a rank that a launcher (torchrun, Lightning's
    DDP subprocesses, SLURM) started beside it: only that one locks the run folder."""
    return all(os.environ.get(k, "0") == "0" for k in ("RANK", "LOCAL_RANK", "NODE_RANK", "SLURM_PROCID"))


def _run_dir_lock(run_dir: Path) -> AbstractContextManager:
    return lock_folder(run_dir, "train", "trainer.run_dir") if _launching_process() else nullcontext()


def _train(config: TrainConfig, run_dir: Path, resume: bool, callbacks: tuple[Callback, ...],
           log: Any) -> TrainResult:
    ckpt_dir = run_dir / "checkpoints"
    last = last_checkpoint_path(run_dir)
    resume_ckpt: dict[str, Any] | None = None
    if resume:
        if not last.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint to resume from at {last}")
        resume_ckpt = read_resume_checkpoint(last)
    elif last.is_file():
        raise ValueError(
            f"{run_dir} already holds a run ({last}); continue it with --resume, or choose another "
            "trainer.run_dir=..."
        )

    L.seed_everything(config.trainer.seed, workers=True, verbose=False)
    data = A2JDataModule(config)
    config = data.cfg.model_copy(update={"resolved": {
        "prior_source": data.prior_source, "train_frames": int(len(data.train_indices)),
        "val_frames": int(len(data.val_indices)), "input_size": int(data.spec.input_size),
    }})
    module = A2JModule(config, data.spec)
    if resume_ckpt is not None:
        _check_resumable(module, resume_ckpt, last)
        saved = run_dir / "config.json"
        if saved.is_file():
            try:
                changes = config_changes(json.loads(saved.read_text()), config.to_dict())
            except (ValueError, UnicodeDecodeError):
                changes = [f"{saved} was unreadable"]
            if changes:
                log("resuming with a changed config: " + "; ".join(changes))
        del resume_ckpt
    trainer = build_trainer(config, module, validate=len(data.val_indices) > 0, callbacks=callbacks)
    if trainer.is_global_zero:
        if resume:
            _clean_partial_files(ckpt_dir)
        write_json_atomic(run_dir / "config.json", config.to_dict())
        log(f"a2j train: {config.name}: {data.spec.name}, {len(data.train_indices)} training / "
            f"{len(data.val_indices)} validation frames, {config.model.backbone} at "
            f"{data.spec.input_size}x{data.spec.input_size}, run dir {run_dir}")
        log(f"a2j train: priors from {data.prior_source}")
        for note in (data.stats_note, data.empty_note):
            if note:
                log(f"a2j train: {note}")
    # weights_only: a2j checkpoints hold plain values only, so resuming never unpickles objects.
    with stop_on_sigint():
        trainer.fit(module, datamodule=data, ckpt_path=str(last) if resume else None, weights_only=True)

    best_cb = next((cb for cb in trainer.callbacks if isinstance(cb, ModelCheckpoint)), None)
    best_path = Path(best_cb.best_model_path) if best_cb is not None and best_cb.best_model_path else None
    score = best_cb.best_model_score if best_cb is not None else None
    if best_cb is not None and best_path is None and not trainer.interrupted and trainer.global_step > 0:
        # the run ended (trainer.max_steps) before its first validation: validate the final weights once,
        # so that a best checkpoint and its score exist
        trainer.validate(module, datamodule=data, verbose=False)
        value = trainer.callback_metrics.get(module.monitor)
        if value is not None:
            best_path = ckpt_dir / f"best-final-step{trainer.global_step}.ckpt"
            trainer.save_checkpoint(best_path, weights_only=True)
            score = value
    # from the step count (one optimiser step per batch): Lightning's epoch counter has already moved on
    # when trainer.max_steps stops a run inside an epoch
    in_epoch = trainer.num_training_batches
    completed, done_in_epoch = (divmod(trainer.global_step, in_epoch) if isinstance(in_epoch, int) and in_epoch > 0
                                else (trainer.current_epoch, 0))
    stopped_in = (completed, done_in_epoch, in_epoch) if done_in_epoch else None
    exported: dict[str, Path] = {}
    if trainer.is_global_zero and config.trainer.export and not trainer.interrupted:
        exported = export_run(run_dir, module, best_path)
    return TrainResult(
        run_dir=run_dir, last_checkpoint=last if last.is_file() else None, best_checkpoint=best_path,
        best_score=None if score is None else float(score), monitor=module.monitor,
        epoch=completed, global_step=trainer.global_step, exported=exported, stopped_in=stopped_in,
    )


def export_run(run_dir: Path, module: A2JModule, best_path: Path | None) -> dict[str, Path]:
    """``last.safetensors`` (the final weights) and ``best.safetensors`` (best validation) in a2j's format."""
    meta = checkpoint_metadata(module.model, module.spec, module.cfg)
    out = {"last": save_checkpoint(run_dir / "last.safetensors", module.model, meta)}
    if best_path is not None and best_path.is_file():
        model = load_checkpoint(best_path)[0]  # the one loader: the file's own metadata, no ImageNet fetch
        out["best"] = save_checkpoint(run_dir / "best.safetensors", model, meta)
    return out
