"""The A2J network (paper §3.1): builders, the module, its output record and helpers.

Example::

    from a2j.models import a2j_resnet50
    model = a2j_resnet50(num_joints=14, backbone_weights="imagenet")  # depth=False: 2D mode
    out = model(crop)        # crop (B, 1, 176, 176), normalised depth
    out.joints               # (B, 14, 3) as (u, v, d) in crop pixels / depth-target units
"""

from __future__ import annotations

from a2j.codec import anchor_grid
from a2j.models.a2j import (
    A2J,
    A2JOutput,
    A2JPresenceOutput,
    a2j_mobilenet_v3_large,
    a2j_resnet18,
    a2j_resnet34,
    a2j_resnet50,
    a2j_resnet101,
    aggregate,
    build_a2j,
    informative_anchors,
    load_official_checkpoint,
)
from a2j.models.config import A2JConfig
from a2j.models.weights import A2J_ResNet50_Weights

__all__ = [
    "A2J",
    "A2J_ResNet50_Weights",
    "A2JConfig",
    "A2JOutput",
    "A2JPresenceOutput",
    "a2j_resnet18",
    "a2j_resnet34",
    "a2j_resnet50",
    "a2j_resnet101",
    "a2j_mobilenet_v3_large",
    "aggregate",
    "anchor_grid",
    "build_a2j",
    "informative_anchors",
    "load_official_checkpoint",
]

