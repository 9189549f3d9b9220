"""Helpers shared by the layout writers: deterministic, atomic label files and PNGs."""

from __future__ import annotations

import multiprocessing
from collections import deque
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import TextIO

import numpy as np
from tqdm import tqdm

from a2j import fileio
from a2j.data.synth.frames import SynthFrame, synth_frame
from a2j.data.synth.scene import ScenePreset

__all__ = ["Rendering", "frames", "journal", "write_bytes", "write_text", "save_mat", "write_png", "depth_to_uint16",
           "fmt_row", "FrameNotes", "frame_notes", "note_frame"]


@dataclass(frozen=True)
class Rendering:
    """How a writer renders: ``progress`` bar on or off; ``workers`` processes rendering frames
    (1 = in this process). Each frame has its own generator (``frame_rng``), so the files are
    byte-identical for any number of workers."""

    progress: bool = True
    workers: int = 1


def _render(job: tuple) -> SynthFrame:
    p, seed, split, index, hints = job
    return synth_frame(p, seed, split, index, **hints)


def frames(p: ScenePreset, seed: int, split: str, n: int, desc: str, run: Rendering = Rendering(),
           hints: list[dict] | None = None) -> Iterator[tuple[int, SynthFrame]]:
    """Yield ``(index, frame)`` for frames 0..n-1 of ``split`` in order, with a tqdm progress bar.

    With ``run.workers > 1`` the frames are rendered in that many processes while this one writes
    them. "spawn" processes, because the caller may hold threads (torch, OpenMP) that a fork would
    copy mid-operation; and a bounded window of frames in flight (a frame is ~3 MB), so fast workers
    never pile up frames that the writer has not stored yet. A worker that dies raises
    ``BrokenProcessPool`` here instead of being restarted for ever."""
    jobs = ((p, seed, split, i, hints[i] if hints else {}) for i in range(n))
    with tqdm(total=n, desc=desc, unit="frame", disable=not run.progress, leave=False) as bar:
        if run.workers <= 1 or n < 2 * run.workers:
            for i, job in enumerate(jobs):
                yield i, _render(job)
                bar.update(1)
            return
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(run.workers, mp_context=context) as pool:
            pending = deque(pool.submit(_render, job) for job in islice(jobs, 4 * run.workers))
            i = 0
            while pending:
                frame = pending.popleft().result()
                pending.extend(pool.submit(_render, job) for job in islice(jobs, 1))
                yield i, frame
                i += 1
                bar.update(1)


# The journal of the running write_dataset: (its root, the open journal file), or None.
_JOURNAL: list[tuple[Path, TextIO] | None] = [None]


@contextmanager
def journal(root: Path, path: Path) -> Iterator[None]:
    """While the block runs, every file the layout writers write is listed in ``path`` (relative to
    ``root``, one per line) as soon as it is whole: what an interrupted run wrote, and nothing else."""
    with open(path, "a", encoding="utf-8") as f:
        _JOURNAL[0] = (Path(root), f)
        try:
            yield
        finally:
            _JOURNAL[0] = None


@dataclass
class FrameNotes:
    """What the layout writers note of the frames they write, by split ("all" for a layout without
    splits), under the readers' frame names: ``empty`` the frames without a hand (person), ``others``
    the other hands (``a2j synth --two-hands``) or people (``--two-people``) of a frame as JSON-ready
    records."""

    empty: dict[str, list[str]]
    others: dict[str, dict[str, list[dict]]]


_NOTES: list[FrameNotes | None] = [None]


@contextmanager
def frame_notes() -> Iterator[FrameNotes]:
    """While the block runs, the layout writers note every frame they write (:func:`note_frame`) in
    the :class:`FrameNotes` this yields."""
    notes = FrameNotes({}, {})
    _NOTES[0] = notes
    try:
        yield notes
    finally:
        _NOTES[0] = None


def note_frame(frame: SynthFrame, split: str, name: str) -> None:
    """Note ``name`` (the frame's name as the layout's reader gives it) when ``frame`` is empty or
    shows another hand or person."""
    notes = _NOTES[0]
    if notes is None:
        return
    if not frame.present:
        notes.empty.setdefault(split, []).append(name)
    if frame.second is not None and frame.valid:  # an invalid frame is no reader's frame (ITOP)
        other = frame.second
        record: dict = {"joints_uvd": np.round(other.joints_uvd, 4).tolist(),
                        "visible": other.visible.astype(bool).tolist()}
        if other.box is not None:
            record["box"] = [round(float(x), 4) for x in other.box]
        else:
            record.update(handedness=other.handedness, center=[round(float(x), 4) for x in other.center])
        notes.others.setdefault(split, {})[name] = [record]


def _note(path: Path) -> None:
    entry = _JOURNAL[0]
    if entry is not None:
        root, f = entry
        f.write(Path(path).relative_to(root).as_posix() + "\n")
        f.flush()


def write_bytes(path: Path, data: bytes) -> None:
    fileio.write_bytes(path, data)
    _note(path)


def write_png(path: Path, image: np.ndarray) -> None:
    fileio.write_png(path, image)
    _note(path)


def write_text(path: Path, lines: list[str]) -> None:
    write_bytes(path, "".join(line + "\n" for line in lines).encode("ascii"))


def save_mat(path: Path, variables: dict[str, np.ndarray]) -> None:
    fileio.write_mat(path, variables, platform="a2j synth")
    _note(path)


def depth_to_uint16(depth: np.ndarray) -> np.ndarray:
    """(H, W) float depth in mm -> uint16 mm, rounded (0 stays 0)."""
    return np.clip(np.round(depth), 0, 65535).astype(np.uint16)


def fmt_row(values: np.ndarray, precision: int = 4) -> str:
    """Numbers separated by single spaces, fixed ``precision`` decimals."""
    return " ".join(f"{v:.{precision}f}" for v in np.asarray(values, dtype=np.float64).ravel())
