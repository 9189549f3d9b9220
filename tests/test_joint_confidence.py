"""Per-joint confidence: the spread of the anchors' votes (in the graph), and the metrics that judge it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from a2j.codec import aggregate, anchor_grid, joint_confidence, joint_spread
from a2j.evaluation.confidence import confidence_figures
from a2j.evaluation.protocol import evaluate


def test_spread_by_hand() -> None:
    anchors = torch.tensor([[2.0, 2.0], [6.0, 2.0], [2.0, 6.0], [6.0, 6.0]])
    logits = torch.full((1, 4, 2), -1e4, dtype=torch.float64)
    logits[0, [0, 1], :] = 0.0                            # two anchors, weight 1/2 each, for both joints
    offsets = torch.zeros(1, 4, 2, 2, dtype=torch.float64)
    # joint 0: both anchors vote for (4, 2) -> the weights spread, the votes do not -> 0
    offsets[0, 0, 0] = torch.tensor([2.0, 0.0])
    offsets[0, 1, 0] = torch.tensor([-2.0, 0.0])
    # joint 1: the votes are the anchors themselves, (2, 2) and (6, 2): 2 px either side of (4, 2)
    joints = aggregate(anchors, logits, offsets)
    spread = joint_spread(anchors, logits, offsets, joints)
    np.testing.assert_allclose(joints.numpy(), [[[4.0, 2.0], [4.0, 2.0]]], atol=1e-9)
    np.testing.assert_allclose(spread.numpy(), [[0.0, 2.0]], atol=1e-9)
    np.testing.assert_allclose(joint_confidence(np.array([0.0, 2.0, 4.0, np.nan])), [1.0, 4 / 6, 0.5, np.nan])


def test_spread_matches_a_float64_loop() -> None:
    g = torch.Generator().manual_seed(3)
    anchors = anchor_grid(32, 32, dtype=torch.float64)
    a, k = len(anchors), 3
    logits = torch.randn(2, a, k, generator=g, dtype=torch.float64) * 3
    offsets = torch.randn(2, a, k, 2, generator=g, dtype=torch.float64) * 5
    depths = torch.randn(2, a, k, generator=g, dtype=torch.float64)
    joints = aggregate(anchors, logits, offsets, depths)
    got = joint_spread(anchors, logits.float(), offsets.float(), joints.float()).numpy()
    w = np.exp(logits.numpy()) / np.exp(logits.numpy()).sum(1, keepdims=True)
    for b in range(2):
        for j in range(k):
            votes = [anchors[i].numpy() + offsets[b, i, j].numpy() for i in range(a)]
            mean = sum(w[b, i, j] * votes[i] for i in range(a))
            var = sum(w[b, i, j] * np.sum((votes[i] - mean) ** 2) for i in range(a))
            assert got[b, j] == pytest.approx(np.sqrt(var), rel=1e-4)


def test_the_graph_gives_the_spread_of_the_models_own_outputs() -> None:
    from a2j.models import a2j_resnet18
    from a2j.runtime.export import DeployedA2J, complete_outputs

    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=14, input_size=32).eval()
    crops = torch.randn(2, 1, 32, 32)
    with torch.no_grad():
        out = model(crops)
        joints, weights, spread = DeployedA2J(model)(crops)
    expected = joint_spread(model.anchors, out.anchor_logits, out.offsets, out.joints)
    torch.testing.assert_close(spread, expected)
    full = complete_outputs([joints.numpy(), weights.numpy(), spread.numpy()])
    assert np.isnan(full[2]).all() and np.array_equal(full[3], spread.numpy())   # no presence head


def test_figures_by_hand() -> None:
    error = np.arange(1.0, 21.0).reshape(10, 2)          # 20 joints, errors 1..20
    confidence = -error                                  # the least confident errs most
    f = confidence_figures(confidence, error)
    assert f["spearman"] == pytest.approx(-1.0)
    assert f["spearman_within_joint"] == pytest.approx(-1.0)
    assert f["least_confident_error"] == pytest.approx((19 + 20) / 2)    # 10 % of 20 = the two largest
    assert f["rest_error"] == pytest.approx(np.arange(1, 19).mean())
    flat = confidence_figures(np.ones_like(error), error)
    assert flat["spearman"] == 0.0


def test_figures_leave_masked_joints_out() -> None:
    error = np.arange(1.0, 21.0).reshape(10, 2)
    confidence = -error.copy()
    error[9, 1] = 1000.0                               # a joint without a label: ignored
    confidence[9, 1] = 50.0                            # ... even though it looks the most confident
    mask = np.ones_like(error, bool)
    mask[9, 1] = False
    f = confidence_figures(confidence, error, mask=mask)
    assert f["joints"] == 19
    assert f["spearman"] == pytest.approx(-1.0)
    assert f["least_confident_error"] == pytest.approx((18 + 19) / 2)
    with pytest.raises(ValueError, match="shape"):
        confidence_figures(confidence[:5], error)


def test_evaluate_reports_the_figures_in_mm() -> None:
    from a2j.camera import xyz_to_uvd
    from a2j.data.specs import get_spec

    spec = get_spec("nyu")
    rng = np.random.default_rng(0)
    gt_xyz = rng.normal([0, 0, 600], 30, size=(8, spec.num_joints, 3))
    offsets = rng.uniform(1, 30, size=(8, spec.num_joints))       # each joint moved this many mm along x
    pred_xyz = gt_xyz.copy()
    pred_xyz[..., 0] += offsets
    gt, pred = xyz_to_uvd(gt_xyz, spec.intrinsics), xyz_to_uvd(pred_xyz, spec.intrinsics)
    r = evaluate(spec, pred, gt, confidence=1.0 / offsets, check_units=False)
    conf = r["joint_confidence"]
    assert conf["spearman"] == pytest.approx(-1.0)
    worst = np.sort(offsets.ravel())[::-1][: round(0.1 * offsets.size)]
    assert conf["least_confident_error"] == pytest.approx(worst.mean(), rel=1e-6)
