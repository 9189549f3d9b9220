"""`a2j benchmark live`: the whole frame's speed and the tracker's accuracy, side by side, on labelled
sequences (``a2j synth --motion``, or any split whose frames are in sequence order).

The split's frames are read into memory first, so the figures are the pipeline's, not the disk's.
Then every mode runs the same frames through :func:`a2j.inference.live.run_live` (capture thread,
tracker, pose records):

- ``network only``: the checkpoint's runner at batch 1 on one crop, nothing else (the ceiling);
- ``per-frame detection``: the automatic centre on every frame (the paper's protocol, ``--no-track``);
- ``tracking``: each crop from the previous pose (``--no-smooth``);
- ``tracking + filter``: the same with the One Euro filter (``a2j live``'s default).

Columns: FPS of the whole loop; ``mean_error_mm`` over the frames whose hand is wholly in view
(a frame where no pose lies on the hand — mean error within the cube — counts in ``missed``);
``fast_error_mm``, the same on frames whose palm moves faster than 300 mm/s (the filter's lag
shows there); ``jitter_mm``, the RMS of the second difference over time of each joint's error
(pose − label), on three consecutive frames of one track whose pose is on the hand: the
frame-to-frame noise that the hand's own motion does not explain; ``center_off``, the fraction of
the frames on the hand whose crop centre lies more than half a cube from the labelled centre;
``reacquire``, the most frames after the hand comes back into view until a pose is on it again;
``detections`` and the mean ``latency_ms`` from a frame's arrival to its pose written.

On a split with a second hand (``a2j synth --two-hands``) the columns above are the labelled (right)
hand's, and four more are the pair's, on the frames where both lie wholly in the image and the left
one is not mostly hidden: ``both_found`` (the share with a pose on each), ``id_swaps`` (an id that was
one hand's later on the other), ``left_error_mm`` and ``handedness`` (the share of the poses on a
hand that name its side). ``max_hands`` follows the checkpoint (``default_max_hands``) unless given.

On body sequences (``a2j synth --motion`` on a body layout) the columns are the person's: a pose is on
the person when its mean joint error is under ``_BODY_REACH_MM``, ``center_off`` is the share of crops
whose box misses the labelled box's middle, ``fast`` is faster than 600 mm/s; with a second person
(``--two-people``) the pair's columns are ``both_found``, ``id_swaps`` and ``second_error_mm``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from a2j.camera import uvd_to_xyz
from a2j.data.readers import open_dataset
from a2j.data.specs import MM_PER_UNIT
from a2j.fileio import write_json_atomic
from a2j.inference.live import run_live
from a2j.inference.predictor import Predictor
from a2j.inference.tracker import Tracker, TrackFrame, default_max_hands
from a2j.runtime.runner import batch1_ms

__all__ = ["LiveBenchmarkSettings", "MODES", "live_benchmark", "format_live", "write_json"]

#: mode name -> (track, smooth)
MODES = {"per-frame detection": (False, False), "tracking": (True, False), "tracking + filter": (True, True)}
_FAST_MM_PER_S = {"hand": 300.0, "body": 600.0}
#: A body pose whose mean joint error is under this is on the person (a hand's: under its cube).
_BODY_REACH_MM = 500.0


def _reach_mm(spec: Any) -> float:
    """How near (mean joint error, mm) a pose must be to a labelled hand or person to be on it."""
    return float(spec.cube_xy) * MM_PER_UNIT[spec.depth_unit] if spec.kind == "hand" else _BODY_REACH_MM


@dataclass(frozen=True)
class LiveBenchmarkSettings:
    """What ``a2j benchmark live`` measures (its options, parsed by ``a2j.cli.benchmark``)."""

    checkpoint: str
    data_root: str
    dataset: str
    split: str = "test"
    backend: str = "native"
    threads: int = 1
    frames: int | None = None   # the first N frames of the split (None: all)
    rate: float = 30.0          # frames per second of the sequence (the filter's clock)
    max_hands: int | None = None  # hands followed at once (None: the checkpoint's default)


@dataclass
class _Truth:
    uvd: np.ndarray          # (N, K, 3) labels, image px + depth unit
    xyz_mm: np.ndarray       # (N, K, 3)
    priors: np.ndarray       # (N, 3) labelled crop centres in camera mm (hands), (N, 4) boxes px (bodies)
    in_view: np.ndarray      # (N,) every joint inside the image
    fast: np.ndarray         # (N,) the joints' middle faster than _FAST_MM_PER_S
    left_mm: np.ndarray | None = None  # (N, K, 3) the second hand's (person's) joints, NaN where there is none
    both: np.ndarray | None = None     # (N,) both wholly in the image, the second mostly visible


def _truth(reader: Any, n: int, rate: float) -> _Truth:
    spec = reader.spec
    if reader.joints_uvd is None or spec.intrinsics is None or spec.is_2d or spec.depth_unit not in MM_PER_UNIT:
        raise ValueError(f"{reader.root}: a2j benchmark live needs labelled 3D frames with a camera (a hand or body "
                         "layout with metric depth, e.g. a2j synth --motion)")
    priors = reader.centers if spec.kind == "hand" else reader.boxes
    if priors is None:
        raise ValueError(f"{reader.root}: a2j benchmark live needs the split's centre (box) file (a2j synth "
                         "writes one)")
    scale = MM_PER_UNIT[spec.depth_unit]
    uvd = np.asarray(reader.joints_uvd[:n], np.float64)
    xyz = uvd_to_xyz(uvd, spec.intrinsics) * scale
    w, h = spec.image_size
    in_view = ((uvd[..., 0] >= 0) & (uvd[..., 0] < w) & (uvd[..., 1] >= 0) & (uvd[..., 1] < h)).all(axis=1)
    palm = xyz.mean(axis=1)
    speed = np.r_[0.0, np.linalg.norm(np.diff(palm, axis=0), axis=-1) * rate]
    priors = np.asarray(priors[:n], np.float64)
    truth = _Truth(uvd, xyz, uvd_to_xyz(priors, spec.intrinsics) * scale if spec.kind == "hand" else priors,
                   in_view, speed > _FAST_MM_PER_S[spec.kind])
    others = (reader.other_hands if spec.kind == "hand" else reader.other_people)[:n]
    if any(others):
        left = np.full_like(xyz, np.nan)
        both = np.zeros(n, dtype=bool)
        for i, hands in enumerate(others):
            if hands:
                luvd = np.asarray(hands[0].joints_uvd, np.float64)
                left[i] = uvd_to_xyz(luvd, spec.intrinsics) * scale
                inside = ((luvd[:, 0] >= 0) & (luvd[:, 0] < w) & (luvd[:, 1] >= 0) & (luvd[:, 1] < h)).all()
                both[i] = in_view[i] and inside and hands[0].visible.mean() >= 0.6
        truth.left_mm, truth.both = left, both
    return truth


def _row(name: str, frames: Sequence[TrackFrame], stats: dict, truth: _Truth, predictor: Predictor) -> dict:
    spec = predictor.spec
    scale = MM_PER_UNIT[spec.depth_unit]
    n = len(truth.in_view)
    pose = np.full((n, spec.num_joints, 3), np.nan)
    off = np.full(n, np.nan)
    ids = np.full(n, -1)
    for f in frames:
        found = [h for h in f.hands if h.plausible and h.joints_xyz is not None]
        if found:  # the hand nearest to the labelled one
            near = min(found, key=lambda h: float(np.linalg.norm(h.joints_xyz * scale - truth.xyz_mm[f.index],
                                                                 axis=-1).mean()))
            pose[f.index] = near.joints_xyz * scale
            ids[f.index] = near.id
            prior = np.asarray(near.prediction.prior, np.float64)
            if spec.kind == "hand":  # the crop's centre, from the labelled one (mm)
                off[f.index] = np.linalg.norm(uvd_to_xyz(prior, spec.intrinsics) * scale - truth.priors[f.index])
            else:  # whether the labelled box's middle lies outside the crop's box
                box = truth.priors[f.index]
                u, v = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
                off[f.index] = 0.0 if prior[0] <= u < prior[2] and prior[1] <= v < prior[3] else np.inf
    error = np.linalg.norm(pose - truth.xyz_mm, axis=-1).mean(axis=1)         # (N,) NaN where not found
    view = truth.in_view
    err = pose - truth.xyz_mm                                                  # (N, K, 3)
    second = err[2:] - 2 * err[1:-1] + err[:-2]
    # on the hand (mean error within the cube) in three frames of one track: a jump to another object is
    # a miss, not jitter
    reach = _reach_mm(spec)
    on = view & (np.nan_to_num(error, nan=np.inf) < reach)
    ok = on[2:] & on[1:-1] & on[:-2] & (ids[2:] == ids[:-2]) & np.isfinite(second).all(axis=(1, 2))
    jitter = float(np.sqrt(np.mean(np.sum(second[ok] ** 2, axis=-1)))) if ok.any() else None
    found = np.nan_to_num(error, nan=np.inf) < reach  # a pose on the hand, not on what lies beside it
    returns = [i for i in range(1, n) if view[i] and not view[i - 1]]
    reacquire = [next((j - i for j in range(i, n) if found[j]), n - i) for i in returns]
    return {
        "mode": name, "fps": round(stats["fps"], 2),
        "mean_error_mm": _round(np.nanmean(error[view]) if (view & found).any() else None),
        "fast_error_mm": _round(np.nanmean(error[view & truth.fast]) if (view & truth.fast & found).any() else None),
        "jitter_mm": _round(jitter), "missed": int((view & ~found).sum()), "in_view": int(view.sum()),
        "center_off": _round(float(np.mean(off[view & found] > reach / 2)) if (view & found).any() else None, 4),
        "reacquire_frames": max(reacquire) if reacquire else None, "detections": int(stats["redetections"]),
        "latency_ms": round(stats["latency_ms"], 2),
        **{k: round(stats[k], 3) for k in ("read_ms", "find_ms", "crop_ms", "forward_decode_ms", "output_ms")},
        **(_pair(frames, truth, spec) if truth.both is not None else {}),
    }


def _pair(frames: Sequence[TrackFrame], truth: _Truth, spec: Any) -> dict:
    """The two-hand (two-person) columns (module docstring). Hands: "right" is the labelled hand,
    "left" the other; people: the label files' person and the second one."""
    scale = MM_PER_UNIT[spec.depth_unit]
    reach = _reach_mm(spec)
    both = found = swaps = 0
    left_errors, sides, last = [], [], {}
    for f in frames:
        labelled = {"right": truth.xyz_mm[f.index], "left": truth.left_mm[f.index]}
        on: dict[str, int] = {}
        for hand in (h for h in f.hands if h.plausible and h.joints_xyz is not None):
            for side, joints in labelled.items():
                error = float(np.linalg.norm(hand.joints_xyz * scale - joints, axis=-1).mean())
                if np.isfinite(error) and error < reach:
                    on[side] = hand.id
                    if spec.kind == "hand":
                        sides.append(hand.handedness == side)
                    if side == "left" and truth.both[f.index]:
                        left_errors.append(error)
        for side, ident in on.items():
            swaps += last.get("left" if side == "right" else "right") == ident
            last[side] = ident
        if truth.both[f.index]:
            both += 1
            found += len(on) == 2
    other = _round(float(np.mean(left_errors)) if left_errors else None)
    if spec.kind != "hand":
        return {"both_found": _round(found / both if both else None, 4), "id_swaps": int(swaps),
                "second_error_mm": other, "both_in_view": int(both)}
    return {"both_found": _round(found / both if both else None, 4), "id_swaps": int(swaps), "left_error_mm": other,
            "handedness": _round(float(np.mean(sides)) if sides else None, 4), "both_in_view": int(both)}


