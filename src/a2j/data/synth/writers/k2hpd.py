"""K2HPD layout (a2j's reading; the release is documented only in part, see docs/datasets.md):
8-bit depth PNGs with three identical channels in ``depth_data/depth_images/``, named with 12
characters (``%08d.png``; train frames from 00000001, test frames from 01000001, one folder for
both); ``depth_data/<split>_annos.txt`` with one line per image, ``<name> u1 v1 … u19 v19``
(pixels); and the A2J authors' converted labels in the root: ``k2hpd_keypoints_<split>.mat``
(``keypointsTrain`` int16 / ``keypointsTest`` uint8, N × 19 × 2) and ``k2hpd_bndbox_<split>.mat``
(``bndbox`` uint16: the joints' extent ± 15 px with negative corners set to 0, as the authors'
training boxes are; ``FRbndbox_test`` float64: the person's pixels), in their files' dtypes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.data.synth.scene import ScenePreset
from a2j.data.synth.writers.common import Rendering, fmt_row, frames, note_frame, save_mat, write_png, write_text

__all__ = ["write_k2hpd", "k2hpd_name"]

_MAT = {"train": ("keypointsTrain", np.int16, "bndbox", np.uint16),
        "test": ("keypointsTest", np.uint8, "FRbndbox_test", np.float64)}
_FIRST = {"train": 1, "test": 1_000_001}
_TRAIN_BOX_MARGIN = 15.0


def k2hpd_name(split: str, i: int) -> str:
    """The 12-character file name of frame ``i`` of ``split``."""
    return f"{_FIRST[split] + i:08d}.png"


def write_k2hpd(out: Path, p: ScenePreset, seed: int, splits: dict[str, int],
                run: Rendering) -> dict[str, int]:
    """Write K2HPD-style files for each split in ``splits`` (name -> frame count). Labels are whole
    pixels, clipped to the image, as in the authors' integer label files."""
    w, h = p.image_size
    for split, n in splits.items():
        key_k, dtype_k, key_b, dtype_b = _MAT[split]
        keypoints = np.zeros((n, 19, 2))
        boxes = np.zeros((n, 4))
        lines = []
        for i, f in frames(p, seed, split, n, f"k2hpd {split}", run):
            name = k2hpd_name(split, i)
            img = f.depth.astype(np.uint8)
            write_png(out / "depth_data" / "depth_images" / name, np.repeat(img[:, :, None], 3, axis=2))
            note_frame(f, split, name)
            keypoints[i] = np.clip(np.round(f.joints_uvd[:, :2]), 0, [w - 1, h - 1])
            if split == "train":
                lo = np.maximum(keypoints[i].min(axis=0) - _TRAIN_BOX_MARGIN, 0.0)
                boxes[i] = [*lo, *(keypoints[i].max(axis=0) + _TRAIN_BOX_MARGIN)]
            else:
                boxes[i] = f.box
            lines.append(f"{name} {fmt_row(keypoints[i], 0)}")
        write_text(out / "depth_data" / f"{split}_annos.txt", lines)
        save_mat(out / f"k2hpd_keypoints_{split}.mat", {key_k: keypoints.astype(dtype_k)})
        save_mat(out / f"k2hpd_bndbox_{split}.mat", {key_b: boxes.astype(dtype_b)})
    return dict(splits)
