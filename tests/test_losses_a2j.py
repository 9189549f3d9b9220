"""A2J losses against hand-computed numbers (paper §3.2, spec §3).

Fixture, one joint: anchors S = (0, 0), (4, 0); logits (0, ln 3) → P̃ = (1/4, 3/4);
offsets (1, 2), (−2, 0.5) → S + O = (1, 2), (2, 0.5) → Ŝ = (1.75, 0.875);
depths (10, 2) → D̂ = 4; Σ P̃ S = (3, 0).

Sample "off", target (1, 0.6, 0):  Ŝ − T = (0.75, 0.275): L_1 = 0.28125 + 0.0378125 = 0.3190625;
  D̂ − T = 4 ≥ 3: L_3 = 4 − 1.5 = 2.5; plain |x| = 4;
  Σ P̃ S − T = (2, −0.6): L_1 = 1.5 + 0.18 = 1.68.
Sample "hit", target (1.75, 0.875, 4): in-plane 0, depth 0;
  Σ P̃ S − T = (1.25, −0.875): L_1 = 0.75 + 0.3828125 = 1.1328125.
"""

from __future__ import annotations

import math

import pytest
import torch

from a2j.losses import A2JLoss, smooth_l_tau
from a2j.models import A2JOutput

ANCHORS = torch.tensor([[0.0, 0.0], [4.0, 0.0]])
OFF = [1.0, 0.6, 0.0]
HIT = [1.75, 0.875, 4.0]


def _output(b: int, k: int, depth: bool = True) -> A2JOutput:
    logits = torch.tensor([0.0, math.log(3.0)]).view(1, 2, 1).expand(b, 2, k).clone()
    offsets = torch.tensor([[1.0, 2.0], [-2.0, 0.5]]).view(1, 2, 1, 2).expand(b, 2, k, 2).clone()
    depths = torch.tensor([10.0, 2.0]).view(1, 2, 1).expand(b, 2, k).clone()
    joints = torch.tensor(HIT if depth else HIT[:2]).expand(b, k, 3 if depth else 2).clone()
    return A2JOutput(joints, logits, offsets, depths if depth else None)


def _values(terms: dict) -> dict:
    return {k: pytest.approx(v.item(), rel=1e-6, abs=1e-6) for k, v in terms.items()}


def test_l_tau_definition() -> None:
    x = torch.tensor([0.5, -0.5, 1.0, 2.0, -2.9, 3.0, 4.0])
    assert smooth_l_tau(x, 1.0).tolist() == pytest.approx([0.125, 0.125, 0.5, 1.5, 2.4, 2.5, 3.5])
    assert smooth_l_tau(x, 3.0).tolist() == pytest.approx([0.25 / 6, 0.25 / 6, 1 / 6, 4 / 6, 2.9**2 / 6, 1.5, 2.5])


def test_paper_loss_one_sample() -> None:
    terms = A2JLoss()(_output(1, 1), torch.tensor([[OFF]]), ANCHORS)
    # total = 3 · (0.5 · 0.3190625 + 2.5) + 1.68
    assert _values(terms) == {"inplane": 0.3190625, "depth": 2.5, "surrounding": 1.68, "total": 9.65859375}


def test_paper_loss_averages_the_batch() -> None:
    terms = A2JLoss("paper")(_output(2, 1), torch.tensor([[OFF], [HIT]]), ANCHORS)
    # in-plane (0.3190625 + 0)/2, depth (2.5 + 0)/2, surrounding (1.68 + 1.1328125)/2
    # total = 3 · (0.5 · 0.15953125 + 1.25) + 1.40640625
    assert _values(terms) == {"inplane": 0.15953125, "depth": 1.25, "surrounding": 1.40640625,
                              "total": 5.395703125}


def test_paper_loss_sums_over_joints() -> None:
    terms = A2JLoss("paper")(_output(1, 2), torch.tensor([[OFF, HIT]]), ANCHORS)
    # total = 3 · (0.5 · 0.3190625 + 2.5) + (1.68 + 1.1328125)
    assert _values(terms) == {"inplane": 0.3190625, "depth": 2.5, "surrounding": 2.8128125, "total": 10.79140625}


