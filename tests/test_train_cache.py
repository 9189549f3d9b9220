"""The in-memory frame cache (`data.cache_frames`): items built from cached frames equal items
built from the decoded files, with the paper's strongest augmentation too."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from a2j.data.augment import AugmentConfig
from a2j.data.dataset import A2JDataset
from a2j.data.reach import Reach, reach_for
from a2j.data.readers import open_dataset
from a2j.data.synth import write_dataset
from a2j.data.views import FrameView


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
    cached = FrameView(reader, idx, spec, reach=reach_for(augment))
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


def test_reach_grows_with_the_augmentation() -> None:
    from a2j.data.crop import CropInfo

    assert reach_for(None).margin == 1.0
    assert reach_for(AugmentConfig(rotation=0, scale=(1.0, 1.0), jitter=0)).margin == pytest.approx(1.0)
    paper = reach_for(AugmentConfig.paper_hand())
    assert paper.margin == pytest.approx(np.sqrt(2) / 0.5) and paper.jitter == 5.0
    # The authors' order rotates and scales the resized crop: only the jitter reaches further.
    assert reach_for(AugmentConfig.paper_hand(), "authors") == Reach(jitter=5.0, mode="authors")
    # A 100 x 60 box at (200, 100) in a 640 x 480 frame, jitter 5, margin 2: half-extents
    # 5 + 2 * (50 + 5) = 115 and 5 + 2 * (30 + 5) = 75 about (250, 130), one pixel more each side.
    box = CropInfo(200.0, 100.0, 300.0, 160.0, 64)
    assert Reach(jitter=5, zoom_out=2.0).region(box, (640, 480)) == (134, 54, 367, 207)
    assert Reach(jitter=5, zoom_out=2.0).region(box, (300, 200)) == (134, 54, 300, 200)  # clipped
