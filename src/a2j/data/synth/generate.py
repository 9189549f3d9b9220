"""``write_dataset``: generate a synthetic dataset and write it in its native layout."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

from a2j.data.readers.base import EMPTY_FILE, EMPTY_FILE_ALL, HANDS_FILE, HANDS_FILE_ALL, PEOPLE_FILE, PEOPLE_FILE_ALL
from a2j.data.synth.scene import preset
from a2j.data.synth.writers import WRITERS
from a2j.data.synth.writers.common import Rendering, frame_notes, journal, write_bytes, write_text
from a2j.fileio import is_lock_file, lock_folder

__all__ = ["SynthSummary", "write_dataset", "default_workers", "check_synth_complete", "DATASET_NAMES", "MARKER"]

DATASET_NAMES: tuple[str, ...] = tuple(WRITERS)
# Written last into every output folder: what was generated, and the files, so a rerun can replace them.
MARKER = "a2j-synth.json"
JOURNAL = ".a2j-synth.written"  # the files a running a2j synth has written so far


@dataclass(frozen=True)
class SynthSummary:
    """What :func:`write_dataset` wrote: frames per split, the root folder and the time taken."""

    dataset: str
    root: Path
    frames: dict[str, int]
    seconds: float

    @property
    def total(self) -> int:
        return sum(self.frames.values())

    def line(self) -> str:
        parts = ", ".join(f"{k} {v}" for k, v in self.frames.items())
        rate = self.total / self.seconds if self.seconds > 0 else float("inf")
        return (f"wrote {self.total} synthetic {self.dataset} frames ({parts}) to {self.root} "
                f"in {self.seconds:.1f} s ({rate:.1f} frames/s)")


def default_workers() -> int:
    """Rendering processes by default: the CPU cores this process may use, at most 8."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        cores = os.cpu_count() or 1
    return max(1, min(8, cores))


def _splits(split: str, frames: int, test_frames: int | None) -> dict[str, int]:
    if split not in ("train", "test", "both"):
        raise ValueError(f"split must be train, test or both, got {split!r}")
    if frames < 1 or (test_frames is not None and test_frames < 1):
        raise ValueError(f"frame counts must be >= 1, got frames={frames}, test_frames={test_frames}")
    test = frames if test_frames is None else test_frames
    return {"train": {"train": frames}, "test": {"test": test}, "both": {"train": frames, "test": test}}[split]


def layout_kind(name: str, kind: str = "hand") -> str:
    """"hand" or "body": what ``a2j synth --dataset name`` renders (``kind`` for ``custom``)."""
    key = name.strip().lower().replace("_", "-")
    if key not in WRITERS:
        raise ValueError(f"a2j synth: unknown dataset {name!r}; known: {', '.join(WRITERS)}")
    preset_name = WRITERS[key][0]
    return kind if preset_name is None else preset(preset_name).kind


