"""Per-dataset evaluation protocols (A2J.md §7), driven by the dataset's spec.

- 3D datasets (hands, ITOP): u, v, d -> camera x, y, z with the dataset's intrinsics, then
  Euclidean error in mm: mean, per joint, success rate over the per-frame maximum error;
  where the spec has ``map_threshold_mm`` (ITOP) also the per-joint / per-pair / mean AP.
- 2D datasets (K2HPD): pixel error, and PDJ with the spec's torso definition.

:func:`evaluate` returns a JSON-ready dict (string keys, plain floats); all rates are fractions.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from a2j.camera import uvd_to_xyz, xyz_to_uvd
from a2j.data.specs import MM_PER_UNIT, DatasetSpec, get_spec
from a2j.evaluation import metrics
from a2j.evaluation.confidence import confidence_figures
from a2j.evaluation.predictions import MAX_COORDINATE, Keypoints, read_keypoints, written_by_a2j

__all__ = ["evaluate", "evaluate_files", "load_uvd", "align", "check_plausible"]

# A whole file whose median depth lies outside these bounds is in the wrong unit.
_PLAUSIBLE_DEPTH = {"mm": (50.0, 10000.0), "m": (0.05, 10.0)}
# Pixel coordinates are almost never negative; camera x, y of a moving subject often are.
_MAX_NEGATIVE_PIXEL_FRACTION = 0.05


def _threshold_key(t: float) -> str:
    return f"{t:g}"


def _ratio_key(r: float) -> str:
    return f"{r:.2f}"


def _spec(dataset: str | DatasetSpec) -> DatasetSpec:
    # A spec object is accepted too: custom datasets (meta.json) are not in DATASETS.
    return dataset if isinstance(dataset, DatasetSpec) else get_spec(dataset)


def evaluate(
    dataset: str | DatasetSpec, pred_uvd: np.ndarray, gt_uvd: np.ndarray, *, check_units: bool = True,
    mask: np.ndarray | None = None, confidence: np.ndarray | None = None,
) -> dict[str, Any]:
    """Evaluate predictions against ground truth with the dataset's protocol.

    ``pred_uvd``, ``gt_uvd`` (N, K, 3): u, v image pixels and d in ``spec.depth_unit``; (N, K, 2)
    (or 3, d ignored) for 2D datasets. Returns the metric dict that ``a2j evaluate --json`` writes:
    ``mean_error_mm``, ``per_joint_error_mm`` (joint name -> mm), ``success_rate`` ("t" mm ->
    fraction); ITOP adds ``map``, ``per_joint_map``, ``per_group_map``; K2HPD has
    ``mean_error_px``, ``per_joint_error_px``, ``pdj`` ("0.05" -> fraction) and ``pdj_average``.
    Raises ValueError on wrong shapes, non-finite values or (unless ``check_units=False``, e.g. for
    an untrained model's validation) on depth in the wrong unit / u, v that are not pixels.
    ``mask`` (N, K) bool: joints without ground truth (False; their values are ignored, NaN
    allowed) are left out of every metric, frames without a valid joint are skipped.
    ``confidence`` (N, K): a per-joint confidence, judged against the errors
    (:func:`a2j.evaluation.confidence.confidence_figures`) as ``joint_confidence``.
    """
    spec = _spec(dataset)
    pred = _checked(spec, pred_uvd, "predictions")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        gt_values = np.asarray(gt_uvd, dtype=np.float64)
        if mask.shape != pred.shape[:2] or gt_values.shape != pred.shape:
            raise ValueError(f"mask {mask.shape} / ground truth {gt_values.shape} do not fit predictions {pred.shape}")
        keep = mask.any(axis=1)  # frames without any valid joint are skipped
        pred, mask = pred[keep], mask[keep]
        confidence = None if confidence is None else np.asarray(confidence)[keep]
        gt_uvd = np.where(mask[..., None], gt_values[keep], pred)  # masked entries: never counted
    gt = _checked(spec, gt_uvd, "ground truth")
    if len(pred) != len(gt):
        raise ValueError(f"predictions have {len(pred)} frames but the ground truth has {len(gt)}")
    for values, label in ((gt, "ground truth"), (pred, "predictions")) if check_units else ():
        check_plausible(spec, values, lambda i, label=label: f"{label} frame {i} (0-based)")
    names = spec.joint_names
    result: dict[str, Any] = {"dataset": spec.name, "num_frames": len(gt), "num_joints": spec.num_joints}

    if spec.intrinsics is None:  # 2D: errors in pixels, PDJ
        errors = metrics.joint_errors(pred[..., :2], gt[..., :2])
        result["mean_error_px"] = metrics.mean_error(errors, mask)
        result["per_joint_error_px"] = dict(zip(names, map(float, metrics.per_joint_error(errors, mask)),
                                                strict=True))
        if confidence is not None:
            result["joint_confidence"] = confidence_figures(confidence, errors, mask=mask)
        if spec.pdj_torso is not None:
            torso = metrics.torso_diameter(gt[..., :2], *spec.pdj_torso)
            pmask = mask
            if mask is not None:  # a frame whose torso joints are missing has no torso diameter
                torso_ok = mask[:, [*spec.pdj_torso[0], *spec.pdj_torso[1]]].all(axis=1)
                pmask = mask & torso_ok[:, None]
            _, overall = metrics.pdj(errors, torso, metrics.PDJ_RATIOS, pmask)
            result["pdj"] = {_ratio_key(r): float(v) for r, v in zip(metrics.PDJ_RATIOS, overall, strict=True)}
            result["pdj_average"] = float(np.mean(overall))
        return result

    scale = MM_PER_UNIT[spec.depth_unit]
    errors = scale * metrics.joint_errors(uvd_to_xyz(pred, spec.intrinsics), uvd_to_xyz(gt, spec.intrinsics))
    result["mean_error_mm"] = metrics.mean_error(errors, mask)
    result["per_joint_error_mm"] = dict(zip(names, map(float, metrics.per_joint_error(errors, mask)), strict=True))
    if confidence is not None:
        result["joint_confidence"] = confidence_figures(confidence, errors, mask=mask)
    rates = metrics.success_rate(errors, metrics.SUCCESS_THRESHOLDS_MM, mask)
    result["success_rate"] = {
        _threshold_key(t): float(r) for t, r in zip(metrics.SUCCESS_THRESHOLDS_MM, rates, strict=True)
    }
    if spec.map_threshold_mm is not None:
        per_joint, mean_ap = metrics.itop_map(errors, spec.map_threshold_mm, mask)
        result["map"] = mean_ap
        result["per_joint_map"] = dict(zip(names, map(float, per_joint), strict=True))
        if spec.joint_groups:
            result["per_group_map"] = metrics.group_mean(per_joint, spec.joint_groups)
    return result


def _checked(spec: DatasetSpec, values: np.ndarray, label: str) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    dims = (2, 3) if spec.is_2d else (3,)
    if values.ndim != 3 or values.shape[1] != spec.num_joints or values.shape[2] not in dims:
        want = f"(N, {spec.num_joints}, {' or '.join(map(str, dims))})"
        raise ValueError(f"{label}: shape {values.shape} does not fit {spec.name}, expected {want}")
    bad = ~np.isfinite(values) | (np.abs(values) > MAX_COORDINATE)
    if bad.any():
        i, k, c = np.argwhere(bad)[0]
        joint = f"joint {k} ({spec.joint_names[k]})"
        what = "is not finite" if not np.isfinite(values[i, k, c]) else \
            f"is {values[i, k, c]:g}, beyond {MAX_COORDINATE:g} (an overflow, not a coordinate)"
        raise ValueError(f"{label}: frame {i} (0-based), {joint}, coordinate {c} {what}")
    return values


def check_plausible(spec: DatasetSpec, uvd: np.ndarray, where: Callable[[int], str]) -> None:
    """Refuse a whole array whose depth is in the wrong unit or whose u, v are not pixels.

    ``uvd`` (N, K, C); ``where(i)`` names frame ``i`` (file and line) in the error message.
    Single bad frames are legitimate predictions; only the file-level median decides.
    """
    if uvd.shape[-1] == 3 and spec.depth_unit in _PLAUSIBLE_DEPTH:
        lo, hi = _PLAUSIBLE_DEPTH[spec.depth_unit]
        median = float(np.median(uvd[..., 2]))
        if not lo <= median <= hi:
            frame_median = np.median(uvd[..., 2], axis=1)
            first = int(np.argmax((frame_median < lo) | (frame_median > hi)))
            guess = next((u for u, (a, b) in _PLAUSIBLE_DEPTH.items() if a <= median <= b), None)
            looks = f"look like {'metres' if guess == 'm' else 'millimetres'}" if guess else "are implausible"
            unit = {"mm": "millimetres", "m": "metres"}[spec.depth_unit]
            raise ValueError(
                f"{where(first)}: depth values {looks} (median {median:.4g} over the file, {frame_median[first]:.4g} "
                f"on this frame); {spec.name} expects {unit}"
            )
    width, height = spec.image_size
    negative = (uvd[..., 0] < 0) | (uvd[..., 1] < 0)
    med_u, med_v = float(np.median(uvd[..., 0])), float(np.median(uvd[..., 1]))
    if negative.mean() > _MAX_NEGATIVE_PIXEL_FRACTION or not (0 <= med_u <= width and 0 <= med_v <= height):
        first = int(np.argmax(negative.any(axis=1))) if negative.any() else 0
        raise ValueError(
            f"{where(first)}: u, v do not look like pixel coordinates of a {width}x{height} {spec.name} image "
            f"({100 * negative.mean():.1f}% negative, median u {med_u:.4g}, v {med_v:.4g}); "
            "camera coordinates (x, y, z) given where u, v, d is expected?"
        )


def _guess_coords(values: np.ndarray) -> str:
    if values.shape[-1] == 2:
        return "uv"
    negative = (values[..., 0] < 0) | (values[..., 1] < 0)
    return "xyz" if negative.mean() > _MAX_NEGATIVE_PIXEL_FRACTION else "uvd"


# Datasets whose "frame name + numbers" lines are camera x, y, z (the HANDS2017 challenge's format); for
# every other dataset such lines are u, v, d, as ICVL's and the custom layout's labels are.
_NAMED_LINES_XYZ = ("hands2017",)


def load_uvd(dataset: str | DatasetSpec, path: str | Path, coords: str = "auto", *,
             check_units: bool = True) -> Keypoints:
    """Read a prediction / ground-truth file for ``dataset`` and return it as image u, v (+ d).

    ``coords``: "auto" (what the file states; for the authors' ``keypoints3D`` decided from the
    values), or "uvd" / "xyz" / "uv" to override. Camera coordinates are projected with the
    dataset's intrinsics. Checks joint count, finiteness and units, naming the file and line; the unit
    check is skipped with ``check_units=False`` and for a file a2j wrote (``written_by_a2j``: a model's
    predictions are scored as it made them, as ``a2j test`` scored them).
    """
    spec = _spec(dataset)
    dims = (2, 3) if spec.is_2d else (3,)
    # Files may hold all joints of the labels (NYU: 36); the protocol's K are selected by the spec.
    full = len(spec.all_joint_names) if spec.joint_subset else None
    kp = read_keypoints(path, num_joints=(spec.num_joints, full) if full else spec.num_joints, dims=dims)
    if kp.metadata.get("dataset") not in (None, spec.name):
        raise ValueError(f"{kp.path}: metadata field 'dataset' is {kp.metadata['dataset']!r}, not {spec.name!r}")
    if full and kp.values.shape[1] == full:
        kp.values = kp.values[:, list(spec.joint_subset)]
    if kp.values.shape[1] != spec.num_joints:
        raise ValueError(f"{kp.path}: {kp.values.shape[1]} joints per frame; {spec.name} has {spec.num_joints}")
    if coords != "auto":
        if coords not in ("uvd", "xyz", "uv"):
            raise ValueError(f"coordinates must be auto, uvd, xyz or uv, got {coords!r}")
        kp.coords = coords
    elif kp.metadata.get("named_lines") and kp.metadata.get("stated_coords") is None:
        # "frame name + 3 numbers per joint" is HANDS2017's camera-space format, and the label format of
        # ICVL and the custom layout (u, v, d): one way per dataset, for predictions and labels alike
        kp.coords = "xyz" if spec.name in _NAMED_LINES_XYZ else "uvd"
    elif kp.coords is None:
        kp.coords = _guess_coords(kp.values)
    if len(kp.coords) != kp.values.shape[-1]:
        raise ValueError(f"{kp.path}: {kp.values.shape[-1]} numbers per joint cannot be {kp.coords!r} coordinates")
    if kp.coords == "xyz":
        if spec.intrinsics is None:
            raise ValueError(f"{kp.path}: camera coordinates given, but {spec.name} is a 2D dataset without intrinsics")
        z = kp.values[..., 2]
        if (z <= 0).any():
            i = int(np.argmax((z <= 0).any(axis=1)))
            raise ValueError(f"{kp.where(i)}: camera z <= 0 cannot be projected to pixels")
        kp.values = xyz_to_uvd(kp.values, spec.intrinsics)
        kp.coords = "uvd"
    if kp.coords == "uv" and not spec.is_2d:
        raise ValueError(f"{kp.path}: only u, v per joint, but {spec.name} is evaluated in 3D (needs u, v, d)")
    if check_units and not written_by_a2j(kp.path):
        check_plausible(spec, kp.values, kp.where)
    return kp


def align(pred: Keypoints, gt: Keypoints) -> np.ndarray:
    """Prediction values (N, K, C) in the order of the ground truth's frames.

    Predictions for all frames of an ITOP labels file are reduced to its valid frames; files that
    both name their frames are matched by name; otherwise the counts must agree exactly.
    """
    values, frames = pred.values, pred.frames
    if gt.valid is not None and len(pred) == len(gt.valid) != len(gt):
        values = values[gt.valid]
        frames = [f for f, ok in zip(frames, gt.valid, strict=True) if ok] if frames is not None else None
    if frames is not None and gt.frames is not None and frames != gt.frames:
        index = {f: i for i, f in enumerate(frames)}
        if not any(f in index for f in gt.frames):  # e.g. "frame/images/x.png" against "x.png"
            index = {Path(f).name: i for i, f in enumerate(frames)}
            wanted = [Path(f).name for f in gt.frames]
        else:
            wanted = gt.frames
        missing = [j for j, f in enumerate(wanted) if f not in index]
        if missing:
            raise ValueError(
                f"{pred.path}: no prediction for {len(missing)} ground-truth frame(s), first {gt.frames[missing[0]]!r} "
                f"({gt.where(missing[0])})"
            )
        return values[[index[f] for f in wanted]]
    if len(values) != len(gt):
        n = min(len(values), len(gt))
        longer = gt if len(gt) > len(values) else pred
        raise ValueError(
            f"{pred.path} has {len(values)} frames but {gt.path} has {len(gt)}; "
            f"the first frame without a counterpart is {longer.where(n)}"
        )
    return values


def evaluate_files(
    dataset: str | DatasetSpec,
    pred_path: str | Path,
    gt_path: str | Path,
    *,
    pred_coords: str = "auto",
    gt_coords: str = "auto",
    check_units: bool = True,
) -> dict[str, Any]:
    """Read both files (any supported format), align their frames and :func:`evaluate`. ``check_units``:
    the predictions' unit check (``a2j evaluate --no-unit-check``); the ground truth's always runs."""
    gt = load_uvd(dataset, gt_path, gt_coords)
    pred = load_uvd(dataset, pred_path, pred_coords, check_units=check_units)
    return evaluate(dataset, align(pred, gt), gt.values, check_units=False)  # both checked as they were read
