"""NYU Hand Pose layout: ``<split>/depth_1_%07d.png`` (depth mm = G << 8 | B), ``<split>/joint_data.mat``
with all 36 joints for three Kinects, and V2V-style ``nyu_center_<split>.mat`` in the root."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.camera import xyz_to_uvd
from a2j.data.specs import get_spec
from a2j.data.synth.joints import joint_set
from a2j.data.synth.scene import ScenePreset
from a2j.data.synth.writers.common import Rendering, depth_to_uint16, frames, note_frame, save_mat, write_png

__all__ = ["write_nyu", "nyu_png"]

_KINECTS = 3


def nyu_png(depth_mm: np.ndarray) -> np.ndarray:
    """(H, W) depth mm -> (H, W, 3) uint8 in OpenCV's BGR order: blue = low byte, green = high byte."""
    d = depth_to_uint16(depth_mm)
    img = np.zeros((*d.shape, 3), dtype=np.uint8)
    img[..., 0] = d & 0xFF
    img[..., 1] = d >> 8
    return img


def write_nyu(out: Path, p: ScenePreset, seed: int, splits: dict[str, int],
              run: Rendering) -> dict[str, int]:
    """Write NYU's native files for each split in ``splits`` (name -> frame count).

    Only Kinect 1 depth frames are written; Kinects 2 and 3 of ``joint_data.mat`` repeat
    Kinect 1's labels (the standard protocol, and a2j's reader, use Kinect 1 only)."""
    all36 = joint_set("nyu36")
    for split, n in splits.items():
        uvd = np.zeros((n, 36, 3))
        xyz = np.zeros((n, 36, 3))
        centres = np.zeros((n, 1, 3))
        for i, f in frames(p, seed, split, n, f"nyu {split}", run):
            write_png(out / split / f"depth_1_{i + 1:07d}.png", nyu_png(f.depth))
            note_frame(f, split, f"{split}/depth_1_{i + 1:07d}.png")
            xyz[i] = all36.apply(f.points_xyz)
            uvd[i] = xyz_to_uvd(xyz[i], p.intrinsics)
            centres[i, 0] = f.center
        names = np.empty((1, 36), dtype=object)
        names[0, :] = list(get_spec("nyu").all_joint_names)
        save_mat(out / split / "joint_data.mat", {
            "joint_uvd": np.repeat(uvd[None], _KINECTS, axis=0),
            "joint_xyz": np.repeat(xyz[None], _KINECTS, axis=0),
            "joint_names": names,
        })
        save_mat(out / f"nyu_center_{split}.mat", {"centre_pixel": centres})
    return dict(splits)
