"""Result files of ``a2j predict`` / ``a2j live``: one JSON per frame, a table for all frames
(CSV or NPZ) and the overlay PNG. Every file is written atomically (temp file + rename)."""

from __future__ import annotations

import csv
import io
import os
import re
import shutil
from collections import deque
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from a2j.codec import A2JCodec
from a2j.data.specs import DatasetSpec
from a2j.fileio import pid_alive, write_bytes, write_json, write_npz, write_png
from a2j.inference.draw import OVERLAY_PNG_COMPRESSION, OVERLAY_PNG_FILTERED, colorize_depth, draw_overlay
from a2j.inference.prediction import Prediction

__all__ = ["TABLES", "earlier_results", "write_table", "overlay_image", "write_overlay",
           "resolve_joint", "safe_name", "result_names", "check_finite", "check_plausible", "write_frame",
           "FrameWriter"]


def safe_name(name: str) -> str:
    """A frame name usable as a file name (path separators and odd characters become '_')."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "frame"


def _qualified(ref) -> str:
    """The frame's name with its file's extension: ``a`` of ``a.npy`` -> ``a.npy``, ``a_000003`` -> ``a.npy_000003``."""
    path, name = Path(ref.path), ref.name
    return path.name + name[len(path.stem):] if name.startswith(path.stem) else f"{path.name}_{name}"


def _clashing(names: Sequence[str]) -> list[int]:
    """Indices of names that another entry shares (case-insensitively: macOS/Windows file systems)."""
    counts: dict[str, int] = {}
    for n in names:
        counts[n.lower()] = counts.get(n.lower(), 0) + 1
    return [i for i, n in enumerate(names) if counts[n.lower()] > 1]


def result_names(refs: Sequence) -> list[str]:
    """One distinct result name per frame (file names ``<name>.json`` / ``<name>.png``, CSV ``name``).

    A frame keeps its plain name (the file stem, or ``<stem>_<index>`` in a multi-frame file) unless
    another input has the same one; the frames that clash then keep their file's extension
    (``a.npy``, ``a.png``), then also their folder's name (``x_a.png``, ``y_a.png``), and a last clash
    gets ``-1``, ``-2``... in input order. Computed over the whole input list, so a name depends only
    on the inputs, never on which frames failed. ``refs``: :class:`a2j.data.frames.FrameRef`.
    """
    names = [safe_name(r.name) for r in refs]
    for level in (_qualified, lambda r: f"{Path(r.path).parent.name}_{_qualified(r)}"):
        clashes = _clashing(names)
        for i in clashes:
            names[i] = safe_name(level(refs[i]))
    clashes = _clashing(names)
    while clashes:
        seen: dict[str, int] = {}
        for i in clashes:
            key = names[i].lower()
            seen[key] = seen.get(key, 0) + 1
            names[i] = f"{names[i]}-{seen[key]}"
        clashes = _clashing(names)
    return names


def check_finite(result: Prediction, where: str) -> None:
    """Refuse a prediction with a NaN/inf joint (``where`` names the frame): never written to a file."""
    arrays = [result.joints_uvd] + ([] if result.joints_xyz is None else [result.joints_xyz])
    if not all(np.isfinite(a).all() for a in arrays):
        raise ValueError(f"{where}: the prediction is not finite (NaN/inf joints); the frame or the model "
                         "gives no usable pose")


def check_plausible(result: Prediction, where: str, strict: bool) -> str | None:
    """The warning for an implausible pose (``where`` names the frame), None for a plausible one;
    under ``strict`` it is a ValueError instead (``--strict``)."""
    if result.plausible:
        return None
    message = f"{where}: implausible pose: {result.implausible} (damaged weights, or a model for other data?)"
    if strict:
        raise ValueError(message + "; refused under --strict")
    return message


def write_overlay(path: Path, image: np.ndarray) -> Path:
    """An overlay picture as PNG, atomically, as fast as it encodes (``OVERLAY_PNG_*``)."""
    return write_png(path, image, compression=OVERLAY_PNG_COMPRESSION, filtered=OVERLAY_PNG_FILTERED)


def write_frame(out: Path, stem: str, record: dict, image: np.ndarray | None) -> None:
    """``out/stem.json`` and (``image`` given) ``out/stem.png``: both or neither."""
    target = write_json(out / f"{stem}.json", record, key_per_line=True)
    if image is None:
        return
    try:
        write_overlay(out / f"{stem}.png", image)
    except BaseException:
        target.unlink(missing_ok=True)
        raise


class FrameWriter:
    """Each frame's JSON and overlay PNG, drawn and written on one thread beside the caller's, so that
    drawing and PNG encoding (OpenCV, outside the GIL) overlap the next frames' network. At most
    ``pending`` frames wait; the first error of a write is raised by the next :meth:`submit` or by
    :meth:`close` (a full disk stops the run as it would without the thread)."""

    def __init__(self, out: Path, spec: DatasetSpec, joint: int, *, overlay: bool = True, pending: int = 8) -> None:
        self.out, self.spec, self.joint, self.overlay, self.pending = out, spec, joint, overlay, pending
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="a2j-writer")
        self._futures: deque[Future] = deque()

    def _write(self, stem: str, record: dict, depth: np.ndarray, result: Prediction) -> None:
        image = overlay_image(depth, result, self.spec, self.joint) if self.overlay else None
        write_frame(self.out, stem, record, image)

    def submit(self, stem: str, record: dict, depth: np.ndarray, result: Prediction) -> None:
        """Write ``out/stem.json`` (``record``) and, with overlays, ``out/stem.png`` of ``depth`` (H, W)."""
        while len(self._futures) >= self.pending:
            self._futures.popleft().result()
        self._futures.append(self._pool.submit(self._write, stem, record, depth, result))

    def close(self) -> None:
        """Wait for every frame submitted; raises the first write's error."""
        try:
            while self._futures:
                self._futures.popleft().result()
        finally:
            self.abandon()

    def abandon(self) -> None:
        """Drop what has not started (the run failed or was interrupted) and stop the thread."""
        for future in self._futures:
            future.cancel()
        self._futures.clear()
        self._pool.shutdown(wait=True)

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(self, kind, error, trace) -> None:
        if kind is None:
            self.close()
        else:
            self.abandon()


