"""The trivial baseline a trained model must beat: the mean training pose in crop coordinates.

Each training frame's joints are mapped into its crop — crop pixels u, v and the depth target
(hands: depth relative to the centre), exactly the network's targets — and averaged over the
training frames; that single (K, C) pose is then mapped back through each test frame's crop (from
the same prior the network gets). Scored with the dataset's protocol, it tells what an error means:
a model near it has learnt little more than the average pose.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from a2j.codec import A2JCodec
from a2j.data.crop import compute_crop
from a2j.data.specs import DatasetSpec

__all__ = ["BASELINE_TEXT", "mean_pose_baseline"]

BASELINE_TEXT = "the mean training pose in crop coordinates, placed in each test frame's crop"


def _crops(reader: Any, spec: DatasetSpec) -> np.ndarray:
    """(N, 6) crop rows of a reader's frames, from its centre (hands) or box (bodies) priors."""
    priors = reader.centers if spec.kind == "hand" else reader.boxes
    if priors is None:
        raise ValueError(f"{getattr(reader, 'root', 'reader')}: no {spec.kind} priors "
                         "to place the baseline's crops")
    key = "center" if spec.kind == "hand" else "box"
    return np.stack([compute_crop(spec, **{key: p}, intrinsics=spec.intrinsics).to_array() for p in priors])


def mean_pose_baseline(train_reader: Any, test_reader: Any, spec: DatasetSpec) -> np.ndarray:
    """(N_test, K, C) baseline predictions: the mean training pose in crop coordinates, mapped back
    through each test crop (module docstring). ``*.joints_uvd`` (N, K, C), unlabelled joints NaN;
    priors: the readers' ``centers`` (hands) or ``boxes`` (bodies)."""
    codec = A2JCodec(spec.input_size)
    joints = np.asarray(train_reader.joints_uvd, np.float64)
    present = np.asarray(getattr(train_reader, "present", np.ones(len(joints), bool)), bool)  # no pose: no part
    mean = np.nanmean(codec.encode(joints, _crops(train_reader, spec))[present], axis=0)  # (K, C)
    test_crops = _crops(test_reader, spec)
    return codec.decode(np.broadcast_to(mean, (len(test_crops), *mean.shape)), test_crops)
