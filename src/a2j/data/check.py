"""``a2j data check``: what is in a dataset folder and what is wrong with it.

It never stops at a bad file: every problem is recorded with the file and the field it is in,
and the summary lists them. Labels and priors are checked as whole arrays; depth frames one by
one (they are separate files).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from a2j.data.readers import open_dataset, reader_options
from a2j.data.readers.base import Reader
from a2j.data.readers.custom import CustomReader
from a2j.data.readers.files import UnknownSplitError, read_label_lines
from a2j.data.specs import MM_PER_UNIT
from a2j.data.stats import frame_selection

__all__ = ["Problem", "CheckReport", "check_dataset", "check_reader"]

_SHOW = 20  # problems printed per kind in the summary


@dataclass
class Problem:
    """One thing wrong: the file, the field in it, and what."""

    file: str
    field: str
    message: str

    def __str__(self) -> str:
        # Reader errors already start with the file name and name the field.
        return self.message if self.message.startswith(self.file) else f"{self.file}: {self.field}: {self.message}"


@dataclass
class CheckReport:
    dataset: str
    split: str
    root: str
    frames: int = 0                     # frames the reader lists
    checked: int = 0                    # depth frames opened
    labelled: bool = False
    prior_source: str = "none"
    depth_min: float | None = None      # over valid (> 0) pixels of the checked frames
    depth_max: float | None = None
    depth_unit: str = ""
    valid_fraction: float | None = None  # mean share of valid pixels per frame
    problems: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)  # readable, but implausible: the numbers say why
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        d = asdict(self)
        d["problems"] = [str(p) for p in self.problems]
        d["warnings"] = [str(p) for p in self.warnings]
        d["ok"] = self.ok
        return d

    def summary(self) -> str:
        lines = [f"{self.dataset} '{self.split}' at {self.root}",
                 f"  frames: {self.frames} (depth checked: {self.checked})",
                 f"  labels: {'yes' if self.labelled else 'no'};  priors: {self.prior_source}"]
        if self.depth_min is not None:
            lines.append(f"  depth range: {self.depth_min:g} .. {self.depth_max:g} {self.depth_unit}; "
                         f"valid pixels per frame: {100 * self.valid_fraction:.1f}% on average")
        lines += [f"  note: {n}" for n in self.notes]
        lines += [f"  warning: {w}" for w in self.warnings]
        by_field: dict[str, list[Problem]] = {}
        for p in self.problems:
            by_field.setdefault(p.field, []).append(p)
        for name, group in by_field.items():
            lines.append(f"  {len(group)} problem(s) in {name}:")
            lines += [f"    {p}" for p in group[:_SHOW]]
            if len(group) > _SHOW:
                lines.append(f"    ... and {len(group) - _SHOW} more")
        lines.append("  OK" if self.ok else f"  {len(self.problems)} problem(s) found")
        return "\n".join(lines)


def check_dataset(
    name: str, root: str | Path, split: str = "test", *, limit: int | None = None, progress: bool = True, **options
) -> CheckReport:
    """Open and check one split. A dataset that cannot even be opened gives a report with that problem;
    an unknown dataset name is a usage error (ValueError), not a finding about the folder."""
    known = reader_options(name)
    unknown = sorted(set(options) - set(known))
    if unknown:  # usage errors, like an unknown dataset name
        raise ValueError(f"{name}: unknown reader option(s) {', '.join(unknown)}; known: {', '.join(known)}")
    try:
        reader = open_dataset(name, root, split, **options)
    except UnknownSplitError:
        raise
    except (ValueError, FileNotFoundError, OSError) as err:
        report = CheckReport(name, split, str(root))
        report.problems.append(Problem(str(root), "open", str(err)))
        return report
    return check_reader(reader, limit=limit, progress=progress)


def _label_problems(reader: Reader, where: list[str]) -> list[Problem]:
    """Non-finite joints, joints outside the image, non-positive joint depth: (N, K, C) at once."""
    spec, joints = reader.spec, reader.joints_uvd
    W, H = spec.image_size
    out: list[Problem] = []
    finite = np.isfinite(joints).all(axis=-1)
    u, v = joints[..., 0], joints[..., 1]
    outside = finite & ((u < 0) | (u > W - 1) | (v < 0) | (v > H - 1))
    for i, k in zip(*np.nonzero(~finite), strict=True):
        out.append(Problem(where[i], "joints_uvd", f"joint {k} ({spec.joint_names[k]}) is not a finite number"))
    for i, k in zip(*np.nonzero(outside), strict=True):
        out.append(Problem(where[i], "joints_uvd", f"joint {k} ({spec.joint_names[k]}) at u={u[i, k]:.1f}, "
                           f"v={v[i, k]:.1f} lies outside the {W}x{H} image"))
    if joints.shape[-1] == 3:
        behind = finite & (joints[..., 2] <= 0)
        for i, k in zip(*np.nonzero(behind), strict=True):
            out.append(Problem(where[i], "joints_uvd", f"joint {k} ({spec.joint_names[k]}) has depth "
                               f"{joints[i, k, 2]:g} <= 0"))
    return out


def _prior_problems(reader: Reader, where: list[str]) -> list[Problem]:
    out: list[Problem] = []
    if reader.spec.kind == "hand" and reader.centers is not None:
        c = reader.centers
        bad = ~np.isfinite(c).all(axis=1) | ~(c[:, 2] > 0)
        out += [Problem(where[i], "center", f"unusable centre prior {c[i].tolist()}") for i in np.nonzero(bad)[0]]
    if reader.spec.kind == "body" and reader.boxes is not None:
        b = reader.boxes
        bad = ~np.isfinite(b).all(axis=1) | ~(b[:, 2] > b[:, 0]) | ~(b[:, 3] > b[:, 1])
        out += [Problem(where[i], "box", f"empty or non-finite box prior {b[i].tolist()}") for i in np.nonzero(bad)[0]]
    return out


def check_reader(reader: Reader, *, limit: int | None = None, progress: bool = True) -> CheckReport:
    """Check labels and priors of all frames, and the depth files of all (or ``limit`` sampled) frames."""
    spec = reader.spec
    report = CheckReport(spec.name, reader.split, str(reader.root), frames=len(reader),
                         labelled=reader.joints_uvd is not None, prior_source=reader.prior_source,
                         depth_unit=spec.depth_unit)
    report.notes += reader.skipped
    empty = int((~np.asarray(getattr(reader, "present", True), dtype=bool)).sum())
    if empty:
        report.notes.append(f"{empty} frames without a hand or person ({reader.empty_source}): left out of "
                            "training, of the error and of the statistics")
    where = [f"{reader.names[i]}" for i in range(len(reader))]
    if reader.joints_uvd is not None:
        report.problems += _label_problems(reader, where)
    report.problems += _prior_problems(reader, where)
    if reader.prior_source == "none":
        report.notes.append("no prior file and no labels: priors will be found in each frame (auto)")
    report.warnings += _listing_warnings(reader, where) + _camera_warnings(reader)
    pairs: list[np.ndarray] = []  # (label d, frame d) at labelled joints of the checked frames
    lo, hi, valid_sum = np.inf, -np.inf, 0.0
    for i in tqdm(frame_selection(len(reader), limit), desc=f"check {spec.name}", disable=not progress):
        i = int(i)
        try:
            depth = reader.load_depth(i)
        except Exception as err:  # a bad file of any kind is a finding, not a crash
            report.problems.append(Problem(str(reader.path(i)), "depth", str(err) or type(err).__name__))
            continue
        report.checked += 1
        if not np.isfinite(depth).all():
            report.problems.append(Problem(str(reader.path(i)), "depth", f"frame {where[i]} holds NaN or inf"))
        valid = np.isfinite(depth) & (depth > 0)
        if not valid.any():
            report.problems.append(Problem(str(reader.path(i)), "depth", f"frame {where[i]} has no valid pixel"))
            continue
        values = depth[valid]
        lo, hi = min(lo, float(values.min())), max(hi, float(values.max()))
        valid_sum += valid.mean()
        if reader.joints_uvd is not None and reader.joints_uvd.shape[-1] == 3:
            pairs.append(_depth_at_joints(reader.joints_uvd[i], depth))
    if np.isfinite(lo):
        report.depth_min, report.depth_max = lo, hi
        report.valid_fraction = valid_sum / max(report.checked, 1)
    report.warnings += _depth_warnings(reader, report, np.concatenate(pairs) if pairs else np.zeros((0, 2)))
    return report


# Plausible ranges behind the warnings (mm). A hand is held 0.1-2.5 m from a depth camera; a body
# stands 0.3-10 m away; a crop narrower than 32 px is upscaled several times to the network's size.
_HAND_MM = (100.0, 2500.0)
_BODY_MM = (300.0, 10000.0)
_MIN_CROP_PX = 32.0
_RATIO = (0.5, 2.0)  # label depth / frame depth at the joint's pixel


def _listing_warnings(reader: Reader, where: list[str]) -> list[Problem]:
    """Frames listed twice in this split, and (custom layout) frames of this split also in another."""
    out: list[Problem] = []
    names, counts = np.unique(np.asarray(reader.names), return_counts=True)
    for name, n in zip(names[counts > 1], counts[counts > 1], strict=True):
        out.append(Problem(str(name), "listing", f"frame {name} is listed {n} times in split '{reader.split}'"))
    if isinstance(reader, CustomReader):
        for other in sorted(p.stem for p in Path(reader.root).glob("*.txt")):
            if other == reader.split or other.startswith(("centers_", "boxes_")):
                continue
            try:
                others = set(read_label_lines(Path(reader.root) / f"{other}.txt", 3 * reader.spec.num_joints,
                                              allow_unlabelled=True)[0])
            except (ValueError, OSError):
                continue  # a broken other split is its own check's finding
            shared = sorted(set(reader.names) & others)
            if shared:
                out.append(Problem(f"{reader.root}/{other}.txt", "listing",
                                   f"{len(shared)} frame(s) of split '{reader.split}' are also listed in split "
                                   f"'{other}' (first: {shared[0]}): a test frame seen in training scores too well"))
    return out


def _camera_warnings(reader: Reader) -> list[Problem]:
    """A principal point outside the image; hand crops of a few pixels (fx in another unit)."""
    spec, out = reader.spec, []
    if spec.intrinsics is None:
        return out
    W, H = spec.image_size
    fx, cx, cy = spec.intrinsics.fx, spec.intrinsics.cx, spec.intrinsics.cy
    if not (0 <= cx <= W and 0 <= cy <= H):
        out.append(Problem(str(reader.root), "intrinsics", f"principal point (cx, cy) = ({cx:g}, {cy:g}) lies "
                           f"outside the {W}x{H} image: intrinsics of another resolution, or in another order?"))
    if spec.kind == "hand" and spec.cube_xy and reader.centers is not None:
        d = reader.centers[:, 2]
        d = d[np.isfinite(d) & (d > 0)]
        if len(d):
            side = 2 * spec.cube_xy * abs(fx) / float(np.median(d))
            if side < _MIN_CROP_PX:
                out.append(Problem(str(reader.root), "intrinsics", f"hand crops are about {side:.0f} px wide "
                                   f"(cube ±{spec.cube_xy:g} mm at the median centre depth {np.median(d):g} mm with "
                                   f"fx = {fx:g}), upscaled to {spec.input_size} px: fx in another unit?"))
    return out


def _depth_at_joints(joints: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(M, 2) pairs (label d, frame d at the joint's pixel) of one frame's labelled joints, (K, 3)."""
    H, W = depth.shape
    j = joints[np.isfinite(joints).all(axis=1)]
    u, v = np.round(j[:, 0]).astype(np.int64), np.round(j[:, 1]).astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    frame_d = depth[v[inside], u[inside]]
    keep = np.isfinite(frame_d) & (frame_d > 0)
    return np.column_stack([j[inside, 2][keep], frame_d[keep]])