def write_table(path: str | Path, results: Sequence[Prediction], joint_names: Sequence[str]) -> Path:
    """All frames' joints in one file: ``.csv`` (one row per frame) or ``.npz`` (arrays).

    CSV columns: name, then per joint ``<joint>_u, _v, _d`` (image px, depth unit) and, when
    known, ``<joint>_x, _y, _z`` (camera coordinates), then ``plausible`` (1 or 0). NPZ keys: names
    (N,), joints_uvd (N, K, 3|2), joints_xyz (N, K, 3) when known, crops (N, 6) ``[x0, y0, x1, y1,
    center_depth, depth_scale]``, plausible (N,) bool.
    """
    path = Path(path)
    uvd = np.stack([r.joints_uvd for r in results])
    has_xyz = all(r.joints_xyz is not None for r in results)
    for r in results:  # a table with "nan" cells is never written
        check_finite(r, f"{path}: frame {r.name}")
    if path.suffix.lower() == ".npz":
        arrays = {"names": np.array([r.name for r in results]), "joints_uvd": uvd,
                  "crops": np.stack([r.crop.to_array() for r in results]), "joint_names": np.array(joint_names),
                  "plausible": np.array([r.plausible for r in results])}
        if has_xyz:
            arrays["joints_xyz"] = np.stack([r.joints_xyz for r in results])
        return write_npz(path, arrays)
    if path.suffix.lower() != ".csv":
        raise ValueError(f"{path}: the results table must be .csv or .npz")
    coords = "uvd"[: uvd.shape[-1]]
    header = ["name"] + [f"{j}_{c}" for j in joint_names for c in coords]
    if has_xyz:
        header += [f"{j}_{c}" for j in joint_names for c in "xyz"]
    header.append("plausible")
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(header)
    for r in results:
        row = [r.name] + [f"{v:.4f}" for v in r.joints_uvd.reshape(-1)]
        if has_xyz:
            row += [f"{v:.4f}" for v in r.joints_xyz.reshape(-1)]
        writer.writerow(row + [int(r.plausible)])
    return write_bytes(path, text.getvalue().encode())


TABLES = ("predictions.csv", "predictions.npz")


def earlier_results(out: str | Path) -> list[Path]:
    """The files an earlier ``a2j predict`` wrote into ``out``: its tables and the ``<name>.json`` /
    ``<name>.png`` of every frame they list (nothing else of the folder)."""
    out = Path(out)
    found: list[Path] = []
    for table in (out / t for t in TABLES if (out / t).is_file()):
        try:
            if table.suffix == ".npz":
                with np.load(table, allow_pickle=False) as z:
                    names = [str(n) for n in z["names"]]
            else:
                with open(table, newline="", encoding="utf-8") as f:
                    names = [row[0] for i, row in enumerate(csv.reader(f)) if i and row]
        except (OSError, ValueError, KeyError, UnicodeDecodeError) as err:
            raise ValueError(f"{table}: unreadable earlier results table ({err}); remove it by hand") from None
        found.append(table)
        found += [p for n in names for p in (out / f"{safe_name(n)}.json", out / f"{safe_name(n)}.png")
                  if p.is_file()]
    return found


