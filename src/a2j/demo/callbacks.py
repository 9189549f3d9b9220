"""The demo's training callbacks: one progress bar over the whole run, and a note when the CPU gets busy."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from lightning.pytorch.callbacks import Callback
from tqdm.auto import tqdm

__all__ = ["progress_callback", "slowdown", "slowdown_callback"]


def progress_callback() -> Callback:
    """One bar over all training steps of all epochs (tqdm's remaining-time estimate is then the
    training's), with the epoch and the last loss; Lightning's per-epoch bar is switched off."""
    class WholeRunBar(Callback):
        def __init__(self) -> None:
            self.bar: Any = None

        def on_train_start(self, trainer, pl_module) -> None:
            per_epoch = int(trainer.num_training_batches)
            total = per_epoch * int(trainer.max_epochs)
            self.bar = tqdm(total=total, desc="training", unit="step", dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining} left{postfix}]")

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
            if self.bar is not None:
                loss = trainer.callback_metrics.get("loss")
                self.bar.set_postfix_str(f"epoch {trainer.current_epoch + 1}/{trainer.max_epochs}"
                                         + (f", loss {float(loss):.3g}" if loss is not None else ""), refresh=False)
                self.bar.update(1)

        def on_train_end(self, trainer, pl_module) -> None:
            if self.bar is not None:
                self.bar.close()

    return WholeRunBar()


def slowdown(seconds_per_step: Sequence[float], factor: float = 2.0) -> float | None:
    """How many times slower the last epoch's steps were than the fastest epoch's, when that is at
    least ``factor``; else None. ``seconds_per_step``: one mean per finished epoch.

    The step time, not the load average, tells that other processes came: the demo's own threads
    and loader keep the load near the core count even on an idle machine."""
    if len(seconds_per_step) < 2:
        return None
    ratio = seconds_per_step[-1] / min(seconds_per_step)
    return ratio if ratio >= factor else None


def slowdown_callback(threads: int) -> Callback:
    """Says once, at an epoch's end, when steps became much slower than in the fastest epoch."""
    class SlowdownNote(Callback):
        def __init__(self) -> None:
            self.epochs: list[float] = []
            self.busy, self.steps, self.t0, self.said = 0.0, 0, 0.0, False

        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
            self.t0 = time.perf_counter()

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
            self.busy += time.perf_counter() - self.t0
            self.steps += 1

        def on_train_epoch_end(self, trainer, pl_module) -> None:
            if self.steps:
                self.epochs.append(self.busy / self.steps)
            self.busy, self.steps = 0.0, 0
            ratio = slowdown(self.epochs)
            if ratio is not None and not self.said:
                self.said = True
                hint = (f"; with {threads} threads each step waits for the slowest one: on a busy machine "
                        "--threads 1 is faster (same figure up to float rounding)") if threads > 1 else ""
                tqdm.write(f"[a2j demo] note: epoch {len(self.epochs)}'s steps took {ratio:.1f}x as long as "
                           f"the fastest epoch's ({self.epochs[-1]:.2f} vs {min(self.epochs):.2f} s): other "
                           f"processes share the CPU{hint}")

    return SlowdownNote()