def _round(value: float | None, digits: int = 3) -> float | None:
    return None if value is None or not np.isfinite(value) else round(float(value), digits)


def live_benchmark(settings: LiveBenchmarkSettings, log: Callable[[str], None] = print) -> list[dict]:
    """One row per mode (module docstring), the network alone first."""
    torch.set_num_threads(settings.threads)
    reader = open_dataset(settings.dataset, settings.data_root, settings.split)
    n = len(reader) if settings.frames is None else min(int(settings.frames), len(reader))
    predictor = Predictor(settings.checkpoint, device="cpu", backend=settings.backend, threads=settings.threads,
                          data=reader.spec, batch_size=1)
    truth = _truth(reader, n, settings.rate)
    depths = [reader.load_depth(i) for i in range(n)]  # in memory: the pipeline is measured, not the disk
    names = [str(reader.names[i]) for i in range(n)]
    crop = predictor.prepare(depths[int(np.argmax(truth.in_view))], name=names[0])[0][None, None]
    ms = batch1_ms(predictor.run_crops, crop, warmup=3, iters=50)
    log(f"{n} frames of {settings.data_root} ({settings.dataset} {settings.split}), {int(truth.in_view.sum())} "
        f"with the {'hand' if reader.spec.kind == 'hand' else 'person'} wholly in view; {predictor.backend} at "
        f"batch 1, {settings.threads} thread(s)")
    rows = [{"mode": "network only", "fps": round(1000.0 / ms, 2), "forward_decode_ms": round(ms, 3)}]
    pair, people = truth.both is not None, reader.spec.kind != "hand"
    log(format_live(rows, pair=pair, people=people))

    def source() -> Iterator[tuple[str, np.ndarray, None]]:
        yield from ((name, depth, None) for name, depth in zip(names, depths, strict=True))

    for name, (track, smooth) in MODES.items():
        frames: list[TrackFrame] = []
        tracker = Tracker(predictor, track=track, smooth=smooth, rate=settings.rate,
                          max_hands=settings.max_hands or default_max_hands(predictor))
        stats = run_live(predictor, source(), tracker=tracker, log=lambda _: None, on_frame=frames.append)
        rows.append(_row(name, frames, stats, truth, predictor))
        log(format_live(rows[-1:], header=False, pair=pair, people=people))
    return rows


