"""Batch inference over a whole dataset split (what ``a2j test`` and ``a2j demo`` do).

The crop follows the checkpoint: its metadata's input size, normalisation, cube and depth-target
scale (``a2j.checkpoint.spec_from_metadata`` with the reader's spec as the frames' facts), and its
preprocessing mode ("authors" for the authors' released ``.pth`` files, whose published
numbers need their crop: clipped box, nearest resize, clamp, mean/std — spec §5). The network is
a PyTorch ``A2J`` or anything with ``run_crops`` (an ``a2j.Predictor``: exported ONNX/TorchScript too).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from a2j.camera import uvd_to_xyz
from a2j.checkpoint.metadata import preprocessing_of, spec_from_metadata
from a2j.codec import A2JCodec, joint_confidence
from a2j.data.dataset import A2JDataset
from a2j.data.specs import DatasetSpec
from a2j.data.views import FrameView
from a2j.evaluation import predictions as P
from a2j.models.a2j import A2J
from a2j.runtime.runners import build_runner

__all__ = ["SplitPredictions", "predict_split", "score_split", "score_presence", "write_predictions",
           "resolve_format", "FORMATS"]

# --format name -> what the file holds
FORMATS = {
    "uvd-txt": "community text: one line per frame, u v d per joint (pixels, pixels, depth unit)",
    "hands2017": "HANDS2017 submission lines: frame name<TAB>x y z per joint (camera mm)",
    "result-mat": "the authors' resultUVD .mat (ITOP: u, v pixels, depth metres)",
    "a2j-npz": "a2j's own .npz (uvd + frame names + metadata)",
}
_BY_SUFFIX = {".txt": "uvd-txt", ".mat": "result-mat", ".npz": "a2j-npz"}


@dataclass
class SplitPredictions:
    uvd: np.ndarray              # (N, K, C) image pixels + depth in spec.depth_unit
    anchor_weights: np.ndarray | None  # (n, A, K) softmax anchor weights of the first frames (drawing)
    crops: np.ndarray            # (N, 6) crop rows
    spec: DatasetSpec
    frames: list[str]
    confidence: np.ndarray | None = None  # (N, K) per-joint confidence (a2j.codec.joint_confidence)


def predict_split(
    model: A2J | Any,
    meta: dict[str, Any],
    reader: Sequence[Any],
    *,
    batch_size: int = 32,
    num_workers: int = 0,
    device: str | torch.device = "cpu",
    keep_anchors: int = 0,
    progress: bool = True,
    source: str | Path = "checkpoint",
    spec: DatasetSpec | None = None,
) -> SplitPredictions:
    """Predict every frame of ``reader`` (crops from the reader's priors) with ``model``: an ``A2J``
    (run by the "torch" backend on ``device``) or an object with ``run_crops(crops (B, 1, S, S)) ->
    (joints (B, K, C), weights (B, A, K), presence (B,), joint spread (B, K))`` (an ``a2j.Predictor``).
    ``spec``: the one the caller already made from ``meta`` and the reader's
    (``Predictor(..., data=reader.spec).spec``); default: made here."""
    spec = spec or spec_from_metadata(meta, data=reader.spec, source=source)
    view = FrameView(reader, np.arange(len(reader)), spec)
    dataset = A2JDataset(view, train=False, mode=preprocessing_of(meta), prior="sample")
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers)
    run = model.run_crops if hasattr(model, "run_crops") else build_runner("torch", model, meta, device=device).outputs
    codec = A2JCodec(spec.input_size)
    preds, crops, weights, confidence = [], [], [], []
    kept = 0
    for batch in tqdm(loader, desc="predict", unit="batch", disable=not progress):
        joints, w, _, spread = run(batch["image"].numpy())
        rows = batch["crop"].numpy()  # float64, as Predictor's
        preds.append(codec.decode(joints, rows))
        crops.append(rows)
        confidence.append(joint_confidence(spread))
        if kept < keep_anchors:
            take = min(keep_anchors - kept, len(w))
            weights.append(w[:take])
            kept += take
    uvd = np.concatenate(preds)
    names = list(getattr(reader, "names", [getattr(reader[i], "name", str(i)) for i in range(len(reader))]))
    return SplitPredictions(uvd, np.concatenate(weights) if weights else None, np.concatenate(crops), spec, names,
                            None if np.isnan(confidence := np.concatenate(confidence)).any() else confidence)


def score_split(preds: SplitPredictions, reader: Any) -> tuple[dict[str, Any], np.ndarray, np.ndarray] | None:
    """The protocol metrics of ``preds`` against ``reader``'s labels, and the labels (N, K, C) and
    their mask (N, K) used; None when the split has no labels. Unlabelled joints (nan in a custom
    label file) and the frames without a hand or person (``reader.present``) are left out of every
    average; ``empty_frames`` counts the latter."""
    from a2j.evaluation.protocol import evaluate

    gt = getattr(reader, "joints_uvd", None)
    if gt is None:
        return None
    gt = np.asarray(gt, dtype=np.float64)[..., : preds.uvd.shape[-1]]
    mask = np.isfinite(gt).all(axis=-1)
    present = np.asarray(getattr(reader, "present", np.ones(len(gt), dtype=bool)), dtype=bool)
    if not present.any():
        return None
    mask &= present[:, None]
    gt = np.where(mask[..., None], gt, 0.0)
    # a2j's own predictions: an implausible array is the model's failure, shown by the baseline, not a unit error
    result = evaluate(preds.spec, preds.uvd, gt, mask=None if mask.all() else mask, check_units=False,
                      confidence=preds.confidence)
    if not present.all():
        result["empty_frames"] = int((~present).sum())
    return result, gt, mask


def score_presence(predictor: Any, reader: Any, *, progress: bool = False) -> dict[str, Any]:
    """The presence figures of ``predictor`` (an ``a2j.Predictor`` of a model with a presence head) on a
    split with frames without a hand (``reader.present``), each frame cropped where the automatic
    detector looks, as ``a2j predict`` crops it (a frame where it finds nothing scores 0: no hand is
    reported): ROC AUC, the false-positive rate at 99 % and 95 % recall, and at the predictor's
    threshold with the recall there."""
    from a2j.data.priors import NoPriorError
    from a2j.evaluation.presence import fpr_at_recall, roc_auc

    present = np.asarray(reader.present, dtype=bool)
    scores = np.zeros(len(reader))
    for i in tqdm(range(len(reader)), desc="presence", unit="frame", disable=not progress):
        try:
            result = predictor.predict(reader.load_depth(i), name=reader.names[i])
        except NoPriorError:
            continue
        if result.presence is None:
            raise ValueError(f"{predictor.path}: the model has no presence head (model.presence); no score to judge")
        scores[i] = result.presence
    t = predictor.presence_threshold
    return {"frames_with_hand": int(present.sum()), "frames_without_hand": int((~present).sum()),
            "roc_auc": roc_auc(scores, present), "fpr_at_99_recall": fpr_at_recall(scores, present, 0.99),
            "fpr_at_95_recall": fpr_at_recall(scores, present, 0.95), "threshold": t,
            "fpr_at_threshold": float((scores[~present] >= t).mean()),
            "recall_at_threshold": float((scores[present] >= t).mean())}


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
    fmt = resolve_format(path, fmt)
    if fmt == "uvd-txt":
        what = "u1 v1 ... (pixels)" if preds.uvd.shape[-1] == 2 else \
            f"u1 v1 d1 ... (pixels, depth in {preds.spec.depth_unit})"
        P.write_uvd_txt(path, preds.uvd, header=f"{what}; {P.WRITTEN_BY_A2J}")
    elif fmt == "result-mat":
        P.write_result_uvd_mat(path, preds.uvd, platform=P.WRITTEN_BY_A2J)
    elif fmt == "a2j-npz":
        P.write_a2j_predictions(path, preds.uvd, dataset=preds.spec, frames=preds.frames,
                                metadata={"written_by": P.WRITTEN_BY_A2J})
    else:
        if preds.spec.intrinsics is None or preds.uvd.shape[-1] != 3:
            raise ValueError(f"--format hands2017 needs 3D predictions with intrinsics; {preds.spec.name} has none")
        scale = 1000.0 if preds.spec.depth_unit == "m" else 1.0
        P.write_hands2017(path, scale * uvd_to_xyz(preds.uvd, preds.spec.intrinsics), frames=preds.frames,
                          header=preds.spec.name != "hands2017")
    return fmt
