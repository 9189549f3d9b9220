"""Cross-validation protocols: train and test every fold, then average (MSRA: leave one subject out).

A dataset whose record names folds (``DatasetSpec.folds``: MSRA's ``("test_subject", 9)``) is
scored as the mean over its folds: fold ``f`` trains on every subject but ``f`` and tests on ``f``.
:func:`run_folds` does the whole protocol in one output folder::

    OUT/fold-F/                 the training run of fold F (a2j train's run folder: config.json,
                                checkpoints/, csv/, best/last.safetensors)
    OUT/fold-F/trained.json     written when that training has finished: the weights tested
    OUT/fold-F/predictions.txt  the held-out subject's predictions (u v d per joint, one line a frame)
    OUT/fold-F/test.json        the held-out subject's metrics
    OUT/folds.json              each fold's mean error and frames, and the means over the folds

It resumes fold by fold: a fold with ``test.json`` is done, one with ``trained.json`` is only
tested, one with ``checkpoints/last.ckpt`` continues its training exactly (``a2j train --resume``).
Every file is written atomically, so a kill at any moment loses at most the step in flight.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from a2j.data.readers import open_dataset
from a2j.data.specs import DatasetSpec, get_spec
from a2j.fileio import lock_folder, write_json_atomic
from a2j.inference.predictor import Predictor
from a2j.inference.split import predict_split, score_split, write_predictions
from a2j.training.config import TrainConfig
from a2j.training.run import config_changes, last_checkpoint_path, train

__all__ = ["FoldResult", "fold_plan", "run_folds", "summarise"]


@dataclass(frozen=True)
class FoldResult:
    fold: int
    frames: int
    mean_error_mm: float
    checkpoint: str

    @classmethod
    def read(cls, path: Path, fold: int) -> FoldResult:
        """A finished fold's ``test.json``; ValueError naming the file and field when it is not one."""
        try:
            values = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: not a fold result ({err}); delete it to test the fold again") from None
        for key in ("fold", "frames", "mean_error_mm", "checkpoint"):
            if key not in values:
                raise ValueError(f"{path}: field {key!r} is missing; delete the file to test the fold again")
        if values["fold"] != fold:
            raise ValueError(f"{path}: field 'fold' is {values['fold']!r}, but the file lies in fold {fold}'s folder")
        return cls(int(values["fold"]), int(values["frames"]), float(values["mean_error_mm"]),
                   str(values["checkpoint"]))


def fold_plan(spec: DatasetSpec, folds: Sequence[int] | None = None) -> tuple[str, list[int]]:
    """The reader option naming a fold and the folds to run (default all); ValueError for a dataset
    without folds or a fold out of range."""
    if spec.folds is None:
        raise ValueError(f"{spec.name} has one fixed test split, no folds; use a2j train and a2j test")
    key, count = spec.folds
    chosen = list(range(count)) if folds is None else list(folds)
    bad = [f for f in chosen if not 0 <= f < count]
    if bad or not chosen or len(set(chosen)) != len(chosen):
        raise ValueError(f"--folds {','.join(map(str, chosen))}: {spec.name}'s folds are 0..{count - 1}, each once")
    return key, chosen


def _fold_config(config: TrainConfig, key: str, fold: int, run_dir: Path) -> TrainConfig:
    data = config.data.model_copy(update={"reader_options": {**config.data.reader_options, key: fold}})
    trainer = config.trainer.model_copy(update={"run_dir": str(run_dir), "export": True})
    return config.model_copy(update={"data": data, "trainer": trainer})


def _recipe_changes(run_dir: Path, config: TrainConfig) -> list[str]:
    """How ``config`` differs from the recipe the fold in ``run_dir`` was trained with (what the run
    resolved itself, and mean/std it measured where ``config`` leaves them open, do not count)."""
    try:
        saved = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return []
    return [c for c in config_changes(saved, config.to_dict()) if not c.startswith("resolved")
            and not (c.startswith(("data.mean:", "data.std:")) and c.endswith("-> None"))]