_STAGE = ".a2j-predict."  # + PID + ".tmp": a run's results before they are published


@contextmanager
def staging(out: Path) -> Iterator[Path]:
    """A hidden folder inside ``out`` that a run writes its results into (removed afterwards, published
    or not); the folders of runs whose process is gone (``kill -9``) are removed first."""
    for old in out.glob(f"{_STAGE}*.tmp"):
        pid = old.name[len(_STAGE):-len(".tmp")]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
    stage = out / f"{_STAGE}{os.getpid()}.tmp"
    stage.mkdir()
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def publish(stage: Path, out: Path, table: str, earlier: Sequence[Path]) -> None:
    """Move a finished run from ``stage`` into ``out``, replacing the ``earlier`` run's files: the new
    table first (one rename), so that the folder's table always names what it holds; then the earlier
    frames that the new run does not replace go, and the new frames come in (each one rename)."""
    os.replace(stage / table, out / table)
    for path in earlier:
        if path.name != table and not (stage / path.name).exists():
            path.unlink(missing_ok=True)
    for path in sorted(stage.iterdir()):
        os.replace(path, out / path.name)


def resolve_joint(joint: str | int | None, joint_names: Sequence[str]) -> int:
    """``--anchor-joint``: a joint index or (case-insensitive) name -> index; None -> 0."""
    if joint is None:
        return 0
    text = str(joint).strip()
    if text.lstrip("-").isdigit():
        index = int(text)
        if not 0 <= index < len(joint_names):
            raise ValueError(f"--anchor-joint {index} out of range: the model has {len(joint_names)} joints")
        return index
    lowered = [n.lower() for n in joint_names]
    if text.lower() not in lowered:
        raise ValueError(f"--anchor-joint {text!r} is not a joint name; known: {', '.join(joint_names)}")
    return lowered.index(text.lower())


def overlay_image(depth: np.ndarray, result: Prediction, spec: DatasetSpec, joint: int) -> np.ndarray:
    """BGR overlay of ``depth`` (H, W): the whole frame (skeleton, crop box) and, to its right, the
    crop enlarged as the paper's Fig. 1 shows anchors: the anchor grid in grey, the informative
    anchors of ``joint`` as red dots sized and shaded by weight, the joint a yellow square, the
    rest of the skeleton faint. The frame's other hands (``result.extra["hands"]`` after the first) are
    drawn in the whole frame too."""
    uv, w = result.anchors_of(joint)
    depth_range = None
    if spec.kind == "hand" and spec.cube_depth:
        # colour range from the pixels inside the crop cube, so the hand spans the whole colour map
        in_cube = depth[(depth > 0) & (np.abs(depth - result.crop.center_depth) < spec.cube_depth)]
        if in_cube.size:
            near, far = np.percentile(in_cube, [1, 99])
            # a margin behind the farthest hand pixel keeps it brighter than the background
            depth_range = (float(near), float(far + max(10.0, 0.3 * (far - near))))
    crop = result.crop
    box = (crop.x0, crop.y0, crop.x1, crop.y1)
    # the frame's other hands (--max-hands): every record after the first, which is this pose
    others = [np.asarray(h["joints_uvd"], np.float64) for h in result.extra.get("hands", [])[1:]]
    colored = colorize_depth(depth, depth_range)  # once for both panels
    full = draw_overlay(depth, result.joints_uvd, spec.skeleton, crop_box=box, depth_range=depth_range,
                        label=result.name, more_hands=others, colored=colored)
    grid = A2JCodec(crop.size).anchors_in_image(crop.to_array())[0]                  # (A, 2) image px
    largest = f", max {w.max():.2f}" if len(w) else ""
    legend = [f"{spec.joint_names[joint]}: {len(w)} informative anchors (w > {result.threshold:g}{largest})",
              "yellow: joint  red: informative (size ~ w)  grey: anchors"]
    zoom = draw_overlay(depth, result.joints_uvd, spec.skeleton, anchors_uv=uv, anchor_weights=w, highlight=joint,
                        grid_uv=grid, faint_skeleton=True, depth_range=depth_range, region=box,
                        out_size=full.shape[0], label=legend, colored=colored)
    zoom = zoom[: full.shape[0]]
    if zoom.shape[0] < full.shape[0]:
        zoom = np.vstack([zoom, np.zeros((full.shape[0] - zoom.shape[0], zoom.shape[1], 3), np.uint8)])
    pad = np.zeros((full.shape[0], max(0, full.shape[0] - zoom.shape[1]), 3), np.uint8)
    return np.hstack([full, zoom, pad])
