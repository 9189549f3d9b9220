"""The ``a2j compare`` report.

``compare`` evaluates any number of methods against one ground truth and writes, atomically:
``report.md`` (tables like the paper's Tables 2-5), ``results.json`` (every metric dict),
``success_rate.png`` (Fig. 8 left; PDJ curve for 2D data), ``per_joint_error.png`` (Fig. 8
right) and ``mean_error.png``: all of them, or (on any failure) none. Methods are sorted best first everywhere.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import matplotlib

from a2j.data.specs import DatasetSpec, get_spec
from a2j.evaluation.figures import plot_curves, plot_group_ap, plot_mean_error, plot_per_joint
from a2j.evaluation.protocol import align, evaluate, load_uvd
from a2j.evaluation.tables import MethodResult, markdown_report, reports_success, sort_key
from a2j.fileio import atomic_write, umask

__all__ = ["compare"]


def compare(
    dataset: str | DatasetSpec,
    gt_path: str | Path,
    methods: Sequence[tuple[str, str | Path]],
    out_dir: str | Path,
    *,
    gt_coords: str = "auto",
    highlight: Sequence[str] = (),
    check_units: bool = True,
) -> dict[str, Path]:
    """Evaluate every (name, prediction file) against ``gt_path`` and write the report into ``out_dir``.
    ``highlight`` names methods to emphasise in the figures (e.g. your own).

    Returns the written files by kind: ``markdown``, ``json``, ``curves``, ``per_joint``, ``mean_error``.
    """
    matplotlib.use("Agg")  # files only; never open a window
    spec = dataset if isinstance(dataset, DatasetSpec) else get_spec(dataset)
    if not methods:
        raise ValueError("compare needs at least one METHOD=FILE")
    gt = load_uvd(spec, gt_path, gt_coords)
    results = []
    for name, file in methods:
        pred = load_uvd(spec, file, check_units=check_units)
        results.append(MethodResult(name, Path(file), evaluate(spec, align(pred, gt), gt.values, check_units=False)))
    results.sort(key=lambda r: sort_key(r.metrics))
    unknown = [h for h in highlight if h not in {r.name for r in results}]
    if unknown:
        raise ValueError(f"--highlight {unknown[0]!r} is not one of the methods: {', '.join(r.name for r in results)}")

    out = Path(out_dir)
    names = {
        "markdown": "report.md",
        "json": "results.json",
        "curves": "success_rate.png" if reports_success(spec) else "pdj.png" if spec.is_2d else "ap.png",
        "per_joint": "per_joint_error.png",
        "mean_error": "mean_error.png",
    }
    # A report is complete or absent: every part is written into a hidden folder next to ``out``
    # first, and moved into place only when all of them exist.
    created = [p for p in (*reversed(out.parents), out) if not p.exists()]
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        parts = {kind: staging / name for kind, name in names.items()}
        with atomic_write(parts["markdown"], "w") as f:
            f.write(markdown_report(spec, results, Path(gt_path)))
        with atomic_write(parts["json"], "w") as f:
            json.dump({r.name: {"file": str(r.path), **r.metrics} for r in results}, f, indent=1, allow_nan=False)
        if spec.map_threshold_mm is not None:
            plot_group_ap(spec, results, parts["curves"], highlight)
        else:
            plot_curves(spec, results, parts["curves"], highlight)
        plot_per_joint(spec, results, parts["per_joint"], highlight)
        plot_mean_error(spec, results, parts["mean_error"], highlight)
        if not out.exists():
            os.chmod(staging, 0o777 & ~umask())  # mkdtemp makes it 0700
            os.replace(staging, out)
        else:
            for part in parts.values():
                os.replace(part, out / part.name)
    except BaseException as err:
        shutil.rmtree(staging, ignore_errors=True)
        for folder in reversed(created):  # parents this call made, if still empty
            try:
                folder.rmdir()
            except OSError:
                break
        if isinstance(err, OSError) and str(err.filename or "").startswith(str(staging)):
            # name the file the user asked for, not the hidden staging copy
            raise type(err)(err.errno, err.strerror, str(out / Path(err.filename).name)) from err
        raise
    shutil.rmtree(staging, ignore_errors=True)
    return {kind: out / name for kind, name in names.items()}