def test_authors_loss_averages_joints_and_coordinates() -> None:
    one = A2JLoss("authors")(_output(1, 1), torch.tensor([[OFF]]), ANCHORS)
    # in-plane 0.3190625/2, depth |4| (plain), surrounding 1.68/2; total = 3 · (0.5 · 0.15953125 + 4) + 0.84
    assert _values(one) == {"inplane": 0.15953125, "depth": 4.0, "surrounding": 0.84, "total": 13.079296875}
    two = A2JLoss("authors")(_output(1, 2), torch.tensor([[OFF, HIT]]), ANCHORS)
    # in-plane 0.3190625/4, depth (4 + 0)/2, surrounding 2.8128125/4
    # total = 3 · (0.5 · 0.079765625 + 2) + 0.703203125
    assert _values(two) == {"inplane": 0.079765625, "depth": 2.0, "surrounding": 0.703203125,
                            "total": 6.8228515625}


def test_authors_itop_weights() -> None:
    terms = A2JLoss("authors", alpha=1.0, lam=5.0)(_output(1, 1), torch.tensor([[OFF]]), ANCHORS)
    assert terms["total"].item() == pytest.approx(5 * (0.15953125 + 4.0) + 0.84)


def test_no_surrounding_ablation() -> None:
    terms = A2JLoss(surrounding=False)(_output(1, 1), torch.tensor([[OFF]]), ANCHORS)
    assert "surrounding" not in terms
    assert terms["total"].item() == pytest.approx(3 * (0.5 * 0.3190625 + 2.5))


def test_2d_mode() -> None:
    terms = A2JLoss()(_output(1, 1, depth=False), torch.tensor([[OFF[:2]]]), ANCHORS)
    assert set(terms) == {"inplane", "surrounding", "total"}
    assert terms["total"].item() == pytest.approx(3 * 0.5 * 0.3190625 + 1.68)


def test_gradient_reaches_logits_offsets_and_depths() -> None:
    out = _output(1, 1)
    out = A2JOutput(out.joints, out.anchor_logits.requires_grad_(), out.offsets.requires_grad_(),
                    out.depths.requires_grad_())
    # recompute joints from the leaves so the in-plane and depth terms see them
    w = torch.softmax(out.anchor_logits, 1)
    joints = torch.cat([(w[..., None] * (ANCHORS[None, :, None] + out.offsets)).sum(1),
                        (w * out.depths).sum(1, keepdim=True).transpose(1, 2)], -1)
    torch.testing.assert_close(joints, torch.tensor([[HIT]]))
    A2JLoss()(out._replace(joints=joints), torch.tensor([[OFF]]), ANCHORS)["total"].backward()
    # d total / d depth_a = λ · dL_3/dx · P̃_a = 3 · 1 · (1/4, 3/4)
    assert out.depths.grad.view(-1).tolist() == pytest.approx([0.75, 2.25])
    assert out.anchor_logits.grad.abs().sum() > 0 and out.offsets.grad.abs().sum() > 0


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match="target shape"):
        A2JLoss()(_output(1, 1), torch.tensor([[OFF[:2]]]), ANCHORS)  # 3D model, 2D target
    with pytest.raises(ValueError, match="anchors"):
        A2JLoss()(_output(1, 1), torch.tensor([[OFF]]), ANCHORS[:1])
    with pytest.raises(ValueError, match="variant"):
        A2JLoss("fancy")


@pytest.mark.parametrize("variant, scale", [("paper", 1.0), ("authors", 0.5)])
def test_surrounding_loss_trains_the_anchor_weights(variant: str, scale: float) -> None:
    """Paper eq. (3): loss2 depends on the network only through P̃ = softmax(P), which is not
    detached (else loss2 would have no gradient at all). By hand, fixture "off", one joint:
    Σ P̃ S − T = (2, −0.6); dL_1/dx = (1, −0.6); d(Σ P̃ S)_u / dP_a = P̃_a (S_u(a) − 3) = (−0.75, 0.75),
    d(Σ P̃ S)_v / dP_a = 0 (both anchors at v = 0). "authors" averages the two coordinates: × 0.5."""
    out = _output(1, 1)
    logits = out.anchor_logits.requires_grad_()
    terms = A2JLoss(variant)(out, torch.tensor([[OFF]]), ANCHORS)
    (grad,) = torch.autograd.grad(terms["surrounding"], logits)
    assert grad.view(-1).tolist() == pytest.approx([-0.75 * scale, 0.75 * scale])
    # the joint terms use the fixture's fixed joints: all of the logits' gradient here is loss2's
    (grad_total,) = torch.autograd.grad(A2JLoss(variant)(out, torch.tensor([[OFF]]), ANCHORS)["total"], logits)
    torch.testing.assert_close(grad_total, grad)
