"""The presence head (a2j's, not the paper's): does the crop hold a hand (person)?

``forward(c4 (B, C, h, w)) -> (B,)`` logits. The trunk's last feature map is pooled two ways —
its mean (how much of the crop looks like the model's object) and its maximum (whether some part
does) — and a two-layer perceptron of 64 hidden units reads the pair. It is trained beside A2J on
frames with and without a hand (``a2j synth --empty-frames``, ``A2JConfig.presence``, the loss
``loss.presence_weight``), as MediaPipe's hand landmark model carries a hand-presence output.
The authors' checkpoints have none: their runners report no score (NaN), never a made-up one.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["PresenceHead", "PRESENCE_HIDDEN"]

PRESENCE_HIDDEN = 64


class PresenceHead(nn.Module):
    """(B, C, h, w) features -> (B,) presence logits (sigmoid: the probability of a hand in the crop)."""

    def __init__(self, in_channels: int, hidden: int = PRESENCE_HIDDEN) -> None:
        super().__init__()
        self.fc1 = nn.Linear(2 * in_channels, hidden)
        self.relu = nn.ReLU(inplace=True)
        self.fc2 = nn.Linear(hidden, 1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        pooled = torch.cat([features.mean(dim=(2, 3)), features.amax(dim=(2, 3))], dim=1)
        return self.fc2(self.relu(self.fc1(pooled)))[:, 0]
