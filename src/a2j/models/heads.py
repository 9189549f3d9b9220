"""The one head class used for A2J's three branches (paper §3.1, spec §2).

4 × [3×3 conv of ``A2JConfig.head_channels`` channels (the paper: 256) with bias, BatchNorm, ReLU]
keeping the spatial size, then a 3×3 output conv with ``16 · K · V`` channels (16 anchors per
cell, K joints, V values per anchor and joint): V = 2 in-plane offsets, V = 1 depth or
anchor-proposal logit, V = 3 for the shared offset+depth ablation. Layer names (conv1..conv4,
bn1..bn4, output) follow the authors' so their checkpoints map by a prefix rename.

Output channel layout: ``c = (a · K + j) · V + t`` (a in-cell anchor, j joint, t value).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from a2j.codec import ANCHORS_PER_CELL

__all__ = ["A2JHead"]


class A2JHead(nn.Module):
    """``forward(x (B, C, H, W)) -> (B, H·W·16, K, V)`` in a2j's anchor flattening (see anchors.py)."""

    def __init__(
        self,
        in_channels: int,
        num_joints: int,
        values: int,
        *,
        mid_channels: int = 256,
        anchors_per_cell: int = ANCHORS_PER_CELL,
    ) -> None:
        super().__init__()
        self.num_joints = num_joints
        self.values = values
        self.anchors_per_cell = anchors_per_cell
        channels = [in_channels] + [mid_channels] * 4
        for i in range(4):
            self.add_module(f"conv{i + 1}", nn.Conv2d(channels[i], mid_channels, 3, padding=1, bias=True))
            self.add_module(f"bn{i + 1}", nn.BatchNorm2d(mid_channels))
        self.relu = nn.ReLU(inplace=True)
        self.output = nn.Conv2d(mid_channels, anchors_per_cell * num_joints * values, 3, padding=1)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """The authors' initialisation (spec §4.2, their ``model.py``; the paper is silent): Xavier-normal
        weights on every convolution, the output included, PyTorch's default uniform bias
        U(±1/√fan_in), BatchNorm weight 1 and bias 0."""
        for i in range(1, 5):
            self._xavier(getattr(self, f"conv{i}"))
            getattr(self, f"bn{i}").reset_parameters()
        self._xavier(self.output)

    @staticmethod
    def _xavier(conv: nn.Conv2d) -> None:
        nn.init.xavier_normal_(conv.weight)
        bound = 1.0 / math.sqrt(conv.in_channels * conv.kernel_size[0] * conv.kernel_size[1])
        nn.init.uniform_(conv.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i in range(1, 5):
            x = self.relu(getattr(self, f"bn{i}")(getattr(self, f"conv{i}")(x)))
        out = self.output(x)
        b, _, h, w = out.shape
        # (B, 16·K·V, H, W) -> (B, 16, K, V, H, W)
        out = out.view(b, self.anchors_per_cell, self.num_joints, self.values, h, w)
        # (B, 16, K, V, H, W) -> (B, H, W, 16, K, V) -> (B, H·W·16, K, V)
        return out.permute(0, 4, 5, 1, 2, 3).reshape(b, h * w * self.anchors_per_cell, self.num_joints, self.values)
