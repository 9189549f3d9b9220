"""The figures of ``a2j compare`` (and the demo): success-rate or PDJ curves (Fig. 8 left), ITOP's
per-group AP, per-joint error (Fig. 8 right) and mean error, one style per method, highlighted
methods emphasised. Imports matplotlib: import this module only to draw."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from a2j.data.specs import DatasetSpec
from a2j.evaluation.tables import MethodResult, pct, reports_success
from a2j.fileio import atomic_write

__all__ = ["plot_curves", "plot_group_ap", "plot_per_joint", "plot_mean_error"]


def _styles(n: int) -> list[dict[str, Any]]:
    """Distinct colour / line style per method: 10 colours x 3 dash patterns (hatches for bars)."""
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
        return f"{r.name} ({pct(m['map'])} % mAP)"
    if "pdj_average" in m:
        return f"{r.name} ({pct(m['pdj_average'])} % PDJ)"
    return f"{r.name} ({m['mean_error_mm']:.3f} mm)"


def plot_curves(
    spec: DatasetSpec, results: Sequence[MethodResult], path: Path, highlight: Sequence[str] = ()
) -> None:
    """The protocol's curve: success rate over max-joint-error thresholds (hands), PDJ over torso
    ratios (2D). Methods in ``highlight`` are drawn thick, on top, with a bold legend entry."""
    key = "success_rate" if reports_success(spec) else "pdj"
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
    axes[0, 0].set_xlim(0, max(float(values.max()), 1.0) * 1.05)  # all-zero errors still get an axis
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
    ax.set_xlim(0, max(max(values), 1.0) * 1.15)
    ax.set_xlabel(f"mean distance error ({unit})")
    ax.set_title(f"{spec.name}: mean error per method")
    ax.grid(True, axis="x", alpha=0.35)
    _save(fig, path)
    plt.close(fig)


# --------------------------------------------------------------------------- compare
