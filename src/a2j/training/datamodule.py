"""The Lightning data module: one reader, a deterministic train/validation split, two datasets.

The validation frames are carved out of the *training* split (``data.val_fraction``, fixed by
``data.val_seed``), so model selection never sees the test set. Both halves read the same
reader; only the training half is augmented.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from a2j.data.dataset import A2JDataset
from a2j.data.pack import META_FILE
from a2j.data.packed import PackedDataset, ResumableLoader, check_reach, pack_url, read_pack_meta
from a2j.data.reach import reach_for
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec, spec_from_dict
from a2j.data.synth.generate import check_synth_complete
from a2j.data.views import FrameView, split_indices
from a2j.training.config import TrainConfig
from a2j.training.module import resolve_spec
from a2j.training.normalise import fill_crop_stats

__all__ = [
    "A2JDataModule", "EpochSampler", "open_training_reader",
    "augment_config", "expected_prior_files", "training_reader_options", "check_training_priors", "PackedData",
]



def leave_signals_to_main(worker_id: int) -> None:
    """A loader worker ignores Ctrl-C and SIGTERM: a terminal's Ctrl-C and Slurm's SIGTERM reach the
    whole process group, and the main process finishes the step, saves ``last.ckpt`` and then stops
    the workers itself (torch's worker would die at SIGTERM and fail the step in flight)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)

class EpochSampler(Sampler[tuple[int, int]]):
    """Frame order of one epoch as a pure function of (seed, epoch): yields ``(epoch, index)`` keys.

    ``A2JDataset`` reads the epoch from the key, so its seeded draws need no state in the
    DataLoader workers. With ``num_replicas > 1`` each process takes every ``num_replicas``-th
    frame of the (padded) order, as ``DistributedSampler`` does. ``start`` skips the first
    frames of epoch ``start_epoch`` once: the resume of a run killed mid-epoch
    (``state_dict``/``load_state_dict`` hold that position).
    """

    def __init__(self, n: int, *, shuffle: bool, seed: int, num_replicas: int = 1, rank: int = 0) -> None:
        self.n, self.shuffle, self.seed = int(n), bool(shuffle), int(seed)
        self.num_replicas, self.rank = int(num_replicas), int(rank)
        self.epoch = 0
        self.start_epoch, self.start = -1, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def _order(self) -> np.ndarray:
        order = np.random.default_rng((self.seed, self.epoch)).permutation(self.n) if self.shuffle \
            else np.arange(self.n)
        if self.num_replicas > 1:
            total = -(-self.n // self.num_replicas) * self.num_replicas
            order = np.resize(order, total)[self.rank::self.num_replicas]  # pads by repeating the start
        return order

    def __len__(self) -> int:
        return -(-self.n // self.num_replicas)

    def __iter__(self):
        order = self._order()
        if self.epoch == self.start_epoch:
            order, self.start_epoch = order[self.start:], -1  # once
        return iter([(self.epoch, int(i)) for i in order])

    def state_dict(self) -> dict[str, int]:
        return {"epoch": self.epoch, "start_epoch": self.start_epoch, "start": self.start}

    def load_state_dict(self, state: dict[str, int]) -> None:
        self.epoch, self.start_epoch, self.start = int(state["epoch"]), int(state["start_epoch"]), int(state["start"])

    def resume_at(self, epoch: int, frames: int) -> None:
        """Skip the first ``frames`` keys of epoch ``epoch`` (this process's share) once."""
        self.start_epoch, self.start = int(epoch), int(frames)


def expected_prior_files(reader: Any) -> list[Path]:
    """The usual prior files of ``reader``'s dataset for its split (what it looked for in the root)."""
    patterns = type(reader).center_files if reader.spec.kind == "hand" else type(reader).box_files
    return [reader.root / p.format(split=reader.split, self=reader) for p in patterns]


def training_reader_options(config: TrainConfig) -> dict[str, Any]:
    """The reader keyword options a recipe reads its frames with: ``data.reader_options`` plus the
    prior files (``data.centers`` / ``data.boxes``) and ``data.label_priors``. Shared by training and
    ``a2j data pack``, so that a pack holds the frames and crops the unpacked run would use."""
    d = config.data
    options: dict[str, Any] = dict(d.reader_options)
    if d.centers:
        options["centers"] = d.centers
    if d.boxes:
        options["boxes"] = d.boxes
    options["label_priors"] = d.label_priors
    return options


def check_training_priors(reader: Any, split: str, dataset: str) -> None:
    """FileNotFoundError naming the expected file when ``reader`` has no centre/box prior (training
    crops around precomputed priors, as at test time; labels only with ``data.label_priors=true``)."""
    hand = reader.spec.kind == "hand"
    if (reader.centers if hand else reader.boxes) is None:
        what, key = ("centre", "data.centers") if hand else ("box", "data.boxes")
        files = expected_prior_files(reader)
        looked = " or ".join(str(f) for f in files) if files else f"no usual {what} file for {dataset}"
        raise FileNotFoundError(
            f"{looked}: {what} file not found for the {split!r} split; training crops around precomputed "
            f"{what}s as at test time (spec §4.1). Give {key}=FILE, or data.label_priors=true to derive "
            f"the {what}s from the labels"
        )


def open_training_reader(config: TrainConfig, split: str | None = None):
    """Open ``data.dataset`` at ``data.root`` (split ``data.split``), with clear errors.

    The localisation priors are a centre/box file (``data.centers`` / ``data.boxes``, else the
    dataset's usual file in the root) or, only with ``data.label_priors=true``, the labels.
    Without either, a FileNotFoundError names the file the recipe expects.
    """
    d = config.data
    split = split or d.split
    if not d.root:
        raise ValueError("data.root is not set: pass data.root=/path/to/dataset (the folder in its native layout)")
    root = Path(d.root).expanduser()
    if not root.exists():
        raise FileNotFoundError(f"data.root {str(root)!r}: folder not found")
    check_synth_complete(root)
    reader = open_dataset(d.dataset, root, split=split, **training_reader_options(config))
    if len(reader) == 0:
        raise ValueError(f"{root}: the {split!r} split of {d.dataset} has no frames (empty dataset)")
    check_training_priors(reader, split, d.dataset)
    return reader


def augment_config(config: TrainConfig):
    """The ``AugmentConfig`` of the training half, or None when augmentation is off."""
    return config.augment if config.augment.enabled else None


class PackedData:
    """Training and validation loaders from ``config.data.packed`` (checked against the recipe)."""

    def __init__(self, config: TrainConfig) -> None:
        d = config.data
        self.cfg, self.url = config, d.packed
        meta = read_pack_meta(d.packed)
        self.meta = meta
        base = spec_from_dict(meta["spec"])
        if d.dataset != "custom" and get_spec(d.dataset).name != base.name:
            raise ValueError(f"data.packed={d.packed}: the pack holds {base.name} ({META_FILE} field 'dataset'), "
                             f"but data.dataset is {d.dataset}")
        for key in ("val_fraction", "val_seed"):
            if abs(float(meta[key]) - float(getattr(d, key))) > 1e-12:
                raise ValueError(f"data.packed={d.packed}: packed with {key}={meta[key]} ({META_FILE} field "
                                 f"{key!r}), but data.{key}={getattr(d, key)}: set data.{key}={meta[key]} or re-pack")
        if d.max_frames > 0:
            raise ValueError("data.max_frames does not apply to a packed set; use trainer.limit_train_batches")
        if not base.stats_published and (d.mean is None or d.std is None):
            raise ValueError(f"data.packed={d.packed}: {base.name} publishes no crop mean/std and a pack cannot "
                             f"measure them; pass data.mean= data.std= (from `a2j data stats` on the training frames)")
        self.spec = resolve_spec(base, config)
        self.augment = augment_config(config)
        check_reach(d.packed, meta, reach_for(self.augment, d.preprocessing), self.spec)
        self.train_indices = np.arange(int(meta["frames"]["train"]))
        self.val_indices = np.arange(int(meta["frames"]["val"]))
        if len(self.train_indices) == 0:
            raise ValueError(f"data.packed={d.packed}: the pack has no training frames")

    def dataset(self, half: str, train: bool) -> PackedDataset:
        d = self.cfg.data
        return PackedDataset(
            pack_url(self.url, half), spec=self.spec, frames_in_split=int(self.meta["frames_in_split"]), train=train,
            augment=self.augment if train else None, mode=d.preprocessing, seed=self.cfg.trainer.seed,
            # None: every frame on one process; under DDP LitData gives each process an equal share (the
            # collectives need equal batch counts), leaving out the few frames past the last full share.
            shuffle=train and d.shuffle, drop_last=None,
        )

    def loader(self, half: str, train: bool) -> ResumableLoader:
        d = self.cfg.data
        return ResumableLoader(self.dataset(half, train), batch_size=d.batch_size, num_workers=d.num_workers,
                               drop_last=False, pin_memory=torch.cuda.is_available(),
                               persistent_workers=d.num_workers > 0, worker_init_fn=leave_signals_to_main)


class A2JDataModule(L.LightningDataModule):
    """Train/validation loaders of ``A2JDataset`` over one reader (opened at construction, so the
    dataset spec — joints, intrinsics — is known before the model is built)."""

    def __init__(self, config: TrainConfig) -> None:
        super().__init__()
        self.cfg = config
        d = config.data
        self.packed = None
        self.stats_note = self.empty_note = ""
        if d.packed and config.model.presence:
            raise ValueError(f"data.packed={d.packed}: a pack holds no frames without a hand, which model.presence "
                             "learns from; train it from the dataset's folder")
        if d.packed:  # a pack of `a2j data pack`: LitData streaming (a2j.data.packed)
            self.packed = PackedData(config)
            self.spec, self.train_indices, self.val_indices = (
                self.packed.spec, self.packed.train_indices, self.packed.val_indices)
            self.prior_source = f"the pack {d.packed} (priors fixed when it was packed)"
            self.train_sampler = None  # LitData's loader holds the position
            return
        reader = open_training_reader(config)
        if getattr(reader, "joints_uvd", None) is None:
            raise ValueError(f"{d.root}: the {d.split!r} split of {d.dataset} has no joint labels; cannot train on it")
        self.reader = reader
        self.prior_source = reader.prior_source
        n = len(reader) if d.max_frames <= 0 else min(len(reader), d.max_frames)
        self.train_indices, self.val_indices = split_indices(n, d.val_fraction, d.val_seed)
        # Frames without a hand (person) have no pose to learn: left out of both halves, unless the
        # presence head learns from them (their joints are then all unlabelled). The split itself
        # does not depend on them, so a set with and without its empty-frames file splits alike.
        present = np.asarray(getattr(reader, "present", np.ones(len(reader), dtype=bool)), dtype=bool)
        empty = int((~present[:n]).sum())
        dropped = 0
        if config.model.presence:
            if not empty or not present[self.train_indices].any():
                raise ValueError(f"{d.root}: model.presence=true learns from frames with and without a hand; "
                                 f"this split has {empty} without one (render some with a2j synth --empty-frames, "
                                 "or list them in a2j_empty_<split>.txt)")
            self.empty_note = (f"{empty} frames without a hand or person ({reader.empty_source}) train the "
                               "presence head")
        elif empty:
            dropped = empty
            self.train_indices = self.train_indices[present[self.train_indices]]
            self.val_indices = self.val_indices[present[self.val_indices]]
            self.empty_note = (f"{dropped} frames without a hand or person ({reader.empty_source}) are left out: "
                               "the pose losses have no target on them")
        if len(self.train_indices) == 0:
            raise ValueError(f"{d.root}: no training frames left after holding out data.val_fraction={d.val_fraction}"
                             + (f" and leaving out the {dropped} empty frames" if dropped else ""))
        # the config the run records: with measured mean/std where the dataset publishes none
        self.cfg, self.stats_note = fill_crop_stats(config, reader, self.train_indices)
        self.spec = resolve_spec(reader.spec, self.cfg)
        self.train_sampler: EpochSampler | None = None

    def _dataset(self, indices: np.ndarray, train: bool):
        augment = augment_config(self.cfg) if train else None
        reach = reach_for(augment, self.cfg.data.preprocessing) if self.cfg.data.cache_frames else None
        view = FrameView(self.reader, indices, self.spec, reach=reach)
        # "sample": the reader's priors (its centre/box file, or the labels with data.label_priors).
        return A2JDataset(view, train=train, augment=augment, mode=self.cfg.data.preprocessing, prior="sample",
                          seed=self.cfg.trainer.seed)

    def _world(self) -> tuple[int, int]:
        trainer = self.trainer
        return (trainer.world_size, trainer.global_rank) if trainer is not None else (1, 0)

    def _loader(self, dataset, sampler: EpochSampler) -> DataLoader:
        d = self.cfg.data
        return DataLoader(
            dataset, batch_size=d.batch_size, sampler=sampler, drop_last=False, num_workers=d.num_workers,
            persistent_workers=d.num_workers > 0, pin_memory=torch.cuda.is_available(),
            worker_init_fn=leave_signals_to_main,
        )

    def train_dataloader(self) -> DataLoader:
        if self.packed is not None:
            return self.packed.loader("train", train=True)
        world, rank = self._world()
        dataset = self._dataset(self.train_indices, True)
        sampler = EpochSampler(len(dataset), shuffle=self.cfg.data.shuffle, seed=self.cfg.trainer.seed,
                               num_replicas=world, rank=rank)
        module = self.trainer.lightning_module if self.trainer is not None else None
        position = getattr(module, "resume_position", None)
        if position is not None:
            # The epoch is set here too: with worker processes Lightning starts the loader's iterator
            # (which draws the order) before it calls set_epoch when it restarts.
            if position["batches"] < -(-len(sampler) // self.cfg.data.batch_size):
                # killed inside an epoch: continue after the batches already trained on
                sampler.resume_at(position["epoch"], position["batches"] * self.cfg.data.batch_size)
                sampler.set_epoch(position["epoch"])
            else:  # saved after the epoch's last batch: Lightning goes on with the next epoch
                sampler.set_epoch(position["epoch"] + 1)
        self.train_sampler = sampler
        # The last partial batch is trained on, as in both authors' scripts (spec §4.2). Under DDP the
        # sampler pads every process to the same share, so each gets the same batches, the last one
        # partial alike; BatchNorm takes its statistics over N x H x W, so even one frame has many.
        return self._loader(dataset, sampler)

    def val_dataloader(self) -> DataLoader | list:
        if len(self.val_indices) == 0:
            return []
        if self.packed is not None:
            return self.packed.loader("val", train=False)
        world, rank = self._world()
        dataset = self._dataset(self.val_indices, False)
        sampler = EpochSampler(len(dataset), shuffle=False, seed=0, num_replicas=world, rank=rank)
        return self._loader(dataset, sampler)

