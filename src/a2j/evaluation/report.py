"""Human-readable output: the ``a2j evaluate`` summary and the ``a2j compare`` report.

``compare`` evaluates any number of methods against one ground truth and writes, atomically:
``report.md`` (tables like the paper's Tables 2-5), ``results.json`` (every metric dict),
``success_rate.png`` (Fig. 8 left; PDJ curve for 2D data), ``per_joint_error.png`` (Fig. 8
right) and ``mean_error.png``: all of them, or (on any failure) none. Methods are sorted best first everywhere.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from a2j.data.specs import DatasetSpec, dataset_names, get_spec
from a2j.evaluation.protocol import align, evaluate, load_uvd
from a2j.fileio import atomic_write, umask

__all__ = [
    "MethodResult",
    "default_method_name",
    "parse_methods",
    "format_summary",
    "markdown_report",
    "compare",
    "REPORT_THRESHOLDS_MM",
]

# Success-rate columns of the comparison table (mm).
REPORT_THRESHOLDS_MM = (10, 20, 30, 40)
_VENUE = re.compile(r"^(?:[A-Za-z]+\d{2}|arxiv)$", re.IGNORECASE)


@dataclass
class MethodResult:
    name: str
    path: Path
    metrics: dict[str, Any]


# --------------------------------------------------------------------------- names
def default_method_name(path: str | Path) -> str:
    """Method name from a file named ``<venue><year>_<DATASET>_<method>.txt``.

    ``ICCV19_NYU_A2J.txt`` -> "A2J"; ``CVPR18_ICVL_V2V_PoseNet.txt`` -> "V2V PoseNet";
    ``CVPR14_LRF_Results.txt`` -> "LRF Results"; anything else -> the file's stem.
    """
    tokens = Path(path).stem.split("_")
    datasets = {name.split("-")[0] for name in dataset_names()}
    for i, tok in enumerate(tokens[:-1]):
        if tok.lower() in datasets:
            return " ".join(tokens[i + 1:])
    if len(tokens) > 1 and _VENUE.match(tokens[0]):
        return " ".join(tokens[1:])
    return Path(path).stem


def parse_methods(items: Sequence[str]) -> list[tuple[str, Path]]:
    """``METHOD=FILE`` or plain ``FILE`` arguments -> (name, path); names must be unique."""
    out: list[tuple[str, Path]] = []
    for item in items:
        if "=" in item and not Path(item).exists():
            name, _, file = item.partition("=")
            if not name or not file:
                raise ValueError(f"method argument {item!r}: expected METHOD=FILE")
            out.append((name, Path(file)))
        else:
            out.append((default_method_name(item), Path(item)))
    seen: dict[str, Path] = {}
    for name, path in out:
        if name in seen:
            raise ValueError(f"method name {name!r} is used for both {seen[name]} and {path}; name them METHOD=FILE")
        seen[name] = path
    return out


# --------------------------------------------------------------------------- text
def _pct(x: float) -> str:
    return f"{100 * x:.2f}"


def format_summary(result: dict[str, Any]) -> str:
    """The plain-text block ``a2j evaluate`` prints for one metric dict."""
    lines = [f"{result['dataset']}: {result['num_frames']} frames, {result['num_joints']} joints"]
    unit = "mm" if "mean_error_mm" in result else "px"
    width = max(len(n) for n in [*result[f"per_joint_error_{unit}"], *result.get("per_group_map", {})]) + 2
    if "map" in result:
        lines.append(f"mAP (10 cm rule)      {_pct(result['map'])} %")
        lines.append("AP per joint group (%):")
        for name, v in result.get("per_group_map", result["per_joint_map"]).items():
            lines.append(f"  {name:<{width}}{_pct(v):>7}")
    if "pdj" in result:
        lines.append("PDJ (%): " + "  ".join(f"{r}: {_pct(v)}" for r, v in result["pdj"].items()))
        lines.append(f"PDJ average           {_pct(result['pdj_average'])} %")
    lines.append(f"mean error            {result[f'mean_error_{unit}']:.3f} {unit}")
    if "success_rate" in result and "map" not in result:  # bodies: errors of 5-10 cm make 0-40 mm moot
        rates = "  ".join(f"<={t} mm: {_pct(result['success_rate'][str(t)])}" for t in REPORT_THRESHOLDS_MM)
        lines.append(f"success rate (%)      {rates}   (frames whose maximum joint error is within)")
    lines.append(f"error per joint ({unit}):")
    for name, v in result[f"per_joint_error_{unit}"].items():
        lines.append(f"  {name:<{width}}{v:>8.3f}")
    return "\n".join(lines)


def _reports_success(spec: DatasetSpec) -> bool:
    # Success frames (max joint error <= 0..80 mm) are the hand protocol; ITOP reports mAP, K2HPD PDJ.
    return spec.intrinsics is not None and spec.map_threshold_mm is None


def _sort_key(result: dict[str, Any]) -> float:
    # Best first: the paper's headline number of each protocol.
    if "map" in result:
        return -result["map"]
    if "pdj_average" in result:
        return -result["pdj_average"]
    return result["mean_error_mm"]


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], best: dict[int, int]) -> list[str]:
    """Markdown table; ``best`` maps a column to the row whose cell is set in bold."""
    # numbers right-aligned; rank, method and file name left-aligned
    align = ["---" if i < 2 or name == "File" else "---:" for i, name in enumerate(header)]
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    for r, row in enumerate(rows):
        cells = [f"**{c}**" if best.get(j) == r and len(rows) > 1 else c for j, c in enumerate(row)]
        out.append("| " + " | ".join(cells) + " |")
    return out


def _best(values: np.ndarray, higher: bool) -> dict[int, int]:
    """Column -> row index of its best value; ``values`` (rows, cols)."""
    idx = np.argmax(values, axis=0) if higher else np.argmin(values, axis=0)
    return {j: int(i) for j, i in enumerate(idx)}


def markdown_report(spec: DatasetSpec, results: Sequence[MethodResult], gt_path: Path) -> str:
    """Tables like the paper's: a summary (headline metric, success rates) and per-joint values."""
    unit = "px" if spec.intrinsics is None else "mm"
    n = results[0].metrics["num_frames"]
    plural = "s" if len(results) > 1 else ""
    bold = " Best value per column in bold." if len(results) > 1 else ""
    lines = [f"# {spec.name}: comparison of {len(results)} method{plural}", "",
             f"Ground truth: `{gt_path}` ({n} frames, {spec.num_joints} joints).{bold}", ""]

    header = ["#", "Method"]
    cols: list[tuple[list[float], bool, str]] = []  # values, higher-is-better, format
    if "map" in results[0].metrics:
        header.append("mAP (%)")
        cols.append(([100 * r.metrics["map"] for r in results], True, "{:.2f}"))
    if "pdj" in results[0].metrics:
        for ratio in results[0].metrics["pdj"]:
            header.append(f"PDJ {ratio} (%)")
            cols.append(([100 * r.metrics["pdj"][ratio] for r in results], True, "{:.1f}"))
        header.append("PDJ average (%)")
        cols.append(([100 * r.metrics["pdj_average"] for r in results], True, "{:.1f}"))
    header.append(f"Mean error ({unit})")
    cols.append(([r.metrics[f"mean_error_{unit}"] for r in results], False, "{:.3f}"))
    if _reports_success(spec):
        for t in REPORT_THRESHOLDS_MM:
            header.append(f"SR ≤{t} mm (%)")
            cols.append(([100 * r.metrics["success_rate"][str(t)] for r in results], True, "{:.1f}"))
    header.append("File")
    table = np.array([c[0] for c in cols]).T  # (methods, columns)
    best = {j + 2: row for j, row in _best(table, True).items() if cols[j][1]}
    best.update({j + 2: row for j, row in _best(table, False).items() if not cols[j][1]})
    rows = [[str(i + 1), r.name, *(fmt.format(table[i, j]) for j, (_, _, fmt) in enumerate(cols)), f"`{r.path.name}`"]
            for i, r in enumerate(results)]
    lines += ["## Summary", "", *_table(header, rows, best), ""]
    if _reports_success(spec):
        lines += ["SR ≤t: percentage of frames whose maximum joint error is at most t mm.", ""]

    if "per_group_map" in results[0].metrics:
        groups = list(results[0].metrics["per_group_map"])
        values = np.array([[100 * r.metrics["per_group_map"][g] for g in groups] for r in results])
        rows = [[str(i + 1), r.name, *(f"{v:.2f}" for v in values[i])] for i, r in enumerate(results)]
        lines += ["## Average precision per joint group (%), 10 cm rule", "",
                  *_table(["#", "Method", *groups], rows, {j + 2: i for j, i in _best(values, True).items()}), ""]

    names = list(spec.joint_names)
    key = f"per_joint_error_{unit}"
    values = np.array([[r.metrics[key][j] for j in names] for r in results])
    rows = [[str(i + 1), r.name, *(f"{v:.2f}" for v in values[i])] for i, r in enumerate(results)]
    lines += [f"## Error per joint ({unit})", "",
              *_table(["#", "Method", *names], rows, {j + 2: i for j, i in _best(values, False).items()}), ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures
def _styles(n: int) -> list[dict[str, Any]]:
    """Distinct colour / line style per method: 10 colours x 3 dash patterns (hatches for bars)."""
    import matplotlib

    colours = matplotlib.colormaps["tab10"].colors
    dashes = ["-", "--", ":"]
    return [{"color": colours[i % 10], "linestyle": dashes[(i // 10) % 3]} for i in range(n)]


def _hatches(n: int) -> list[str]:
    # the bar counterpart of the dash patterns: methods 11-20 hatched, 21-30 dotted
    return [("", "///", "...")[(i // 10) % 3] for i in range(n)]


def _save(fig: Any, path: Path) -> None:
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120, bbox_inches="tight")


def _headline(r: MethodResult) -> str:
    m = r.metrics
    if "map" in m:
        return f"{r.name} ({_pct(m['map'])} % mAP)"
    if "pdj_average" in m:
        return f"{r.name} ({_pct(m['pdj_average'])} % PDJ)"
    return f"{r.name} ({m['mean_error_mm']:.3f} mm)"


def plot_curves(
    spec: DatasetSpec, results: Sequence[MethodResult], path: Path, highlight: Sequence[str] = ()
) -> None:
    """The protocol's curve: success rate over max-joint-error thresholds (hands), PDJ over torso
    ratios (2D). Methods in ``highlight`` are drawn thick, on top, with a bold legend entry."""
    import matplotlib.pyplot as plt

    key = "success_rate" if _reports_success(spec) else "pdj"
    fig, ax = plt.subplots(figsize=(10, 6))
    for r, style in zip(results, _styles(len(results)), strict=True):
        x = [float(t) for t in r.metrics[key]]
        y = [100 * v for v in r.metrics[key].values()]
        strong = r.name in highlight
        ax.plot(x, y, label=_headline(r), linewidth=3.2 if strong else 1.6, zorder=3 if strong else 2,
                marker=None if len(x) > 10 else "o", **style)
    if key == "success_rate":
        ax.set_xlabel("maximum allowed distance to ground truth, per frame (mm)")
        ax.set_ylabel("frames with all joints within the distance (%)")
        ax.set_title(f"{spec.name}: success rate")
        ax.set_xlim(0, max(float(t) for t in results[0].metrics[key]))
    else:
        ax.set_xticks([float(k) for k in results[0].metrics[key]])
        ax.set_xlabel("PDJ threshold (fraction of torso diameter)")
        ax.set_ylabel("detected joints (%)")
        ax.set_title(f"{spec.name}: percentage of detected joints")
    ax.set_ylim(0, 100)
    ax.grid(True, alpha=0.35)
    _legend(ax, results, highlight)
    _save(fig, path)
    plt.close(fig)


def plot_group_ap(
    spec: DatasetSpec, results: Sequence[MethodResult], path: Path, highlight: Sequence[str] = ()
) -> None:
    """ITOP: average precision (10 cm rule) per joint group and the mean, grouped bars per method."""
    import matplotlib.pyplot as plt

    groups = list(results[0].metrics["per_group_map"])
    labels = [*groups, "mean (mAP)"]
    values = 100 * np.array([[*r.metrics["per_group_map"].values(), r.metrics["map"]] for r in results])
    m, k = values.shape
    width = 0.8 / m
    fig, ax = plt.subplots(figsize=(max(9.0, 0.25 * m * k + 2), 5.5))
    for i, (r, style) in enumerate(zip(results, _styles(m), strict=True)):
        bars = ax.bar(np.arange(k) + (i - (m - 1) / 2) * width, values[i], width, label=_headline(r),
                      color=style["color"])
        _emphasise(ax, bars, [r] * k, highlight)
        if m <= 3:  # few methods: the numbers fit on the bars
            ax.bar_label(bars, fmt="%.1f", fontsize=8, padding=2)
    ax.set_xticks(np.arange(k), labels, rotation=20, ha="right")
    ax.set_ylim(0, 105)
    ax.set_ylabel("average precision, error < 10 cm (%)")
    ax.set_title(f"{spec.name}: average precision per joint group")
    ax.grid(True, axis="y", alpha=0.35)
    _legend(ax, results, highlight)
    _save(fig, path)
    plt.close(fig)


def _legend(ax: Any, results: Sequence[MethodResult], highlight: Sequence[str]) -> None:
    legend = ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, title="best first", frameon=False)
    for text, r in zip(legend.get_texts(), results, strict=True):
        if r.name in highlight:
            text.set_fontweight("bold")


def _emphasise(ax: Any, bars: Any, results: Sequence[MethodResult], highlight: Sequence[str]) -> None:
    """Black outline on highlighted methods' bars and bold tick labels."""
    for bar, r in zip(bars, results, strict=True):
        if r.name in highlight:
            bar.set_edgecolor("black")
            bar.set_linewidth(1.5)


def _bold_ticks(ax: Any, highlight: Sequence[str]) -> None:
    for label in ax.get_yticklabels():
        if label.get_text() in highlight:
            label.set_fontweight("bold")


def plot_per_joint(
    spec: DatasetSpec, results: Sequence[MethodResult], path: Path, highlight: Sequence[str] = ()
) -> None:
    """Error per joint: one small panel per joint (and the mean), methods as bars in the same order
    and colours as the legend of the curves, best method at the top. Readable for 1 to ~30 methods."""
    import matplotlib.pyplot as plt

    unit = "px" if spec.intrinsics is None else "mm"
    labels = [*spec.joint_names, "mean (all joints)"]
    values = np.array([[*r.metrics[f"per_joint_error_{unit}"].values(), r.metrics[f"mean_error_{unit}"]]
                       for r in results])  # (methods, K + 1)
    m, k = values.shape
    ncols = min(5, k)
    nrows = -(-k // ncols)
    fig, axes = plt.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False,
                             figsize=(3.2 * ncols + 1.5, nrows * (0.16 * m + 0.9) + 0.6))
    colours = [s["color"] for s in _styles(m)]
    y = np.arange(m)
    for j, ax in enumerate(axes.flat):
        if j >= k:
            ax.set_visible(False)
            continue
        bars = ax.barh(y, values[:, j], color=colours, height=0.8, hatch=_hatches(m), edgecolor="white", linewidth=0)
        _emphasise(ax, bars, results, highlight)
        lead = "best " if m > 1 else ""
        ax.set_title(f"{labels[j]}  ({lead}{values[:, j].min():.1f})", fontsize=10)
        ax.grid(True, axis="x", alpha=0.35)
        ax.tick_params(axis="y", labelsize=8)
    axes[0, 0].set_yticks(y, [r.name for r in results])
    for ax in axes[:, 0]:
        _bold_ticks(ax, highlight)
    axes[0, 0].invert_yaxis()
    axes[0, 0].set_xlim(0, float(values.max()) * 1.05)
    for ax in axes[-1]:
        ax.set_xlabel(f"mean distance error ({unit})")
    if k % ncols:
        for ax in axes[-2, k % ncols:]:
            ax.tick_params(labelbottom=True)  # panels above an empty slot show their own x axis
    fig.suptitle(f"{spec.name}: error per joint, methods best first", fontsize=12)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_mean_error(
    spec: DatasetSpec, results: Sequence[MethodResult], path: Path, highlight: Sequence[str] = ()
) -> None:
    """Horizontal bars of the mean error per method, best at the top, values written on the bars."""
    import matplotlib.pyplot as plt

    unit = "px" if spec.intrinsics is None else "mm"
    values = [r.metrics[f"mean_error_{unit}"] for r in results]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(results) + 1.5))
    y = np.arange(len(results))
    bars = ax.barh(y, values, color=[s["color"] for s in _styles(len(results))], hatch=_hatches(len(results)),
                   edgecolor="white", linewidth=0)
    _emphasise(ax, bars, results, highlight)
    for yi, v in zip(y, values, strict=True):
        ax.text(v, yi, f" {v:.3f}", va="center", fontsize=9)
    ax.set_yticks(y, [r.name for r in results])
    _bold_ticks(ax, highlight)
    ax.invert_yaxis()
    ax.set_xlim(0, max(values) * 1.15)
    ax.set_xlabel(f"mean distance error ({unit})")
    ax.set_title(f"{spec.name}: mean error per method")
    ax.grid(True, axis="x", alpha=0.35)
    _save(fig, path)
    plt.close(fig)


# --------------------------------------------------------------------------- compare
def compare(
    dataset: str | DatasetSpec,
    gt_path: str | Path,
    methods: Sequence[tuple[str, str | Path]],
    out_dir: str | Path,
    *,
    gt_coords: str = "auto",
    highlight: Sequence[str] = (),
) -> dict[str, Path]:
    """Evaluate every (name, prediction file) against ``gt_path`` and write the report into ``out_dir``.
    ``highlight`` names methods to emphasise in the figures (e.g. your own).

    Returns the written files by kind: ``markdown``, ``json``, ``curves``, ``per_joint``, ``mean_error``.
    """
    import matplotlib

    matplotlib.use("Agg")  # files only; never open a window
    spec = dataset if isinstance(dataset, DatasetSpec) else get_spec(dataset)
    if not methods:
        raise ValueError("compare needs at least one METHOD=FILE")
    gt = load_uvd(spec, gt_path, gt_coords)
    results = []
    for name, file in methods:
        pred = load_uvd(spec, file)
        results.append(MethodResult(name, Path(file), evaluate(spec, align(pred, gt), gt.values)))
    results.sort(key=lambda r: _sort_key(r.metrics))
    unknown = [h for h in highlight if h not in {r.name for r in results}]
    if unknown:
        raise ValueError(f"--highlight {unknown[0]!r} is not one of the methods: {', '.join(r.name for r in results)}")

    out = Path(out_dir)
    names = {
        "markdown": "report.md",
        "json": "results.json",
        "curves": "success_rate.png" if _reports_success(spec) else "pdj.png" if spec.is_2d else "ap.png",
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
