"""Normalisation statistics of the crops the network sees (``a2j data stats``).

The network input is ``(x - mean) / std`` where x is the crop depth: for hands after the clamp
to the cube and the centre subtraction, for bodies the raw crop depth (spec §5). These are the
numbers of the authors' ``*_mean.npy`` / ``*_std.npy`` files; users of their own data need them
for their own frames. Computed over all pixels of all crops, in float64.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm import tqdm

from a2j.data.crop import Mode, compute_crop, crop_depth
from a2j.data.priors import prior_for
from a2j.data.readers.base import Reader

__all__ = ["CropStats", "crop_stats", "frame_selection"]


@dataclass
class CropStats:
    """Mean and standard deviation of crop pixels, in ``spec.depth_unit``."""

    dataset: str
    split: str
    mode: str
    mean: float
    std: float
    frames: int                 # frames that contributed
    pixels: int
    failed: list[str] = field(default_factory=list)  # frames left out, with the reason

    def to_dict(self) -> dict:
        return asdict(self)


def frame_selection(count: int, limit: int | None, seed: int = 0) -> np.ndarray:
    """Indices of the frames to use: all, or ``limit`` drawn without replacement (sorted, seeded)."""
    if limit is None or limit >= count:
        return np.arange(count)
    if limit <= 0:
        raise ValueError(f"the number of frames must be positive, got {limit}")
    return np.sort(np.random.default_rng(seed).choice(count, size=limit, replace=False))


def crop_stats(
    reader: Reader, *, mode: Mode = "a2j", limit: int | None = None, seed: int = 0, progress: bool = False,
    indices: np.ndarray | None = None,
) -> CropStats:
    """Crop every selected frame at its prior (file, labels, or found in the frame) and pool the pixels.

    ``indices``: the frames to draw from (default all of ``reader``), e.g. a run's training frames;
    ``limit`` of them are drawn at random (``seed``).

    Frames that cannot be read or have no usable prior are left out and listed in ``failed``;
    if none is left, a ValueError says why.
    """
    spec = reader.spec
    n = mean = m2 = 0.0
    frames = 0
    failed: list[str] = []
    pool = np.arange(len(reader)) if indices is None else np.asarray(indices)
    present = getattr(reader, "present", None)
    if present is not None:  # frames without a hand (person): no crop around one to measure
        pool = pool[np.asarray(present, dtype=bool)[pool]]
    for i in tqdm(pool[frame_selection(len(pool), limit, seed)], desc=f"stats {spec.name}", disable=not progress):
        sample = reader[int(i)]
        try:
            depth = sample.load_depth()
            prior = prior_for(sample, depth)
            hand = spec.kind == "hand"
            crop = compute_crop(spec, center=prior if hand else None, box=None if hand else prior,
                                intrinsics=sample.intrinsics, mode=mode, image_size=depth.shape[::-1])
            x = crop_depth(depth, crop, spec, mode=mode, normalize=False).astype(np.float64)
        except (ValueError, FileNotFoundError, OSError) as err:
            failed.append(str(err))
            continue
        # Chan et al.'s pairwise update: exact pooling of per-frame mean and M2.
        k = float(x.size)
        frame_mean = float(x.mean())
        frame_m2 = float(((x - frame_mean) ** 2).sum())
        delta = frame_mean - mean
        total = n + k
        mean += delta * k / total
        m2 += frame_m2 + delta * delta * n * k / total
        n = total
        frames += 1
    if frames == 0:
        first = f" (first: {failed[0]})" if failed else ""
        raise ValueError(f"{spec.name} '{reader.split}': no frame could be cropped{first}")
    return CropStats(spec.name, reader.split, mode, mean, float(np.sqrt(m2 / n)), frames, int(n), failed)
