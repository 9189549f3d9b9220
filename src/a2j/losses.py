"""A2J's training losses (paper §3.2, spec §3).

``A2JLoss(variant="paper")`` (default), per sample, summed over joints j and coordinates::

    inplane     = Σ_j L_τ1(Ŝ_j − T^i_j)                 (u and v terms summed)
    depth       = Σ_j L_τ2(D̂_j − T^d_j)
    surrounding = Σ_j L_τ1(Σ_a P̃_j(a) S(a) − T^i_j)     (informative anchor surrounding loss)
    total       = λ · (α · inplane + depth) + surrounding,   α = 0.5, τ1 = 1, τ2 = 3, λ = 3

with L_τ(x) = x²/(2τ) if |x| < τ else |x| − τ/2. Every returned term is then averaged over
the batch (the paper sums over joints; its batch reduction is not stated).

``A2JLoss(variant="authors")`` reproduces the authors' released training code: the same
terms but *averaged* over joints and coordinates (and the batch), and the depth term is a
plain mean |D̂_j − T^d_j| (their smooth version is computed but unused)::

    total = λ · (α · inplane + depth) + surrounding,   α = 0.5 ("spatial factor"), λ = 3

Their ITOP training behind the published 88.0 mAP corresponds to ``A2JLoss("authors", alpha=1.0,
lam=3.0)`` (its log and checkpoint name, spec §4.2; the released ITOP script says ``lam=5``).

2D mode (no depth branch, targets (B, K, 2)) drops the depth term. ``surrounding=False`` is
the paper's "no surrounding loss" ablation (Table 6).

Missing joints (mmpose's ``mask=`` convention): ``mask`` (B, K) bool marks the labelled joints.
A masked joint adds nothing to any term and is left out of every average: per sample the terms
are summed ("paper") or averaged ("authors") over its valid joints only, and the batch mean runs
over the samples with at least one valid joint. A batch without any valid joint gives 0 (with a
graph, so the step is a no-op apart from weight decay). Without a mask every joint counts.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from a2j.models.a2j import A2JOutput

__all__ = ["A2JLoss", "smooth_l_tau"]


def smooth_l_tau(x: torch.Tensor, tau: float) -> torch.Tensor:
    """L_τ(x) = x²/(2τ) if |x| < τ else |x| − τ/2, elementwise (PyTorch's smooth L1 with beta = τ)."""
    return F.smooth_l1_loss(x, torch.zeros_like(x), reduction="none", beta=tau)


class A2JLoss(nn.Module):
    """``loss(output: A2JOutput, target (B, K, 3|2), anchors (A, 2)) -> dict[str, Tensor]``.

    target: (u, v) crop pixels and, in 3D mode, the depth target T^d = μ(Z − θ); anchors: the
    model's ``anchors`` (u, v). Returns scalar tensors ``"inplane"``, ``"depth"`` (3D only),
    ``"surrounding"`` (when enabled) — unweighted, as defined in the module docstring — and
    ``"total"``, the weighted sum to back-propagate.
    """

    def __init__(
        self,
        variant: Literal["paper", "authors"] = "paper",
        *,
        surrounding: bool = True,
        alpha: float = 0.5,
        lam: float = 3.0,
        tau1: float = 1.0,
        tau2: float = 3.0,
    ) -> None:
        super().__init__()
        if variant not in ("paper", "authors"):
            raise ValueError(f"unknown A2J loss variant {variant!r}; use 'paper' or 'authors'")
        self.variant = variant
        self.surrounding = surrounding
        self.alpha = alpha
        self.lam = lam
        self.tau1 = tau1
        self.tau2 = tau2

    def _reduce(self, per_coord: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        # (B, K[, C]) and (B, K) weights -> scalar: paper sums over valid joints/coordinates, authors
        # average over them; both then average over the samples that have a valid joint.
        per_joint = per_coord if per_coord.dim() == 2 else per_coord.sum(-1)
        coords = 1 if per_coord.dim() == 2 else per_coord.shape[-1]
        count = mask.sum(1)                                   # (B,) valid joints per sample
        per_sample = (per_joint * mask).sum(1)
        if self.variant == "authors":
            per_sample = per_sample / (count.clamp(min=1) * coords)
        used = count > 0
        return (per_sample * used).sum() / used.sum().clamp(min=1)

    def forward(self, output: A2JOutput, target: torch.Tensor, anchors: torch.Tensor,
                mask: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """``mask`` (B, K) bool: False for joints without a label (see the module docstring)."""
        dtype = torch.promote_types(output.joints.dtype, torch.float32)  # float32 at least
        joints = output.joints.to(dtype)
        target = target.to(device=joints.device, dtype=dtype)
        has_depth = output.depths is not None
        if target.dim() != 3 or target.shape[:2] != joints.shape[:2] or target.shape[2] < joints.shape[2]:
            raise ValueError(
                f"A2JLoss: target shape {tuple(target.shape)} does not fit predicted joints {tuple(joints.shape)} "
                "(expected (B, K, 3) in 3D mode, (B, K, 2) in 2D mode)"
            )
        if anchors.shape != (output.anchor_logits.shape[1], 2):
            raise ValueError(
                f"A2JLoss: anchors {tuple(anchors.shape)} do not match {output.anchor_logits.shape[1]} anchors "
                "in the output (pass model.anchors_for(H, W) for the input size used)"
            )
        if mask is None:
            weight = torch.ones(joints.shape[:2], dtype=dtype, device=joints.device)
        else:
            if mask.shape != joints.shape[:2]:
                raise ValueError(f"A2JLoss: mask shape {tuple(mask.shape)} does not fit joints "
                                 f"{tuple(joints.shape[:2])}")
            weight = mask.to(device=joints.device, dtype=dtype)
        # Masked targets may hold anything (NaN included): replace them before any arithmetic.
        target = torch.where(weight[..., None] > 0, target, torch.zeros_like(target))
        gt_uv = target[..., :2]
        terms: dict[str, torch.Tensor] = {}
        terms["inplane"] = self._reduce(smooth_l_tau(joints[..., :2] - gt_uv, self.tau1), weight)
        joint_loss = self.alpha * terms["inplane"]
        if has_depth:
            diff = joints[..., 2] - target[..., 2]
            # The authors' code back-propagates a plain mean |x| for depth.
            per_joint = diff.abs() if self.variant == "authors" else smooth_l_tau(diff, self.tau2)
            terms["depth"] = self._reduce(per_joint, weight)
            joint_loss = joint_loss + terms["depth"]
        total = self.lam * joint_loss
        if self.surrounding:
            weights = F.softmax(output.anchor_logits.to(dtype), dim=1)  # (B, A, K)
            # Σ_a P̃_j(a) S(a): (B, A, K, 1) * (1, A, 1, 2) summed over A -> (B, K, 2)
            centre = (weights.unsqueeze(-1) * anchors.to(device=joints.device, dtype=dtype)[None, :, None, :]).sum(1)
            terms["surrounding"] = self._reduce(smooth_l_tau(centre - gt_uv, self.tau1), weight)
            total = total + terms["surrounding"]
        terms["total"] = total
        return terms
