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
from a2j.data.readers.files import UnknownSplitError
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
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        d = asdict(self)
        d["problems"] = [str(p) for p in self.problems]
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
    where = [f"{reader.names[i]}" for i in range(len(reader))]
    if reader.joints_uvd is not None:
        report.problems += _label_problems(reader, where)
    report.problems += _prior_problems(reader, where)
    if reader.prior_source == "none":
        report.notes.append("no prior file and no labels: priors will be found in each frame (auto)")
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
    if np.isfinite(lo):
        report.depth_min, report.depth_max = lo, hi
        report.valid_fraction = valid_sum / max(report.checked, 1)
    return report
