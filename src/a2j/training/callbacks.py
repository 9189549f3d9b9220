"""The trainer's own callbacks: atomic checkpoint writes, ``last.ckpt`` on a schedule and at a
Ctrl-C, and the samples/s meter."""

from __future__ import annotations

import errno
import logging
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Checkpoint, ModelSummary
from lightning.pytorch.callbacks.callback import Callback
from lightning.pytorch.plugins.io import TorchCheckpointIO
from lightning.pytorch.utilities.model_summary.model_summary import _format_summary_table

from a2j import signals
from a2j.fileio import atomic_write

__all__ = ["AtomicCheckpointIO", "LastCheckpoint", "Summary", "Throughput", "TrainingInterrupted", "stop_on_sigint"]

_log = logging.getLogger("lightning.pytorch.callbacks.model_summary")  # where Lightning logs its own summary


class TrainingInterrupted(Exception):
    """Training stopped at a Ctrl-C or SIGTERM. ``saved``: ``last.ckpt`` was written at ``step`` (the
    first signal: the step in flight finished first); False after a second one stopped it at once,
    when ``last.ckpt`` is the latest scheduled one."""

    def __init__(self, step: int, saved: bool) -> None:
        super().__init__(f"interrupted at step {step}")
        self.step, self.saved = step, saved


class _Sigint:
    """What Ctrl-C asked for while :func:`stop_on_sigint` is active (signals are per process, as is this)."""

    def __init__(self) -> None:
        self.requested = False  # the first Ctrl-C: save after the step in flight, then stop
        self.writing = 0        # checkpoint writes in progress: a second Ctrl-C waits for them
        self.abort = False      # a second Ctrl-C came during a write: stop as soon as it is done


_SIGINT = _Sigint()
_HANDLER: list[Any] = [None]  # the handler of the active stop_on_sigint block (LastCheckpoint re-installs it)
_STOPPING = (signal.SIGINT, signal.SIGTERM)
# torch's SIGCHLD handler raises when a loader worker died: inside torch's zip writer that fails the
# write, so it waits until the checkpoint is whole (a2j's own Ctrl-C/SIGTERM handler never raises
# during a write: it marks the stop, and the save raises after it)
_HELD_WHILE_WRITING = (signal.SIGCHLD,) if hasattr(signal, "SIGCHLD") else ()


