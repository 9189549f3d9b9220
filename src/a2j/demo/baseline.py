"""The trivial baseline the demo must beat: the mean training pose in crop coordinates.

Each training frame's joints are mapped into its (un-augmented) crop — crop pixels u, v and depth
relative to the centre, exactly the network's targets — and averaged over the training frames; that
single (K, 3) pose is then mapped back through each test frame's crop (the same centre prior the
network gets) and scored with the NYU protocol.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from a2j.data.crop import compute_crop
from a2j.models.codec import A2JCodec

__all__ = ["mean_pose_baseline"]


def mean_pose_baseline(train_reader: Any, test_reader: Any, spec: Any) -> np.ndarray:
    """(N_test, K, 3) baseline predictions: the mean training pose in crop coordinates, mapped
    back through each test crop (module docstring). Crops come from the readers' centre priors."""
    def crops(reader: Any) -> np.ndarray:
        return np.stack([compute_crop(spec, center=c, intrinsics=spec.intrinsics).to_array() for c in reader.centers])

    codec = A2JCodec(spec.input_size)
    mean = codec.encode(np.asarray(train_reader.joints_uvd), crops(train_reader)).mean(axis=0)  # (K, 3)
    test_crops = crops(test_reader)
    return codec.decode(np.broadcast_to(mean, (len(test_crops), *mean.shape)), test_crops)
