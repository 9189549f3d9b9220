"""ICVL layout: ``Training/Depth/<seq>/image_%04d.png`` + ``Training/labels.txt``;
``Testing/Depth/test_seq_{1,2}/image_%04d.png`` + ``Testing/test_seq_{1,2}.txt`` (16-bit PNG, mm;
label lines ``<path relative to Depth/> u1 v1 d1 … u16 v16 d16``), and ``icvl_center_<split>.mat``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.data.synth.scene import ScenePreset
from a2j.data.synth.writers.common import (
    Rendering,
    depth_to_uint16,
    fmt_row,
    frames,
    note_frame,
    save_mat,
    write_png,
    write_text,
)

__all__ = ["write_icvl", "icvl_paths"]

_FRAMES_PER_SEQ = 500
_TEST_SEQS = ("test_seq_1", "test_seq_2")


def icvl_paths(split: str, n: int) -> list[tuple[str, str]]:
    """``(sequence, relative png path)`` of each of ``n`` frames: training sequences of
    500 frames named like ICVL's time stamps; the test frames split over its two sequences."""
    if split == "train":
        seqs = [str(201403121135 + i // _FRAMES_PER_SEQ) for i in range(n)]
        idx = [i % _FRAMES_PER_SEQ for i in range(n)]
    else:
        half = (n + 1) // 2
        seqs = [_TEST_SEQS[0] if i < half else _TEST_SEQS[1] for i in range(n)]
        idx = [i if i < half else i - half for i in range(n)]
    return [(s, f"{s}/image_{k:04d}.png") for s, k in zip(seqs, idx, strict=True)]


def write_icvl(out: Path, p: ScenePreset, seed: int, splits: dict[str, int],
               run: Rendering) -> dict[str, int]:
    """Write ICVL's native files for each split in ``splits`` (name -> frame count)."""
    for split, n in splits.items():
        top = out / ("Training" if split == "train" else "Testing")
        paths = icvl_paths(split, n)
        lines: dict[str, list[str]] = {}
        centres = np.zeros((n, 1, 3))
        for i, f in frames(p, seed, split, n, f"icvl {split}", run):
            seq, rel = paths[i]
            write_png(top / "Depth" / rel, depth_to_uint16(f.depth))
            note_frame(f, split, rel)
            key = "labels" if split == "train" else seq
            lines.setdefault(key, []).append(f"{rel} {fmt_row(f.joints_uvd)}")
            centres[i, 0] = f.center
        if split == "train":
            write_text(top / "labels.txt", lines.get("labels", []))
        else:
            for seq in _TEST_SEQS:
                write_text(top / f"{seq}.txt", lines.get(seq, []))
        save_mat(out / f"icvl_center_{split}.mat", {"centre_pixel": centres})
    return dict(splits)
