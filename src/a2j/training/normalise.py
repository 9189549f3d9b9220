"""Crop statistics for datasets that publish none (MSRA; a custom meta.json without mean/std).

The network input is ``(x - mean) / std`` (spec §5). Where the dataset's record holds only
placeholders (``DatasetSpec.stats_published`` False) and the config gives neither ``data.mean``
nor ``data.std``, the run measures them on its own training frames, never on the held-out ones,
and writes them into its config: so ``config.json``, every checkpoint and the exported metadata
carry the values the network was trained with, and ``--resume`` reuses them instead of measuring again.
"""

from __future__ import annotations

import numpy as np

from a2j.data.readers.base import Reader
from a2j.data.stats import crop_stats
from a2j.training.config import TrainConfig

__all__ = ["fill_crop_stats"]


def fill_crop_stats(config: TrainConfig, reader: Reader, train_indices: np.ndarray) -> tuple[TrainConfig, str]:
    """``config`` with ``data.mean``/``data.std`` measured on ``train_indices`` of ``reader`` where
    they are needed, and a line saying where the run's normalisation comes from ("" when the
    dataset's published values stand)."""
    d = config.data
    spec = reader.spec
    if d.mean is not None and d.std is not None:
        return config, ("" if spec.stats_published else
                        f"normalisation mean {d.mean:.6g}, std {d.std:.6g} {spec.depth_unit} (data.mean/data.std)")
    if spec.stats_published:
        return config, ""
    limit = d.stats_frames or None
    stats = crop_stats(reader, mode=d.preprocessing, limit=limit, seed=config.trainer.seed, indices=train_indices)
    mean = d.mean if d.mean is not None else stats.mean
    std = d.std if d.std is not None else stats.std
    if not std > 0:
        raise ValueError(f"{d.root}: the training crops of {spec.name} have no depth spread (std {std}); "
                         "pass data.mean= and data.std=")
    note = (f"normalisation mean {mean:.6g}, std {std:.6g} {spec.depth_unit}, measured on {stats.frames} of the "
            f"{len(train_indices)} training frames ({spec.name} publishes none; stored in the checkpoint)")
    if stats.failed:
        note += f"; {len(stats.failed)} frame(s) could not be cropped, first: {stats.failed[0]}"
    data = d.model_copy(update={"mean": float(mean), "std": float(std)})
    return config.model_copy(update={"data": data}), note
