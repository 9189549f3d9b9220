"""Synthetic network inputs without a dataset: frames rendered by ``a2j.data.synth``, cropped by
``a2j.data.crop`` around the prior a dataset's files would hold (hands: the centre of mass of the
hand's pixels, as in the centre files; bodies: the box of the person's pixels), i.e. crops like
the ones a model trained on the synthetic layouts saw.

- :func:`synthetic_eval_set`: a labelled test set (crops, crop boxes, ground-truth camera
  coordinates) for comparing backends, and :func:`mean_error_mm` of a backend's joints on it;
- :func:`reader_eval_set`: the same from a dataset split a reader opened (a user's labelled frames);
- :func:`synthetic_crops`: just the normalised crops at any size (int8 calibration, tests)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from a2j.camera import Intrinsics, uvd_to_xyz
from a2j.checkpoint.metadata import preprocessing_of, spec_from_metadata
from a2j.codec import A2JCodec
from a2j.data.crop import compute_crop, crop_depth
from a2j.data.dataset import A2JDataset
from a2j.data.specs import MM_PER_UNIT, DatasetSpec, get_spec
from a2j.data.synth.frames import render_frame
from a2j.data.synth.scene import preset_for_spec
from a2j.data.views import FrameView

__all__ = ["EvalSet", "synthetic_eval_set", "reader_eval_set", "synthetic_crops", "mean_error_mm"]


@dataclass
class EvalSet:
    """crops (N, 1, S, S) network inputs; rows (N, 6) their crop boxes; joints_xyz (N, K, 3) ground truth
    in the depth unit (None for 2D data)."""

    crops: np.ndarray
    rows: np.ndarray
    joints_xyz: np.ndarray | None
    intrinsics: Intrinsics | None
    source: str = "rendered"   # where the frames came from, as the rule's report names them


def synthetic_eval_set(spec: DatasetSpec, n: int, *, seed: int, mode: str = "a2j") -> EvalSet:
    """``n`` rendered frames of ``spec``'s kind, cropped around the prior of their centre/box files."""
    p = preset_for_spec(spec)
    rng = np.random.default_rng(seed)
    crops, rows, xyz = [], [], []
    for _ in range(n):
        f = render_frame(p, rng)
        h, w = f.depth.shape
        # Not the labels' centre: the models are trained on (and tested with) the pixels' prior, and
        # the two differ by a few centimetres, which would measure backends on unfamiliar crops.
        prior = {"center": f.center} if spec.kind == "hand" else {"box": f.box}
        crop = compute_crop(spec, mode=mode, image_size=(w, h), **prior)
        crops.append(crop_depth(f.depth, crop, spec, mode=mode))
        rows.append(crop.to_array())
        xyz.append(f.joints_xyz)
    has_3d = not spec.is_2d and spec.intrinsics is not None
    return EvalSet(np.stack(crops)[:, None].astype(np.float32), np.stack(rows),
                   np.stack(xyz) if has_3d else None, spec.intrinsics,
                   source=f"{n} frames rendered like {spec.name} (a2j.data.synth, seed {seed})")


def reader_eval_set(reader: Sequence[Any], metadata: dict, n: int, *, source: str) -> EvalSet:
    """Up to ``n`` frames of an opened split (evenly spaced over it), cropped as the checkpoint
    ``metadata`` crops them around the reader's priors; labels (if the split has them) as ground truth.
    ``source`` names the split in the report (e.g. ``"/data/nyu test"``)."""
    spec = spec_from_metadata(metadata, data=reader.spec, source=source)
    pick = np.unique(np.linspace(0, len(reader) - 1, min(int(n), len(reader))).round().astype(int))
    items = A2JDataset(FrameView(reader, pick, spec), train=False, mode=preprocessing_of(metadata), prior="sample")
    crops, rows, uvd = [], [], []
    for i in range(len(items)):
        item = items[i]
        crops.append(item["image"].numpy())
        rows.append(item["crop"].numpy())
        sample = reader[int(pick[i])]
        uvd.append(None if sample.joints_uvd is None else np.asarray(sample.joints_uvd, np.float64))
    labelled = all(u is not None for u in uvd) and not spec.is_2d and spec.intrinsics is not None
    xyz = uvd_to_xyz(np.stack(uvd)[..., :3], spec.intrinsics) if labelled else None
    return EvalSet(np.stack(crops).astype(np.float32), np.stack(rows), xyz, spec.intrinsics,
                   source=f"{len(pick)} frames of {source}" + ("" if labelled else " (unlabelled)"))


def synthetic_crops(n: int, size: int, *, seed: int = 0, dataset: str = "icvl") -> np.ndarray:
    """(n, 1, S, S) float32 normalised crops of ``n`` rendered frames of ``dataset`` (a hand dataset by
    default: ICVL's 320x240 frames render fastest), with the crop side changed to ``size``.

    Used to calibrate int8 ranges and to compare backends when no data is given."""
    spec = dataclasses.replace(get_spec(dataset), input_size=int(size))
    return synthetic_eval_set(spec, n, seed=seed).crops


def mean_error_mm(evalset: EvalSet, joints_crop: np.ndarray, spec: DatasetSpec) -> float | None:
    """Mean 3D joint error (mm) of network outputs ``joints_crop`` (N, K, 3) on ``evalset``; None for 2D data."""
    if evalset.joints_xyz is None or spec.depth_unit not in MM_PER_UNIT or joints_crop.shape[-1] != 3:
        return None
    uvd = A2JCodec(spec.input_size).decode(joints_crop, evalset.rows)
    xyz = uvd_to_xyz(uvd, evalset.intrinsics)
    return float(np.nanmean(np.linalg.norm(xyz - evalset.joints_xyz, axis=-1)) * MM_PER_UNIT[spec.depth_unit])