def _depth_warnings(reader: Reader, report: CheckReport, pairs: np.ndarray) -> list[Problem]:
    """Label depths against the frames' depth at the joints, and the depth range against the object kind."""
    spec, out = reader.spec, []
    unit = spec.depth_unit
    if len(pairs) and (pairs[:, 0] > 0).all():
        ratio = float(np.median(pairs[:, 0] / pairs[:, 1]))
        if not _RATIO[0] <= ratio <= _RATIO[1]:
            out.append(Problem(str(reader.root), "joints_uvd", f"label depths are {ratio:.2g}x the frames' depth "
                               f"at the joints' pixels (median label d {np.median(pairs[:, 0]):g}, frame "
                               f"{np.median(pairs[:, 1]):g} {unit}, {len(pairs)} joints): labels or frames in "
                               f"another unit than depth_unit '{unit}'?"))
    if unit not in MM_PER_UNIT or report.depth_min is None:
        return out
    lo_mm, hi_mm = _HAND_MM if spec.kind == "hand" else _BODY_MM
    nearest, farthest = (report.depth_min * MM_PER_UNIT[unit], report.depth_max * MM_PER_UNIT[unit])
    if nearest > hi_mm:
        what = "hand" if spec.kind == "hand" else "body"
        out.append(Problem(str(reader.root), "depth", f"the nearest valid pixel of the checked frames is at "
                           f"{nearest:g} mm: no {what} within {hi_mm / 1000:g} m; depth in another unit (0.1 mm?) "
                           f"than depth_unit '{unit}'?"))
    elif farthest < lo_mm:
        out.append(Problem(str(reader.root), "depth", f"the farthest valid pixel of the checked frames is at "
                           f"{farthest:g} mm: depth in another unit than depth_unit '{unit}'?"))
    return out
