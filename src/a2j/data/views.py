"""Views of a reader's frames: a subset seen with another spec, and the deterministic train/validation split."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from functools import partial

import numpy as np

from a2j.data.crop import compute_crop
from a2j.data.priors import NoPriorError, detect_prior, prior_for
from a2j.data.reach import Reach
from a2j.data.specs import DatasetSpec
from a2j.data.types import Sample

__all__ = ["FrameView", "split_indices"]


class FrameView(Sequence[Sample]):
    """Frames ``indices`` of ``reader``, seen with ``spec`` (e.g. another input size).

    ``A2JDataset`` crops with ``view.spec``; the reader is left untouched. With ``reach`` (see
    ``a2j.data.reach``) each frame's depth is decoded once: the part any crop of the recipe can
    read is kept in memory and later loads return the frame with zeros elsewhere. A frame without a
    hand (person) is cropped where the automatic detector finds something (``_where_detected``).
    """

    def __init__(self, reader: Sequence[Sample], indices: np.ndarray, spec: DatasetSpec, *,
                 reach: Reach | None = None) -> None:
        self.reader = reader
        self.indices = np.asarray(indices, dtype=np.int64)
        self.spec = spec
        self.reach = reach
        # frame -> (region x0, y0, x1, y1, frame shape, kept pixels); per process (DataLoader worker)
        self._cache: dict[int, tuple[tuple[int, int, int, int], tuple[int, int], np.ndarray]] = {}
        self._detected: dict[int, np.ndarray | None] = {}  # frames without a hand: the detector's prior

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i):  # type: ignore[override]
        sample = self.reader[int(self.indices[i])]
        if not sample.present:
            sample = self._where_detected(int(i), sample)
        if self.reach is None:
            return sample
        return replace(sample, _loader=partial(self._depth, int(i), sample))

    def _where_detected(self, i: int, sample: Sample) -> Sample:
        """A frame without a hand (person) gets the prior the automatic detector finds in it (found once,
        on the whole frame): its crop is the one ``a2j predict`` would show a presence head. Its own
        prior stays where the detector finds nothing."""
        if i not in self._detected:
            try:
                found = detect_prior(sample.load_depth(), self.spec, sample.intrinsics, name=sample.name)
            except NoPriorError:
                found = None
            self._detected[i] = found
        found = self._detected[i]
        if found is None:
            return sample
        return replace(sample, center=found) if self.spec.kind == "hand" else replace(sample, box=found)

    def _depth(self, i: int, sample: Sample) -> np.ndarray:
        if i in self._cache:
            (x0, y0, x1, y1), shape, kept = self._cache[i]
            depth = np.zeros(shape, np.float32)
            depth[y0:y1, x0:x1] = kept
            return depth
        depth = sample.load_depth()
        H, W = depth.shape
        p = prior_for(sample, depth)
        hand = self.spec.kind == "hand"
        crop = compute_crop(self.spec, center=p if hand else None, box=None if hand else p,
                            intrinsics=sample.intrinsics, image_size=(W, H))
        x0, y0, x1, y1 = self.reach.region(crop, (W, H))
        kept = depth[y0:y1, x0:x1]
        as_u16 = kept.astype(np.uint16)
        # Integer millimetres (every 16-bit PNG) take half the memory, losslessly.
        self._cache[i] = ((x0, y0, x1, y1), (H, W), as_u16 if np.array_equal(as_u16, kept) else kept.copy())
        return depth


def split_indices(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic split of frames 0..n-1 → (train indices, validation indices), both sorted.

    ``round(n * val_fraction)`` frames (at least one when the fraction is positive and n >= 2)
    drawn by a permutation seeded with ``seed``: the same n, fraction and seed, the same split.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"data.val_fraction must lie in [0, 1), got {val_fraction}")
    n_val = int(round(n * val_fraction))
    if val_fraction > 0 and n >= 2:
        n_val = max(n_val, 1)
    perm = np.random.default_rng(seed).permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])