@contextmanager
def _held_signals() -> Iterator[None]:
    """A dying loader worker's SIGCHLD (torch raises from its handler) waits until the block is done: a
    Python handler that raises inside torch's zip writer (between its write callbacks) fails the write.
    Each signal that came is then handed to its own handler, in order."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    before = {s: signal.getsignal(s) for s in _HELD_WHILE_WRITING}
    for s in before:
        signal.signal(s, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
        for s in held:
            handler = before[s]
            if callable(handler):
                handler(s, None)
            elif handler == signal.SIG_DFL and s != getattr(signal, "SIGCHLD", None):
                os.kill(os.getpid(), s)  # the default action (a SIGTERM with no handler: the end)


def _write_error(path: Path) -> OSError:
    free = shutil.disk_usage(path.parent).free
    if free < (64 << 20):
        return OSError(errno.ENOSPC, "No space left on device (the previous checkpoint is kept; free space, "
                       "then continue with --resume)", str(path))
    return OSError(errno.EIO, "the checkpoint could not be written (the previous one is kept)", str(path))


class AtomicCheckpointIO(TorchCheckpointIO):
    """``torch.save`` through ``a2j.fileio.atomic_write`` (temporary file, fsync, rename).

    Lightning's own save writes the target file in place (through fsspec), which a kill can
    leave truncated; a rename within one folder is atomic on POSIX and Windows.
    """

    def save_checkpoint(self, checkpoint: dict[str, Any], path: Any, storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError("AtomicCheckpointIO.save_checkpoint does not take storage_options")
        _SIGINT.writing += 1
        try:
            with _held_signals(), atomic_write(path, "wb", fsync=True) as f:
                torch.save(checkpoint, f)
        except RuntimeError as err:
            # torch's zip writer reports a failed write as "[enforce fail ...] unexpected pos N vs M"
            # (a full disk, most often), without the path or the system's reason
            if "unexpected pos" not in str(err) and "failed writing" not in str(err):
                raise
            raise _write_error(Path(path)) from None
        finally:
            _SIGINT.writing -= 1
        if _SIGINT.abort and not _SIGINT.writing:
            raise KeyboardInterrupt  # the second Ctrl-C, held back until the file was whole


class LastCheckpoint(Checkpoint):
    """``last.ckpt`` every ``every_n_steps`` optimiser steps and at the end of every epoch.

    A ``Checkpoint`` subclass so that Lightning runs it after the best-model ``ModelCheckpoint``
    at epoch end: the saved file then already knows this epoch's best checkpoint. (Lightning's
    ``ModelCheckpoint(save_last=True)`` writes ``last`` only when it also wrote a top-k file.)
    """

    def __init__(self, path: Path, every_n_steps: int = 0) -> None:
        self.path = Path(path)
        self.every_n_steps = int(every_n_steps)
        self._saved_step = -1
        self.a2j_last_written: Path | None = None

    def _stopping(self, trainer: L.Trainer) -> bool:
        # Every rank must stop at the same step (the save is collective): one rank's Ctrl-C stops all.
        if trainer.world_size > 1:
            return bool(trainer.strategy.reduce_boolean_decision(_SIGINT.requested, all=False))
        return _SIGINT.requested

    def _stop(self, trainer: L.Trainer) -> None:
        raise TrainingInterrupted(trainer.global_step, saved=True)

    def _save(self, trainer: L.Trainer, *, epoch_end: bool = False) -> None:
        # At an epoch end save even when this step was just saved: validation and the best
        # checkpoint have moved on since, and the loop state then marks the epoch as done.
        if trainer.sanity_checking or (trainer.global_step == self._saved_step and not epoch_end):
            return
        trainer.save_checkpoint(self.path, weights_only=False)  # via the strategy: rank 0 writes, all wait
        self._saved_step = trainer.global_step
        self.a2j_last_written = self.path

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        # Named by the non-finite-loss error; on resume the file from before counts.
        self.a2j_last_written = self.path if self.path.is_file() else None

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # Lightning's fit installs its own SIGTERM handler (it stops at the next batch without saving):
        # SIGTERM gets ours back, which saves like the first Ctrl-C
        if _HANDLER[0] is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, _HANDLER[0])

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, *args: Any) -> None:
        # Not after an epoch's last batch: the epoch-end save follows, and Lightning restarts from a
        # checkpoint of that moment into the next epoch without marking it started, so that a second
        # kill in that epoch would resume with the wrong epoch count (a kill before the epoch-end
        # save resumes from the step before, exactly).
        if trainer.fit_loop.epoch_loop.batch_progress.is_last_batch:
            return  # a stop asked for now waits for the epoch-end save
        stop = self._stopping(trainer)
        if stop or (self.every_n_steps > 0 and trainer.global_step % self.every_n_steps == 0):
            self._save(trainer)
        if stop:
            self._stop(trainer)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._save(trainer, epoch_end=True)
        if self._stopping(trainer) and trainer.current_epoch + 1 < (trainer.max_epochs or 0):
            self._stop(trainer)


@contextmanager
def stop_on_sigint() -> Iterator[None]:
    """While the block runs (``trainer.fit``), the first Ctrl-C (SIGINT) or SIGTERM (what Slurm and
    Kubernetes send before a kill) makes :class:`LastCheckpoint` save ``last.ckpt`` after the step in
    flight and stop with :class:`TrainingInterrupted`; a second one stops at once (KeyboardInterrupt),
    but never inside a checkpoint write: that finishes first. The signal is recorded in
    :mod:`a2j.signals` (exit status 143 after SIGTERM, 130 after Ctrl-C).

    Installed before the loader's workers start, which inherit the handler: a Ctrl-C that reaches the
    whole terminal's process group then leaves them running until the main process is done with them.
    Only in the main thread (where Python delivers signals); elsewhere the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in _STOPPING}
    _SIGINT.__init__()
    owner = os.getpid()

    def handler(signum: int, frame: Any) -> None:
        if os.getpid() != owner:  # a loader worker: the main process decides, and stops it
            return
        signals.note(signum)
        if not _SIGINT.requested:
            _SIGINT.requested = True
            what = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
            print(f"\na2j train: {what}: stopping after this step, with last.ckpt saved (again: stop at once)",
                  file=sys.stderr, flush=True)
        elif _SIGINT.writing:
            _SIGINT.abort = True
        else:
            raise KeyboardInterrupt

    for s in _STOPPING:
        signal.signal(s, handler)
    _HANDLER[0] = handler
    try:
        yield
    except SystemExit:  # Lightning's answer to a KeyboardInterrupt inside fit: sys.exit(1)
        if _SIGINT.requested:
            raise TrainingInterrupted(-1, saved=False) from None
        raise
    finally:
        for s, before in previous.items():  # Lightning leaves SIGINT ignored after its own handling
            signal.signal(s, before)
        _HANDLER[0] = None
        _SIGINT.__init__()


class Throughput(Callback):
    """Training samples per second (all processes together) in the progress bar and the logs.

    Measured between consecutive batch ends, so data loading counts; smoothed over ~10 batches.
    """

    def __init__(self, smoothing: float = 0.1) -> None:
        self.smoothing = smoothing
        self._last: float | None = None
        self._rate: float | None = None

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._last = None  # the gap across validation is not training time

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        now = time.perf_counter()
        if self._last is not None and now > self._last:
            n = int(batch["image"].shape[0]) * trainer.world_size
            rate = n / (now - self._last)
            self._rate = rate if self._rate is None else (1 - self.smoothing) * self._rate + self.smoothing * rate
            pl_module.log("samples/s", self._rate, prog_bar=True, on_step=True, on_epoch=False, batch_size=1)
        self._last = now


class Summary(ModelSummary):
    """Lightning's model summary without its FLOPs column and "Total Flops" line: Lightning counts no
    FLOPs for A2J, so they read 0 (the rich summary too), a figure that is no figure."""

    @staticmethod
    def summarize(summary_data: list[tuple[str, list[str]]], total_parameters: int, trainable_parameters: int,
                  model_size: float, total_training_modes: dict[str, int], total_flops: int,
                  **kwargs: Any) -> None:
        data = [column for column in summary_data if column[0] != "FLOPs"]
        table = _format_summary_table(total_parameters, trainable_parameters, model_size, total_training_modes,
                                      total_flops, *data)
        _log.info("\n" + "\n".join(line for line in table.splitlines() if not line.rstrip().endswith("Total Flops")))