def write_dataset(name: str, out: str | Path, frames: int, seed: int = 0, split: str = "both", *,
                  test_frames: int | None = None, kind: str = "hand", progress: bool = True,
                  workers: int = 1, sequence_frames: int = 0, empty_fraction: float = 0.0,
                  second_fraction: float = 0.0) -> SynthSummary:
    """Generate ``frames`` synthetic frames per split and write them under ``out`` in the native
    layout of dataset ``name`` (``nyu icvl msra hands2017 itop-side itop-top k2hpd custom``).

    ``split``: "train", "test" or "both"; ``test_frames`` overrides the test split's count;
    ``kind`` ("hand" | "body") is only used by ``custom``. The same arguments give
    byte-identical files, and frame i of a split does not depend on how many are made.
    ``workers``: rendering processes (any number gives the same bytes); more than 1 starts "spawn"
    processes, which re-import the calling script: call it under ``if __name__ == "__main__":``
    there (``a2j synth`` and ``a2j demo`` use :func:`default_workers`).
    ``out`` must be new, empty, or an earlier output of this function (whose files are replaced);
    the folder also gets ``a2j-synth.json`` listing what was written. ``sequence_frames`` > 0: each
    split is rendered as continuous sequences of that many frames, in frame order (hands:
    :mod:`a2j.data.synth.motion`; bodies: :mod:`a2j.data.synth.body_motion`, without ITOP's invalid frames).
    ``empty_fraction`` in [0, 1): that share of
    the frames (each drawn on its own) shows no hand (person), only the scene and a confuser
    (:data:`a2j.data.synth.frames.EMPTY_SCENES`); their labels are those of the unseen model, and
    their names go into ``a2j_empty_<split>.txt`` in ``out`` (``a2j_empty.txt`` for MSRA), the file
    every reader reads to mark them (``Reader.present``). ``second_fraction`` in [0, 1]: that share
    of the frames (of the sequences, with ``sequence_frames``) shows a left hand beside the right one
    (:mod:`a2j.data.synth.second`; its labels go into ``a2j_hands_<split>.json``, ``Reader.other_hands``)
    or, in a body layout, a second person beside the first (:mod:`a2j.data.synth.people`;
    ``a2j_people_<split>.json``, ``Reader.other_people``)."""
    key = name.strip().lower().replace("_", "-")
    if key not in WRITERS:
        raise ValueError(f"a2j synth: unknown dataset {name!r}; known: {', '.join(WRITERS)}")
    preset_name, writer = WRITERS[key]
    if preset_name is None:
        if kind not in ("hand", "body"):
            raise ValueError(f"custom kind must be 'hand' or 'body', got {kind!r}")
        preset_name = f"custom-{kind}"
    splits = _splits(split, int(frames), test_frames)
    scene = preset(preset_name)
    if sequence_frames:
        if int(sequence_frames) < 2:
            raise ValueError(f"--sequence-frames must be >= 2, got {sequence_frames}")
        scene = replace(scene, sequence_frames=int(sequence_frames))
    if not 0.0 <= float(empty_fraction) < 1.0:
        raise ValueError(f"--empty-frames must be a fraction in [0, 1), got {empty_fraction}")
    if empty_fraction and sequence_frames:
        raise ValueError("--empty-frames renders independent frames; a --motion sequence already has frames "
                         "without the hand (it leaves the image and comes back)")
    flag = "--two-hands" if scene.kind == "hand" else "--two-people"
    if not 0.0 <= float(second_fraction) <= 1.0:
        raise ValueError(f"{flag} must be a fraction in [0, 1], got {second_fraction}")
    scene = replace(scene, empty_fraction=float(empty_fraction), second_fraction=float(second_fraction))
    root = Path(out)
    if root.exists() and not root.is_dir():
        raise ValueError(f"output {root} exists and is not a folder")
    with lock_folder(root, "synth"):
        _prepare(root)
        start = time.perf_counter()
        # A marker first, and a journal of every file as it is written: an interrupted run leaves a
        # folder that the next run cleans up, removing what it wrote and nothing a user put there.
        _write_marker(root, {"complete": False})
        run = Rendering(progress=progress, workers=int(workers))
        with journal(root, root / JOURNAL):
            with frame_notes() as notes:
                written = writer(root, scene, int(seed), splits, run)
            if empty_fraction:
                _write_empty_lists(root, notes.empty, written)
            if second_fraction:
                _write_other_lists(root, notes.others, written, scene.kind)
        _write_marker(root, {"complete": True, "dataset": key, "seed": int(seed), "frames": written,
                             "sequence_frames": int(sequence_frames) or None,
                             "empty_fraction": float(empty_fraction) or None,
                             "second_fraction": float(second_fraction) or None,
                             "kind": kind if preset_name.startswith("custom") else None,
                             "files": _journaled(root)})
        (root / JOURNAL).unlink(missing_ok=True)
    return SynthSummary(key, root, written, time.perf_counter() - start)


