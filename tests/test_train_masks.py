"""Missing joints (mmpose's mask= convention), with hand-computed values: the loss, the metrics and
the protocol leave masked joints out of every term and every average, frames without a valid joint
are skipped; custom labels mark a missing joint with nan."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from a2j.evaluation import metrics
from a2j.evaluation.protocol import evaluate
from a2j.losses import A2JLoss
from a2j.models.a2j import A2JOutput

NAN = float("nan")


def _batch():
    """One anchor at (2, 2) with zero offsets: Ŝ_j = Σ P̃ S(a) = (2, 2), D̂_j = 0 for every joint."""
    B, K = 3, 2
    anchors = torch.tensor([[2.0, 2.0]], dtype=torch.float64)
    offsets = torch.zeros(B, 1, K, 2, dtype=torch.float64, requires_grad=True)
    depths = torch.zeros(B, 1, K, dtype=torch.float64, requires_grad=True)
    logits = torch.zeros(B, 1, K, dtype=torch.float64)
    joints = torch.cat([(anchors[None, :, None] + offsets).sum(1), depths.sum(1)[..., None]], dim=-1)
    out = A2JOutput(joints, logits, offsets, depths)
    target = torch.tensor([
        [[2.5, 2.0, 2.0], [4.0, 2.0, 0.0]],   # in-plane diffs (0.5, 0), (2, 0); depth diffs 2, 0
        [[3.0, 3.0, 0.0], [NAN, NAN, NAN]],   # (1, 1), depth 0; joint 1 missing
        [[NAN, NAN, NAN], [NAN, NAN, NAN]],   # no valid joint: skipped
    ], dtype=torch.float64)
    mask = torch.tensor([[True, True], [True, False], [False, False]])
    return out, target, anchors, mask, (offsets, depths)


# L_1: 0.5 -> 0.125, 2 -> 1.5, 1 -> 0.5; L_3(2) = 4/6.
HAND = {
    # authors: means per sample over valid joints (x coordinates), then over samples 0 and 1
    "authors": {"inplane": ((0.125 + 1.5) / 4 + (0.5 + 0.5) / 2) / 2, "depth": ((2 + 0) / 2 + 0 / 1) / 2},
    # paper: sums per sample over valid joints, then the mean over samples 0 and 1
    "paper": {"inplane": ((0.125 + 1.5) + (0.5 + 0.5)) / 2, "depth": ((4 / 6) + 0) / 2},
}


@pytest.mark.parametrize("variant", ["authors", "paper"])
def test_loss_leaves_masked_joints_and_empty_frames_out(variant: str) -> None:
    out, target, anchors, mask, (offsets, depths) = _batch()
    terms = A2JLoss(variant)(out, target, anchors, mask=mask)
    want = HAND[variant]
    assert float(terms["inplane"].detach()) == pytest.approx(want["inplane"], rel=1e-12)
    assert float(terms["depth"].detach()) == pytest.approx(want["depth"], rel=1e-12)
    # the surrounding point is the anchor itself here, so its term equals the in-plane term
    assert float(terms["surrounding"].detach()) == pytest.approx(want["inplane"], rel=1e-12)
    total = want["inplane"] + 3.0 * (0.5 * want["inplane"] + want["depth"])
    assert float(terms["total"].detach()) == pytest.approx(total, rel=1e-12)
    terms["total"].backward()
    assert torch.isfinite(offsets.grad).all() and torch.isfinite(depths.grad).all()
    assert (offsets.grad[1, :, 1] == 0).all() and (offsets.grad[2] == 0).all()  # masked: no gradient
    assert (depths.grad[1, :, 1] == 0).all() and (depths.grad[2] == 0).all()


def test_loss_without_mask_counts_every_joint() -> None:
    out, target, anchors, _, _ = _batch()
    finite = torch.nan_to_num(target[:1])
    full = A2JLoss("authors")(A2JOutput(*(t[:1] for t in out[:3]), out.depths[:1]), finite, anchors)
    assert float(full["inplane"].detach()) == pytest.approx((0.125 + 1.5) / 4)


def test_metrics_with_mask_hand_computed() -> None:
    errors = np.array([[1.0, 3.0], [2.0, 100.0], [5.0, 7.0]])
    mask = np.array([[True, True], [True, False], [False, False]])
    assert metrics.mean_error(errors, mask) == pytest.approx((1 + 3 + 2) / 3)
    assert np.allclose(metrics.per_joint_error(errors, mask), [1.5, 3.0])
    # frames 0 and 1 count; their worst valid errors are 3 and 2
    assert np.allclose(metrics.success_rate(errors, [1.0, 2.0, 3.0], mask), [0.0, 0.5, 1.0])
    per_joint, mean_ap = metrics.itop_map(errors, 2.5, mask)
    assert np.allclose(per_joint, [1.0, 0.0]) and mean_ap == pytest.approx(0.5)
    per, overall = metrics.pdj(errors, np.array([10.0, 10.0, 10.0]), (0.15, 0.25), mask)
    assert np.allclose(overall, [1 / 3, 2 / 3])
    assert metrics.mean_error(errors) == pytest.approx(118 / 6)  # no mask: all six


def test_protocol_skips_frames_without_valid_joints() -> None:
    from a2j.data.specs import get_spec

    spec = get_spec("nyu")
    rng = np.random.default_rng(0)
    gt = np.column_stack([rng.uniform(200, 400, 14 * 3), rng.uniform(150, 300, 14 * 3), rng.uniform(600, 900, 14 * 3)])
    gt = gt.reshape(3, 14, 3)
    pred = gt.copy()
    pred[..., 2] += 10.0                     # 10 mm everywhere ...
    pred[1, 4, 2] += 1000.0                  # ... except a masked joint
    mask = np.ones((3, 14), bool)
    mask[1, 4] = False
    mask[2] = False                          # frame 2: nothing valid (its gt may be NaN)
    gt[2] = np.nan
    gt[1, 4] = np.nan
    # a 10 mm depth change at fixed (u, v) moves the camera point by 10 * |((u-cx)/fx, (v-cy)/fy, 1)|
    i = spec.intrinsics
    per = 10.0 * np.sqrt(((gt[..., 0] - i.cx) / i.fx) ** 2 + ((gt[..., 1] - i.cy) / i.fy) ** 2 + 1.0)
    result = evaluate(spec, pred, gt, mask=mask)
    assert result["num_frames"] == 2
    assert result["mean_error_mm"] == pytest.approx(per[mask].mean(), rel=1e-12)
    name4 = spec.joint_names[4]
    assert result["per_joint_error_mm"][name4] == pytest.approx(per[0, 4], rel=1e-12)  # frame 1's is masked
    worst = max(per[0].max(), per[1][mask[1]].max())
    assert result["success_rate"][str(int(np.ceil(worst)))] == 1.0
    assert result["success_rate"]["9"] == 0.0  # every valid error is >= 10 mm


def _custom(root, lines):
    (root / "depth").mkdir(parents=True)
    meta = {"kind": "hand", "depth_unit": "mm", "intrinsics": [100, 100, 32, 24], "joint_names": ["a", "b"],
            "image_size": [64, 48]}
    (root / "meta.json").write_text(json.dumps(meta))
    for i in range(len(lines)):
        np.save(root / "depth" / f"f{i}.npy", np.full((48, 64), 500.0, np.float32))
    (root / "train.txt").write_text("\n".join(f"depth/f{i}.npy {line}" for i, line in enumerate(lines)) + "\n")
    return root


def test_custom_labels_mark_missing_joints_with_nan(tmp_path) -> None:
    from a2j.data.dataset import A2JDataset
    from a2j.data.readers import open_dataset

    root = _custom(tmp_path / "c", ["30 20 500 nan 25 510", "31 21 505 33 26 512"])
    reader = open_dataset("custom", root, "train")
    assert np.isnan(reader.joints_uvd[0, 1]).all()  # one nan: the whole joint is missing
    item = A2JDataset(reader, train=False, prior="sample")[0]
    assert item["valid"].tolist() == [True, False]
    assert torch.isfinite(item["target"]).all()
    # label priors leave the missing joint out: the centre is joint 0 itself
    assert np.allclose(reader.centers[0], [30, 20, 500])


def test_custom_labels_refuse_infinity(tmp_path) -> None:
    from a2j.data.readers import open_dataset

    root = _custom(tmp_path / "c", ["30 20 500 31 25 510", "31 21 inf 33 26 512"])
    with pytest.raises(ValueError, match=r"train\.txt, line 2: joint 0 has an infinite value"):
        open_dataset("custom", root, "train")