def _trained(run_dir: Path, config: TrainConfig, log: Callable[[str], Any]) -> Path:
    """The weights fold training produced: trains (or resumes) unless ``trained.json`` says it is done."""
    marker = run_dir / "trained.json"
    if marker.is_file():
        try:
            path = Path(json.loads(marker.read_text(encoding="utf-8"))["checkpoint"])
        except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as err:
            raise ValueError(f"{marker}: field 'checkpoint' is unreadable ({err}); delete the file to re-export "
                             "the fold's training") from None
        if path.is_file():
            return path
        raise FileNotFoundError(f"{marker}: names {path}, which is gone; delete {marker} to re-export the fold")
    resume = last_checkpoint_path(run_dir).is_file()
    log(f"a2j folds: {run_dir.name}: {'resuming' if resume else 'training'}")
    result = train(config, resume=resume, log=log)
    # the best validation epoch where the recipe holds frames out, else the final weights
    path = result.exported.get("best") or result.exported.get("last")
    if path is None:
        raise RuntimeError(f"{run_dir}: training ended without exported weights")
    write_json_atomic(marker, {"checkpoint": str(path), "global_step": result.global_step,
                               "best_score": result.best_score, "monitor": result.monitor})
    return Path(path)


def _test(run_dir: Path, config: TrainConfig, key: str, fold: int, checkpoint: Path, *, device: str,
          batch_size: int, workers: int, log: Callable[[str], Any]) -> FoldResult:
    d = config.data
    reader = open_dataset(d.dataset, d.root, split=d.test_split,
                          **{**d.reader_options, key: fold, "label_priors": d.label_priors})
    predictor = Predictor(checkpoint, device=device, dataset=d.dataset, batch_size=batch_size, data=reader.spec)
    preds = predict_split(predictor, predictor.metadata, reader, batch_size=batch_size, num_workers=workers,
                          source=checkpoint, spec=predictor.spec, progress=False)
    write_predictions(run_dir / "predictions.txt", preds, "uvd-txt")
    scored = score_split(preds, reader)
    if scored is None:
        raise ValueError(f"{d.root}: the held-out frames of fold {fold} have no labels; a fold cannot be scored")
    metrics = scored[0]
    result = FoldResult(fold, len(reader), float(metrics["mean_error_mm"]), str(checkpoint))
    write_json_atomic(run_dir / "test.json", {**asdict(result), "priors": reader.prior_source, "metrics": metrics},
                      undefined_as_null=True)
    log(f"a2j folds: fold {fold} ({key}={fold}): {result.mean_error_mm:.2f} mm over {result.frames} frames")
    return result


def summarise(results: Sequence[FoldResult], count: int) -> dict[str, Any]:
    """The protocol's figures: the mean of the folds' mean errors (the number MSRA papers report) and
    the mean over all held-out frames pooled, with each fold."""
    frames = sum(r.frames for r in results)
    return {
        "folds_done": len(results), "folds_total": count,
        "mean_error_mm": sum(r.mean_error_mm for r in results) / len(results),
        "mean_error_mm_frames": sum(r.mean_error_mm * r.frames for r in results) / frames,
        "frames": frames, "folds": [asdict(r) for r in results],
    }


def run_folds(config: TrainConfig, out: str | Path, *, folds: Sequence[int] | None = None, device: str = "cpu",
              batch_size: int = 32, workers: int = 0, log: Callable[[str], Any] = print) -> dict[str, Any]:
    """Train and test each fold of ``config.data.dataset`` under ``out`` (resuming what is there) and
    write ``out/folds.json``; returns its contents (:func:`summarise`)."""
    spec = get_spec(config.data.dataset)
    key, chosen = fold_plan(spec, folds)
    out = Path(out)
    results: list[FoldResult] = []
    with lock_folder(out, "folds", "--out"):
        for fold in chosen:
            run_dir = out / f"fold-{fold}"
            done = run_dir / "test.json"
            fold_config = _fold_config(config, key, fold, run_dir)
            if done.is_file():
                results.append(FoldResult.read(done, fold))
                log(f"a2j folds: fold {fold}: done before ({results[-1].mean_error_mm:.2f} mm)")
                changes = _recipe_changes(run_dir, fold_config)
                if changes:
                    log(f"a2j folds: warning: fold {fold} was trained with another recipe ({'; '.join(changes[:3])}"
                        f"{'; ...' if len(changes) > 3 else ''}); its result is kept: delete {run_dir} to redo it")
                continue
            checkpoint = _trained(run_dir, fold_config, log)
            results.append(_test(run_dir, fold_config, key, fold, checkpoint, device=device,
                                 batch_size=batch_size, workers=workers, log=log))
        summary = {"dataset": spec.name, "fold_option": key, **summarise(results, spec.folds[1])}
        write_json_atomic(out / "folds.json", summary)
    return summary