_COLUMNS = (("mode", "mode", "{}", 20), ("fps", "FPS", "{:.1f}", 7), ("mean_error_mm", "err mm", "{:.2f}", 7),
            ("fast_error_mm", "fast err", "{:.2f}", 8), ("jitter_mm", "jitter", "{:.2f}", 7),
            ("missed", "missed", "{}", 6), ("center_off", "ctr off", "{:.2%}", 7),
            ("reacquire_frames", "reacq", "{}", 5), ("detections", "detect", "{}", 6),
            ("latency_ms", "lat ms", "{:.1f}", 7), ("find_ms", "find", "{:.2f}", 6), ("crop_ms", "crop", "{:.2f}", 6),
            ("forward_decode_ms", "net", "{:.2f}", 6), ("output_ms", "out", "{:.2f}", 6))
_PAIR_COLUMNS = (("both_found", "both", "{:.1%}", 6), ("id_swaps", "swaps", "{}", 5),
                 ("left_error_mm", "left mm", "{:.2f}", 7), ("handedness", "side", "{:.1%}", 6))
_PEOPLE_COLUMNS = (("both_found", "both", "{:.1%}", 6), ("id_swaps", "swaps", "{}", 5),
                   ("second_error_mm", "2nd mm", "{:.2f}", 7))


def format_live(rows: Sequence[dict], header: bool = True, pair: bool | None = None,
                people: bool | None = None) -> str:
    """Fixed-width text table of :func:`live_benchmark` rows; ``pair``: with the two-hand (two-person)
    columns (default: when a row has them); ``people``: those of two people (default: likewise)."""
    pair = any("both_found" in r for r in rows) if pair is None else pair
    people = any("second_error_mm" in r for r in rows) if people is None else people
    columns = _COLUMNS + ((_PEOPLE_COLUMNS if people else _PAIR_COLUMNS) if pair else ())
    lines = [" ".join(f"{title:>{w}}" for _, title, _, w in columns)] if header else []
    for row in rows:
        lines.append(" ".join(f"{'-' if row.get(k) is None else fmt.format(row[k]):>{w}}" for k, _, fmt, w in columns))
    return "\n".join(lines)


def write_json(path: str | Path, rows: list[dict], settings: LiveBenchmarkSettings) -> None:
    """``{"rows": [...], "settings": ...}`` written atomically."""
    write_json_atomic(path, {"rows": rows, "command": "a2j benchmark live", "settings": dataclasses.asdict(settings),
                             "torch": torch.__version__})
