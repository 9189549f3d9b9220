"""The in-memory frame cache (`data.cache_frames`): items built from cached frames equal items
built from the decoded files, with the paper's strongest augmentation too."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from a2j.data.augment import AugmentConfig
from a2j.data.dataset import A2JDataset
from a2j.data.readers import open_dataset
from a2j.data.synth import write_dataset
from a2j.training.datamodule import FrameView, cache_margin_for


@pytest.fixture(scope="module")
def reader(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "nyu"
    write_dataset("nyu", root, frames=4, split="train", seed=4, progress=False)
    return open_dataset("nyu", root, split="train")


@pytest.mark.parametrize("augment", [None, AugmentConfig(rotation=30, scale=(0.9, 1.1), jitter=3),
                                     AugmentConfig.paper_hand()])
def test_cached_items_equal_decoded_items(reader, augment) -> None:
    spec = dataclasses.replace(reader.spec, input_size=64)
    idx = np.arange(len(reader))
    margin, pad = cache_margin_for(augment)
    cached = FrameView(reader, idx, spec, cache_margin=margin, cache_pad=pad)
    plain = FrameView(reader, idx, spec)
    train = augment is not None
    a = A2JDataset(cached, train=train, augment=augment, prior="sample", seed=1)
    b = A2JDataset(plain, train=train, augment=augment, prior="sample", seed=1)
    for i in idx:
        a[i]  # first access decodes and fills the cache
    assert len(cached._cache) == len(idx)
    # The cache really drops pixels: otherwise equality below would prove nothing.
    (x0, y0, x1, y1), (H, W), _ = cached._cache[0]
    assert (x1 - x0) * (y1 - y0) < 0.8 * H * W
    for epoch in range(3):  # several augmentation draws per frame
        a.set_epoch(epoch)
        b.set_epoch(epoch)
        for i in idx:
            ia, ib = a[i], b[i]
            assert torch.equal(ia["image"], ib["image"]) and torch.equal(ia["target"], ib["target"])


def test_margin_grows_with_the_augmentation() -> None:
    assert cache_margin_for(None) == (1.0, 2.0)
    small, _ = cache_margin_for(AugmentConfig(rotation=0, scale=(1.0, 1.0), jitter=0))
    assert small == pytest.approx(1.0)
    paper, pad = cache_margin_for(AugmentConfig.paper_hand())
    assert paper == pytest.approx(np.sqrt(2) / 0.5) and pad == 12.0
