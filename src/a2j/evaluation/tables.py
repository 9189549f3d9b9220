"""Text results: the ``a2j evaluate`` summary, the methods of ``a2j compare``, and its markdown tables
(like the paper's Tables 2-5). Methods are sorted best first."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from a2j.data.specs import DatasetSpec, dataset_names

__all__ = [
    "MethodResult", "default_method_name", "parse_methods", "format_summary", "markdown_report",
    "reports_success", "sort_key", "pct", "REPORT_THRESHOLDS_MM",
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
def pct(x: float) -> str:
    return f"{100 * x:.2f}"


def format_summary(result: dict[str, Any]) -> str:
    """The plain-text block ``a2j evaluate`` prints for one metric dict."""
    lines = [f"{result['dataset']}: {result['num_frames']} frames, {result['num_joints']} joints"]
    unit = "mm" if "mean_error_mm" in result else "px"
    width = max(len(n) for n in [*result[f"per_joint_error_{unit}"], *result.get("per_group_map", {})]) + 2
    if "map" in result:
        lines.append(f"mAP (10 cm rule)      {pct(result['map'])} %")
        lines.append("AP per joint group (%):")
        for name, v in result.get("per_group_map", result["per_joint_map"]).items():
            lines.append(f"  {name:<{width}}{pct(v):>7}")
    if "pdj" in result:
        lines.append("PDJ (%): " + "  ".join(f"{r}: {pct(v)}" for r, v in result["pdj"].items()))
        lines.append(f"PDJ average           {pct(result['pdj_average'])} %")
    lines.append(f"mean error            {result[f'mean_error_{unit}']:.3f} {unit}")
    if "success_rate" in result and "map" not in result:  # bodies: errors of 5-10 cm make 0-40 mm moot
        rates = "  ".join(f"<={t} mm: {pct(result['success_rate'][str(t)])}" for t in REPORT_THRESHOLDS_MM)
        lines.append(f"success rate (%)      {rates}   (frames whose maximum joint error is within)")
    if conf := result.get("joint_confidence"):
        lines.append(f"joint confidence      Spearman with the error {conf['spearman']:+.3f} (within a joint "
                     f"{conf['spearman_within_joint']:+.3f}); least confident {100 * conf['share']:.0f} %: "
                     f"{conf['least_confident_error']:.2f} {unit}, the rest {conf['rest_error']:.2f} {unit}")
    lines.append(f"error per joint ({unit}):")
    for name, v in result[f"per_joint_error_{unit}"].items():
        lines.append(f"  {name:<{width}}{v:>8.3f}")
    return "\n".join(lines)


def reports_success(spec: DatasetSpec) -> bool:
    # Success frames (max joint error <= 0..80 mm) are the hand protocol; ITOP reports mAP, K2HPD PDJ.
    return spec.intrinsics is not None and spec.map_threshold_mm is None


def sort_key(result: dict[str, Any]) -> float:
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
    if reports_success(spec):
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
    if reports_success(spec):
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
