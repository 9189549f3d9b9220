"""The demo's figures: the success-rate curve against the baseline, and test frames with their informative anchors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from a2j.camera import uvd_to_xyz
from a2j.codec import anchor_grid
from a2j.evaluation.figures import plot_curves
from a2j.evaluation.tables import MethodResult
from a2j.fileio import write_png
from a2j.inference.draw import draw_overlay

__all__ = ["write_figures"]


def write_figures(out: Path, spec: Any, results: dict[str, dict], preds: Any, test_reader: Any, n_show: int) -> None:
    """``success_rate.png`` (demo vs baseline) and ``predictions.png`` (first test frames)."""
    plot_curves(spec, [MethodResult(name, out / "metrics.json", m) for name, m in results.items()],
                out / "success_rate.png", highlight=["A2J (demo)"])
    S = spec.input_size
    gt = np.asarray(test_reader.joints_uvd, dtype=np.float64)
    errors = np.linalg.norm(uvd_to_xyz(preds.uvd, spec.intrinsics) - uvd_to_xyz(gt, spec.intrinsics), axis=-1)
    anchors = anchor_grid(S, S).numpy().astype(np.float64)  # (A, 2) crop pixels
    tiles = []
    for i in range(min(n_show, 0 if preds.anchor_weights is None else len(preds.anchor_weights))):
        x0, y0, x1, y1, cd = preds.crops[i, :5]
        anchors_img = anchors * [(x1 - x0) / S, (y1 - y0) / S] + [x0, y0]
        uvd = preds.uvd[i]
        j = int(np.argmin(uvd[:, 1]))  # the joint highest in the image: usually a fingertip
        w = preds.anchor_weights[i][:, j]
        keep = w > 0.02  # the paper's informative anchors
        pad = 0.15 * (x1 - x0)
        err = errors[i].mean()
        tiles.append(draw_overlay(
            test_reader[i].load_depth(), uvd[:, :2], spec.skeleton, anchors_uv=anchors_img[keep],
            anchor_weights=w[keep], highlight=j, crop_box=[x0, y0, x1, y1],
            depth_range=(cd - spec.cube_depth, cd + spec.cube_depth),
            region=[x0 - pad, y0 - pad, x1 + pad, y1 + pad], out_size=360,
            label=f"frame {i}: {err:.1f} mm, anchors of {spec.joint_names[j]}"))
    if tiles:
        h = min(t.shape[0] for t in tiles)
        write_png(out / "predictions.png", cv2.hconcat([t[:h] for t in tiles]))
