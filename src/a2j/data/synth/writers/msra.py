"""MSRA hand gesture layout: ``P0 … P8/<gesture>/joint.txt`` (first line the frame count, then one
line of 21 × (x, y, -z) mm per frame: the z values are stored negated) and ``%06d_depth.bin``
(six int32 — width, height, left, top, right, bottom — then the box's float32 depth, row-major;
right and bottom exclusive). Depth outside the segmented hand is 0, as in the release."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.data.synth.scene import ScenePreset
from a2j.data.synth.writers.common import Rendering, fmt_row, frames, note_frame, write_bytes, write_text

__all__ = ["write_msra", "GESTURES", "msra_folders", "msra_hints", "msra_bin"]

SUBJECTS = tuple(f"P{i}" for i in range(9))
GESTURES = ("1", "2", "3", "4", "5", "6", "7", "8", "9", "I", "IP", "L", "MP", "RP", "T", "TIP", "Y")
# Open fingers (thumb, index, middle, ring, pinky) of each gesture, as a pose prior (a2j's reading
# of the gesture names; the release documents none).
_OPEN = {
    "1": "01000", "2": "01100", "3": "01110", "4": "01111", "5": "11111", "6": "10001", "7": "11100",
    "8": "11000", "9": "01000", "I": "00001", "IP": "01001", "L": "11000", "MP": "00101", "RP": "00011",
    "T": "10000", "TIP": "00111", "Y": "10001",
}


def msra_folders(n: int) -> list[tuple[str, str, int]]:
    """``(subject, gesture, index in folder)`` of each of ``n`` frames: subjects first, so that
    every subject (a leave-one-out fold) gets frames even for small ``n``."""
    out = []
    for i in range(n):
        cell, k = i % (len(SUBJECTS) * len(GESTURES)), i // (len(SUBJECTS) * len(GESTURES))
        out.append((SUBJECTS[cell % len(SUBJECTS)], GESTURES[cell // len(SUBJECTS)], k))
    return out


def msra_hints(folders: list[tuple[str, str, int]]) -> list[dict]:
    """Per-frame pose hints (``extended`` fingers) from each frame's gesture folder."""
    return [{"extended": tuple(c == "1" for c in _OPEN[g])} for _, g, _ in folders]


def msra_bin(depth: np.ndarray) -> bytes:
    """Encode (H, W) float32 depth as MSRA's box file: the box spans the non-zero pixels."""
    h, w = depth.shape
    rows, cols = np.nonzero(depth > 0)
    if len(rows):
        left, top, right, bottom = int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1
    else:
        left, top, right, bottom = 0, 0, 1, 1
    header = np.array([w, h, left, top, right, bottom], dtype="<i4")
    return header.tobytes() + np.ascontiguousarray(depth[top:bottom, left:right], dtype="<f4").tobytes()


def write_msra(out: Path, p: ScenePreset, seed: int, splits: dict[str, int],
               run: Rendering) -> dict[str, int]:
    """Write MSRA's folders. MSRA has no train/test split (leave one subject out): the frame
    counts of ``splits`` are added up and generated as one set (split code "train")."""
    n = sum(splits.values())
    folders = msra_folders(n)
    hints = msra_hints(folders)
    labels: dict[tuple[str, str], list[str]] = {}
    for subject in SUBJECTS:  # every fold's subject exists, even with fewer than 9 frames
        (out / subject).mkdir(parents=True, exist_ok=True)
    for i, f in frames(p, seed, "train", n, "msra", run, hints=hints):
        subject, gesture, k = folders[i]
        write_bytes(out / subject / gesture / f"{k:06d}_depth.bin", msra_bin(f.depth))
        note_frame(f, "all", f"{subject}/{gesture}/{k:06d}_depth.bin")
        stored = f.joints_xyz * np.array([1.0, 1.0, -1.0])
        labels.setdefault((subject, gesture), []).append(fmt_row(stored))
    for (subject, gesture), rows in labels.items():
        write_text(out / subject / gesture / "joint.txt", [str(len(rows)), *rows])
    return {"all": n}
