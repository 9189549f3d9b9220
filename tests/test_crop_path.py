"""``a2j test`` (``predict_split`` over a reader) and ``a2j predict`` (``Predictor``) prepare a frame
by one crop path: on the same frames and priors they give the same joints, to the last bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from a2j import Predictor
from a2j.checkpoint import metadata_for, save_checkpoint
from a2j.data.priors import prior_for
from a2j.data.readers import open_dataset
from a2j.data.specs import get_spec
from a2j.data.synth import write_dataset
from a2j.inference.split import predict_split
from a2j.models import a2j_resnet18

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("dataset", ["nyu", "itop-side"])
def test_test_and_predict_give_identical_joints(dataset, tmp_path) -> None:
    root = tmp_path / dataset
    write_dataset(dataset, root, frames=5, split="test", seed=4, progress=False)
    reader = open_dataset(dataset, root, split="test")
    spec = get_spec(dataset)
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=spec.num_joints, input_size=64).eval()
    ckpt = save_checkpoint(tmp_path / "m.safetensors", model, metadata_for(dataset, "resnet18", input_size=64))
    predictor = Predictor(ckpt, device="cpu", batch_size=8)

    split = predict_split(predictor, predictor.metadata, reader, batch_size=8, progress=False)

    samples = [reader[i] for i in range(len(reader))]
    depths = [s.load_depth() for s in samples]
    priors = [prior_for(s, d) for s, d in zip(samples, depths, strict=True)]
    hand = spec.kind == "hand"
    preds = predictor.predict_batch(depths, centers=priors if hand else None, boxes=None if hand else priors,
                                    names=[s.name for s in samples])
    # the crop boxes agree with what the reader's own priors give (an independent look at the box)
    assert np.array_equal(split.crops, np.stack([p.crop.to_array() for p in preds]))
    assert np.array_equal(split.uvd, np.stack([p.joints_uvd for p in preds]))
    if hand:  # a hand box is fractional: a float32 round trip of its rows would not be bit-equal
        assert not np.array_equal(split.crops.astype(np.float32).astype(np.float64), split.crops)