def _write_empty_lists(root: Path, empty: dict[str, list[str]], splits: dict[str, int]) -> None:
    """One file per split (even when no frame of it came out empty), naming its empty frames."""
    for split in splits:
        name = EMPTY_FILE_ALL if split == "all" else EMPTY_FILE.format(split=split)
        names = empty.get(split, [])
        write_text(root / name, [f"# {len(names)} frames without a hand or person, written by a2j synth "
                                 "--empty-frames: one reader frame name per line", *names])


def _write_other_lists(root: Path, others: dict[str, dict[str, list[dict]]], splits: dict[str, int],
                       kind: str) -> None:
    """One file per split: the other hands (the label files hold the right hand) or people of its frames."""
    for split in splits:
        frames = others.get(split, {})
        if kind == "hand":
            name = HANDS_FILE_ALL if split == "all" else HANDS_FILE.format(split=split)
            record = {"format": "a2j hands 1", "written_by": "a2j synth --two-hands",
                      "units": "joints_uvd and center as the label file's: u, v px and d in the depth unit",
                      "labelled_hand": "right", "frames": frames}
        else:
            name = PEOPLE_FILE_ALL if split == "all" else PEOPLE_FILE.format(split=split)
            record = {"format": "a2j people 1", "written_by": "a2j synth --two-people",
                      "units": "joints_uvd as the label file's (u, v px and d in the depth unit); box x0, y0, x1, "
                               "y1 px, end-exclusive", "frames": frames}
        write_text(root / name, [json.dumps(record, indent=None, separators=(",", ":"))])


def check_synth_complete(root: str | Path) -> None:
    """ValueError naming ``root`` when it is a synthetic set whose ``a2j synth`` was interrupted (its
    marker says ``complete: false``): its files are partial, so it is refused before it is read.
    A folder without the marker (a real dataset) passes."""
    marker = Path(root) / MARKER
    try:
        record = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    if isinstance(record, dict) and record.get("complete") is False:
        raise ValueError(f"{root}: an interrupted a2j synth ({MARKER} says complete: false), so some of its files "
                         "are missing; run the same a2j synth command again to finish it")


def _write_marker(root: Path, record: dict) -> None:
    write_bytes(root / MARKER, (json.dumps(record, indent=1) + "\n").encode())


def _listing(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*")
            if p.is_file() and p.name not in (MARKER, JOURNAL) and not is_lock_file(p.name)}


def _journaled(root: Path) -> list[str]:
    """The files the journal lists (a line cut short by a kill is no file name: it names nothing there)."""
    try:
        lines = (root / JOURNAL).read_text(encoding="utf-8").splitlines()
    except OSError:
        return []
    return sorted({ln for ln in lines if ln and (root / ln).is_file()})


def _prepare(root: Path) -> None:
    """Make ``root`` ready: a new or empty folder, or one written by ``write_dataset`` before — then its
    earlier files are removed, so that no stale frame of a larger run survives. Any other non-empty
    folder is refused (it may be a real dataset)."""
    root.mkdir(parents=True, exist_ok=True)
    marker = root / MARKER
    if not marker.is_file():
        if any(not is_lock_file(p.name) for p in root.iterdir()):
            raise ValueError(f"output {root} is not empty and was not written by a2j synth (no {MARKER}); "
                             "choose a new or empty folder")
        return
    try:
        record = json.loads(marker.read_text(encoding="utf-8"))
        # complete: the files it wrote; interrupted: the files its journal lists (an older a2j's marker:
        # everything but what was there before it began)
        if record["complete"]:
            old = record["files"]
        elif (root / JOURNAL).is_file() or "preexisting" not in record:
            old = _journaled(root)
        else:
            old = sorted(_listing(root) - set(record["preexisting"]))
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{marker}: unreadable ({err}); delete the folder to regenerate") from None
    top = root.resolve()
    folders: set[Path] = set()
    for rel in old:
        path = (root / rel).resolve()
        if path.is_file() and top in path.parents:
            path.unlink()
            folders.update(p for p in path.parents if top in p.parents)
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):  # deepest first
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # e.g. a gesture folder of MSRA that the new run does not fill
    (root / JOURNAL).unlink(missing_ok=True)
