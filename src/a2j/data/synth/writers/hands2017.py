"""HANDS 2017 layout: ``training/images/image_D%08d.png`` (16-bit mm) with
``training/Training_Annotation.txt`` (``image_D00000001.png x1 y1 z1 … x21 y21 z21``, camera mm);
test frames in ``frame/images/``; V2V-style centres ``hands2017_center_<split>.mat`` in the root.
The real test labels are not public; for synthetic data a2j also writes them, in the training
format, to ``frame/Test_Annotation.txt`` (an extra file the real release does not have)."""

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

__all__ = ["write_hands2017"]

_FOLDERS = {"train": ("training", "Training_Annotation.txt"), "test": ("frame", "Test_Annotation.txt")}


def write_hands2017(out: Path, p: ScenePreset, seed: int, splits: dict[str, int],
                    run: Rendering) -> dict[str, int]:
    """Write HANDS 2017's native files for each split in ``splits`` (name -> frame count)."""
    for split, n in splits.items():
        folder, annotation = _FOLDERS[split]
        lines = []
        centres = np.zeros((n, 1, 3))
        for i, f in frames(p, seed, split, n, f"hands2017 {split}", run):
            name = f"image_D{i + 1:08d}.png"
            write_png(out / folder / "images" / name, depth_to_uint16(f.depth))
            note_frame(f, split, f"{folder}/images/{name}")
            lines.append(f"{name} {fmt_row(f.joints_xyz)}")
            centres[i, 0] = f.center
        write_text(out / folder / annotation, lines)
        save_mat(out / f"hands2017_center_{split}.mat", {"centre_pixel": centres})
    return dict(splits)
