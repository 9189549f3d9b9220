"""ITOP layout: ``ITOP_<view>_<split>_depth_map.h5`` (``data`` N × 240 × 320 float16 metres, ``id``)
and ``ITOP_<view>_<split>_labels.h5`` (``id``, ``is_valid``, ``visible_joints``,
``image_coordinates``, ``real_world_coordinates`` in metres, ``segmentation`` with -1 for the
background and the body-part index elsewhere). For each split also the A2J authors'
``itop_<view>_bndbox_<split>.mat`` (``FRbndbox_test`` / ``bndbox``, one box per *valid* frame)."""

from __future__ import annotations

import io
from pathlib import Path

import h5py
import numpy as np

from a2j.data.synth.people import LABEL_SECOND
from a2j.data.synth.scene import ScenePreset
from a2j.data.synth.writers.common import Rendering, frames, note_frame, save_mat, write_bytes

__all__ = ["write_itop", "itop_ids"]

_FRAMES_PER_PERSON = 500


def itop_ids(n: int) -> np.ndarray:
    """(n,) byte strings ``b"PP_FFFFF"``: person and frame number, as ITOP's ids."""
    return np.array([f"{(i // _FRAMES_PER_PERSON) % 100:02d}_{i % 100000:05d}".encode() for i in range(n)],
                    dtype="S8")


def _h5_bytes(datasets: dict[str, np.ndarray]) -> bytes:
    """An HDF5 file image with the given datasets (no time stamps: byte-identical for a seed)."""
    buf = io.BytesIO()
    with h5py.File(buf, "w", track_order=False) as f:
        for key, value in datasets.items():
            big = value.ndim == 3 and value.shape[1] > 16
            f.create_dataset(key, data=value, track_times=False,
                             chunks=(1, *value.shape[1:]) if big else None,
                             compression="gzip" if big else None, compression_opts=1 if big else None)
    return buf.getvalue()


def write_itop(out: Path, p: ScenePreset, seed: int, splits: dict[str, int],
               run: Rendering) -> dict[str, int]:
    """Write ITOP's two HDF5 files (and the test boxes) for each split in ``splits``."""
    w, h = p.image_size
    for split, n in splits.items():
        depth = np.zeros((n, h, w), dtype=np.float16)
        seg = np.zeros((n, h, w), dtype=np.int8)
        valid = np.zeros(n, dtype=np.int32)
        visible = np.zeros((n, 15), dtype=np.int32)
        image = np.zeros((n, 15, 2), dtype=np.int32)
        world = np.zeros((n, 15, 3), dtype=np.float16)
        boxes = []
        ids = itop_ids(n)
        for i, f in frames(p, seed, split, n, f"itop-{p.view} {split}", run):
            note_frame(f, split, ids[i].decode())
            depth[i] = f.depth.astype(np.float16)
            seg[i] = np.where(f.label >= LABEL_SECOND, f.label - LABEL_SECOND, f.label)  # both people's parts
            valid[i] = int(f.valid)
            visible[i] = f.visible
            image[i] = np.round(f.joints_uvd[:, :2]).astype(np.int32)
            world[i] = f.joints_xyz.astype(np.float16)
            if f.valid:
                boxes.append(f.box)
        stem = f"ITOP_{p.view}_{split}"
        write_bytes(out / f"{stem}_depth_map.h5", _h5_bytes({"id": ids, "data": depth}))
        write_bytes(out / f"{stem}_labels.h5", _h5_bytes({
            "id": ids, "is_valid": valid, "visible_joints": visible, "image_coordinates": image,
            "real_world_coordinates": world, "segmentation": seg,
        }))
        # The A2J authors' box files: FRbndbox_test for testing, bndbox for training (spec §4.2).
        key = "FRbndbox_test" if split == "test" else "bndbox"
        save_mat(out / f"itop_{p.view}_bndbox_{split}.mat", {key: np.array(boxes).reshape(-1, 4)})
    return dict(splits)
