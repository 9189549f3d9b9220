"""Run a checkpoint over a whole split (what ``a2j test`` and ``a2j demo`` do).

The crop follows the checkpoint: its metadata's input size, normalisation and cube, and its
preprocessing mode ("authors" for the authors' released ``.pth`` files, whose published
numbers need their crop: clipped box, nearest resize, clamp, mean/std — spec §5).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from a2j.data.specs import DatasetSpec
from a2j.models.a2j import A2J

__all__ = ["SplitPredictions", "spec_for_checkpoint", "predict_split", "write_predictions", "FORMATS"]

# --format name -> what the file holds
FORMATS = {
    "uvd-txt": "community text: one line per frame, u v d per joint (pixels, pixels, depth unit)",
    "hands2017": "HANDS2017 submission lines: frame name<TAB>x y z per joint (camera mm)",
    "result-mat": "the authors' resultUVD .mat (ITOP: u, v pixels, depth metres)",
    "a2j-npz": "a2j's own .npz (uvd + frame names + metadata)",
}
_BY_SUFFIX = {".txt": "uvd-txt", ".mat": "result-mat", ".npz": "a2j-npz"}


def spec_for_checkpoint(spec: DatasetSpec, meta: dict[str, Any]) -> DatasetSpec:
    """The reader's spec with the crop facts the checkpoint was trained with (input size,
    mean/std, cube), so that test-time crops match training crops."""
    changes = {k: meta[k] for k in ("input_size", "mean", "std", "cube_xy", "cube_depth") if meta.get(k) is not None}
    if int(meta.get("num_joints", spec.num_joints)) != spec.num_joints:
        raise ValueError(f"checkpoint predicts {meta['num_joints']} joints but {spec.name} has {spec.num_joints}")
    if bool(meta.get("depth", not spec.is_2d)) == spec.is_2d:
        raise ValueError(f"checkpoint depth={meta.get('depth')} does not fit {spec.name} (2D: {spec.is_2d})")
    return replace(spec, **changes)


@dataclass
class SplitPredictions:
    uvd: np.ndarray              # (N, K, C) image pixels + depth in spec.depth_unit
    anchor_weights: np.ndarray | None  # (n, A, K) softmax anchor weights of the first frames (drawing)
    crops: np.ndarray            # (N, 6) crop rows
    spec: DatasetSpec
    frames: list[str]


def predict_split(
    model: A2J,
    meta: dict[str, Any],
    reader: Sequence[Any],
    *,
    batch_size: int = 32,
    num_workers: int = 0,
    device: str | torch.device = "cpu",
    keep_anchors: int = 0,
    progress: bool = True,
) -> SplitPredictions:
    """Predict every frame of ``reader`` with ``model`` (crops from the reader's priors)."""
    from tqdm import tqdm

    from a2j.data.crop import crop_to_image
    from a2j.data.dataset import A2JDataset
    from a2j.training.datamodule import FrameView

    spec = spec_for_checkpoint(reader.spec, meta)
    mode = str(meta.get("preprocessing", "a2j"))
    view = FrameView(reader, np.arange(len(reader)), spec)
    dataset = A2JDataset(view, train=False, mode=mode, prior="sample")
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers)
    model = model.to(device).eval()
    preds, crops, weights = [], [], []
    kept = 0
    with torch.inference_mode():
        for batch in tqdm(loader, desc="predict", unit="batch", disable=not progress):
            out = model(batch["image"].to(device))
            preds.append(crop_to_image(out.joints.float().cpu(), batch["crop"].double(), size=spec.input_size))
            crops.append(batch["crop"].double())
            if kept < keep_anchors:
                take = min(keep_anchors - kept, out.anchor_logits.shape[0])
                weights.append(torch.softmax(out.anchor_logits[:take].float(), dim=1).cpu())
                kept += take
    uvd = torch.cat(preds).double().numpy()
    names = list(getattr(reader, "names", [getattr(reader[i], "name", str(i)) for i in range(len(reader))]))
    return SplitPredictions(uvd, torch.cat(weights).numpy() if weights else None, torch.cat(crops).numpy(),
                            spec, names)


def resolve_format(path: str | Path, fmt: str = "auto") -> str:
    if fmt != "auto":
        if fmt not in FORMATS:
            raise ValueError(f"--format {fmt!r}: known formats are {', '.join(FORMATS)}")
        return fmt
    suffix = Path(path).suffix.lower()
    if suffix not in _BY_SUFFIX:
        raise ValueError(f"--out {path}: cannot tell the format from {suffix!r}; use .txt, .mat or .npz or --format")
    return _BY_SUFFIX[suffix]


def write_predictions(path: str | Path, preds: SplitPredictions, fmt: str = "auto") -> str:
    """Write ``preds`` atomically in ``fmt`` (auto: by suffix); returns the format used."""
    from a2j.camera import uvd_to_xyz
    from a2j.evaluation import predictions as P

    fmt = resolve_format(path, fmt)
    if fmt == "uvd-txt":
        P.write_uvd_txt(path, preds.uvd)
    elif fmt == "result-mat":
        P.write_result_uvd_mat(path, preds.uvd)
    elif fmt == "a2j-npz":
        P.write_a2j_predictions(path, preds.uvd, dataset=preds.spec, frames=preds.frames)
    else:
        if preds.spec.intrinsics is None or preds.uvd.shape[-1] != 3:
            raise ValueError(f"--format hands2017 needs 3D predictions with intrinsics; {preds.spec.name} has none")
        scale = 1000.0 if preds.spec.depth_unit == "m" else 1.0
        P.write_hands2017(path, scale * uvd_to_xyz(preds.uvd, preds.spec.intrinsics), frames=preds.frames)
    return fmt
