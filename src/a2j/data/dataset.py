"""``A2JDataset``: reader + prior + crop (+ augmentation) -> the tensors a training step eats."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from a2j.codec import A2JCodec
from a2j.data.augment import AugmentConfig, AugmentParams, apply_params, sample_params
from a2j.data.crop import Mode, crop_for, crop_matrix, prepare_input
from a2j.data.priors import NoPriorError, box_from_joints, center_from_joints, prior_for
from a2j.data.specs import DatasetSpec
from a2j.data.types import Sample

__all__ = ["A2JDataset", "PriorSource"]

PriorSource = Literal["labels", "sample"]


class A2JDataset(Dataset):
    """One item per frame of ``reader`` (a sequence of ``Sample``; its ``.spec`` is used when present).

    Item (S crop side, K joints, C = 3, or 2 for 2D datasets):

    - ``image``: float32 (1, S, S), normalised input
    - ``target``: float32 (K, C) crop pixels (u, v) + depth target ``mu (Z - theta)`` (times the
      augmentation's depth factor); 0 where a joint is missing
    - ``valid``: bool (K,), False for joints the labels lack (NaN) or frames without labels
    - ``crop``: float64 (6,) ``[x0, y0, x1, y1, center_depth, depth_scale]`` of the un-augmented
      crop (exactly invertible with ``crop_to_image`` when ``train`` is False)
    - ``affine``: float32 (2, 3) image pixels -> crop pixels actually applied (augmentation included)
    - ``joints_uvd``: float32 (K, C) image labels (0 where missing)
    - ``index``: int

    ``train=True`` with an enabled ``AugmentConfig`` augments; otherwise ``augment`` is ignored.
    ``prior="labels"`` crops around the labels (training); ``"sample"`` uses the frame's own prior
    (centre/box files, else one found in the depth frame; see ``a2j.data.priors.prior_for``).
    With ``seed`` the draws of item i in epoch e are a pure function of (seed, e, i): the same
    whatever the worker, the batch order or a resume. The epoch comes with the key — ``dataset[(e, i)]``,
    as ``a2j.training.datamodule.EpochSampler`` yields them — or from ``set_epoch`` for a plain
    ``dataset[i]``. Without ``seed``, each DataLoader worker draws from a generator seeded by torch.
    ``item(i, draws=...)`` applies given draws (an ``AugmentParams``) instead of drawing.
    """

    def __init__(
        self,
        reader: Sequence[Sample],
        *,
        train: bool,
        augment: AugmentConfig | None = None,
        mode: Mode = "a2j",
        prior: PriorSource = "labels",
        seed: int | None = None,
    ) -> None:
        if mode not in ("a2j", "authors"):
            raise ValueError(f"unknown preprocessing mode {mode!r}; expected 'a2j' or 'authors'")
        if prior not in ("labels", "sample"):
            raise ValueError(f"unknown prior source {prior!r}; expected 'labels' or 'sample'")
        spec = getattr(reader, "spec", None)
        if spec is None:
            if len(reader) == 0:
                raise ValueError("A2JDataset: empty reader (no frames)")
            spec = reader[0].spec
        self.reader = reader
        self.spec: DatasetSpec = spec
        self.codec = A2JCodec(spec.input_size)
        self.train = train
        self.augment = augment if train and augment is not None and augment.enabled else None
        self.mode: Mode = mode
        self.prior: PriorSource = prior
        self.seed = seed
        self.epoch = 0
        self._rng: np.random.Generator | None = None
        self._rng_key: tuple[int, int] | None = None

    def __len__(self) -> int:
        return len(self.reader)

    def set_epoch(self, epoch: int) -> None:
        """Vary the (seeded) augmentation per epoch."""
        self.epoch = int(epoch)

    # ------------------------------------------------------------------ helpers
    def _generator(self, index: int, epoch: int) -> np.random.Generator:
        if self.seed is not None:
            return np.random.default_rng((self.seed, epoch, index))
        key = (os.getpid(), torch.initial_seed())  # differs per worker and per epoch
        if self._rng is None or key != self._rng_key:
            self._rng, self._rng_key = np.random.default_rng(key[1]), key
        return self._rng

    def _joints(self, sample: Sample) -> tuple[np.ndarray | None, np.ndarray]:
        """(K, C) labels (NaN where missing) or None, and the (K,) valid mask."""
        K, C = self.spec.num_joints, 2 if self.spec.is_2d else 3
        if sample.joints_uvd is None:
            return None, np.zeros(K, bool)
        j = np.asarray(sample.joints_uvd, dtype=np.float64)
        if j.ndim != 2 or j.shape[0] != K or j.shape[1] < C:
            raise ValueError(f"{sample.name}: joints_uvd has shape {j.shape}, expected ({K}, {C})")
        j = j[:, :C]
        # a frame without a hand (person): its labels are no pose, every joint is unlabelled
        return j, np.isfinite(j).all(axis=1) & bool(sample.present)

    def _prior(self, sample: Sample, depth: np.ndarray, joints: np.ndarray | None, valid: np.ndarray) -> np.ndarray:
        """The crop's prior: from the labels (training) or the frame's own (``prior_for``)."""
        if self.prior == "sample":
            return prior_for(sample, depth)
        if joints is None or not valid.any():
            raise NoPriorError(f"{sample.name}: prior='labels' but the frame has no valid joint labels")
        good = joints[valid]
        if self.spec.kind == "hand":
            return center_from_joints(good)
        H, W = depth.shape
        return box_from_joints(good, self.spec.box_margin or 0.0, (W, H))

    # ------------------------------------------------------------------ item
    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        if isinstance(key, tuple | list):
            epoch, index = int(key[0]), int(key[1])
        else:
            epoch, index = self.epoch, int(key)
        return self.item(index, epoch=epoch)

    def item(self, index: int, *, epoch: int | None = None, draws: AugmentParams | None = None) -> dict:
        """Item ``index``; with ``draws`` the augmentation applies them instead of drawing its own."""
        epoch = self.epoch if epoch is None else epoch
        sample = self.reader[index]
        depth = sample.load_depth()
        if depth.ndim != 2:
            raise ValueError(f"{sample.name}: depth frame has shape {depth.shape}, expected (H, W)")
        joints, valid = self._joints(sample)
        prior = self._prior(sample, depth, joints, valid)
        filled = None if joints is None else np.where(valid[:, None], joints, 0.0)
        if self.augment is not None:
            # The authors' training code jitters the unclipped cube box and clips afterwards.
            crop = crop_for(self.spec, prior, (depth.shape[1], depth.shape[0]), intrinsics=sample.intrinsics,
                            mode=self.mode, clip=self.mode != "authors")
            if draws is None:
                draws = sample_params(self.augment, self._generator(index, epoch), crop.size)
            img, target, matrix = apply_params(depth, filled, crop, self.spec, self.augment, draws, mode=self.mode)
        else:  # the crop path of a2j predict too
            img, crop = prepare_input(depth, self.spec, prior, intrinsics=sample.intrinsics, mode=self.mode)
            target = None if filled is None else self.codec.encode(filled, crop.to_array())
            matrix = crop_matrix(crop)
        K, C = self.spec.num_joints, 2 if self.spec.is_2d else 3
        if target is None:
            target, filled = np.zeros((K, C)), np.zeros((K, C))
        target = np.where(valid[:, None], target, 0.0)
        return {
            "image": torch.from_numpy(np.ascontiguousarray(img, dtype=np.float32)[None]),
            "target": torch.from_numpy(target.astype(np.float32)),
            "valid": torch.from_numpy(valid),
            "crop": torch.from_numpy(crop.to_array()),  # float64: the rows decode joints exactly
            "affine": torch.from_numpy(matrix.astype(np.float32)),
            "joints_uvd": torch.from_numpy(filled.astype(np.float32)),
            "index": int(index),
            "present": torch.tensor(bool(sample.present)),
        }
