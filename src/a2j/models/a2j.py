"""The A2J network: trunk → three heads → anchors → aggregation (paper §3.1, spec §2).

Shapes: B batch, S crop side (H×W when not square; multiples of 16), A anchors
(= S/16 · S/16 · 16), K joints.
"""

from __future__ import annotations

import contextlib
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import torch
from torch import nn
from torchvision.models import WeightsEnum

from a2j.codec import aggregate, anchor_grid, check_input_size, informative_anchors, sum_dtype
from a2j.models.backbone import build_trunk
from a2j.models.config import A2JConfig
from a2j.models.heads import A2JHead
from a2j.models.official import read_official
from a2j.models.presence import PresenceHead
from a2j.models.state import load_state
from a2j.models.weights import resolve_a2j_weights

__all__ = [
    "A2J",
    "A2JConfig",
    "A2JOutput",
    "A2JPresenceOutput",
    "aggregate",
    "informative_anchors",
    "build_a2j",
    "from_state",
    "load_official_checkpoint",
    "a2j_resnet18",
    "a2j_resnet34",
    "a2j_resnet50",
    "a2j_resnet101",
    "a2j_mobilenet_v3_large",
]


class A2JOutput(NamedTuple):
    """What ``A2J.forward`` returns; all float32 (float64 for a float64 model), also under autocast.

    joints: (B, K, 3) as (u, v, d) — u column, v row in crop pixels, d in depth-target units;
        (B, K, 2) in 2D mode.
    anchor_logits: (B, A, K) anchor-proposal logits P_j(a) (zeros without the proposal branch).
    offsets: (B, A, K, 2) in-plane offsets O_j(a) as (u, v) crop pixels.
    depths: (B, A, K) per-anchor depth D_j(a), or None in 2D mode.
    ``presence_logit`` is None: a model with the presence head returns :class:`A2JPresenceOutput`.
    """

    joints: torch.Tensor
    anchor_logits: torch.Tensor
    offsets: torch.Tensor
    depths: torch.Tensor | None

    @property
    def presence_logit(self) -> None:
        return None


class A2JPresenceOutput(NamedTuple):
    """``A2JOutput``'s fields and ``presence_logit`` (B,): the logit that the crop holds a hand (person).
    A record of its own, so that a model without the head returns exactly the four tensors it always
    did (``torch.jit.trace`` takes tensors only)."""

    joints: torch.Tensor
    anchor_logits: torch.Tensor
    offsets: torch.Tensor
    depths: torch.Tensor | None
    presence_logit: torch.Tensor


class A2J(nn.Module):
    """A2J built from an ``A2JConfig``: ``forward(x (B, 1, H, W)) -> A2JOutput``; H, W multiples of 16
    (normally H = W = S = ``config.input_size``).

    ``anchors`` (A, 2) as (u, v) crop pixels for ``input_size`` is a non-persistent buffer; other
    input sizes work too (their anchors are built on the fly, see ``anchors_for``).

    Ablation switches (paper Table 6, fields of ``A2JConfig``): ``anchor_proposal=False`` drops the
    proposal branch (uniform anchor weights); ``shared_regression=True`` predicts offsets and depth
    with one head (ignored in 2D mode). The "no surrounding loss" switch lives in ``a2j.losses.A2JLoss``.
    ``presence=True`` (a2j's, not the paper's) adds :class:`a2j.models.presence.PresenceHead`.
    """

    anchors: torch.Tensor

    def __init__(self, config: A2JConfig, *, backbone_weights: WeightsEnum | str | None = None) -> None:
        super().__init__()
        if not isinstance(config, A2JConfig):
            raise TypeError(f"A2J(config) takes an A2JConfig, got {type(config).__name__}; see a2j.models.a2j_resnet50")
        if not config.is_resolved:
            raise ValueError(f"A2J: the config must set num_joints, depth and input_size, got {config}")
        if backbone_weights is None and config.pretrained:
            backbone_weights = "imagenet"
        config = replace(config, backbone=config.backbone.removeprefix("a2j_"),
                         shared_regression=config.shared_regression and bool(config.depth))
        check_input_size(config.input_size, config.input_size)
        self._config = config
        num_joints = config.num_joints

        self.backbone = build_trunk(config.backbone, backbone_weights)
        c3, c4 = self.backbone.out_channels
        # Offsets (and depth) on layer4, proposal on layer3.
        mid = config.head_channels
        self.offset_head = A2JHead(c4, num_joints, 3 if config.shared_regression else 2, mid_channels=mid)
        self.depth_head = (A2JHead(c4, num_joints, 1, mid_channels=mid)
                           if config.depth and not config.shared_regression else None)
        self.proposal_head = A2JHead(c3, num_joints, 1, mid_channels=mid) if config.anchor_proposal else None
        self.presence_head = PresenceHead(c4) if config.presence else None
        self.register_buffer("anchors", anchor_grid(config.input_size, config.input_size), persistent=False)

    @property
    def config(self) -> A2JConfig:
        """The network's description; ``A2J(model.config)`` rebuilds it (``pretrained`` as built)."""
        return self._config

    # Read-only shortcuts used throughout the library.
    @property
    def architecture(self) -> str:
        return self._config.backbone

    @property
    def num_joints(self) -> int:
        return self._config.num_joints

    @property
    def depth(self) -> bool:
        return bool(self._config.depth)

    @property
    def input_size(self) -> int:
        return self._config.input_size

    @property
    def anchor_proposal(self) -> bool:
        return self._config.anchor_proposal

    @property
    def shared_regression(self) -> bool:
        return self._config.shared_regression

    def anchors_for(self, height: int, width: int | None = None) -> torch.Tensor:
        """Anchors (A, 2) as (u, v) for an input of ``height``×``width`` (default square)."""
        width = height if width is None else width
        if (height, width) == (self.input_size, self.input_size):
            return self.anchors
        return anchor_grid(height, width, device=self.anchors.device)

    def forward(self, x: torch.Tensor) -> A2JOutput | A2JPresenceOutput:
        if x.dim() != 4 or x.shape[1] != 1:
            raise ValueError(f"A2J expects a depth crop batch (B, 1, H, W); got shape {tuple(x.shape)}")
        h, w = int(x.shape[2]), int(x.shape[3])
        check_input_size(h, w)
        # The ImageNet conv1 takes 3 channels: repeat the depth channel (as the authors do).
        c3, c4 = self.backbone(x.expand(-1, 3, -1, -1))

        reg = self.offset_head(c4)  # (B, A, K, 2 or 3)
        offsets = reg[..., :2]
        if self.shared_regression:
            depths = reg[..., 2]
        elif self.depth_head is not None:
            depths = self.depth_head(c4)[..., 0]
        else:
            depths = None
        if self.proposal_head is not None:
            logits = self.proposal_head(c3)[..., 0]  # (B, A, K)
        else:
            logits = offsets.new_zeros(offsets.shape[:-1])  # uniform weights after softmax

        anchors = self.anchors_for(h, w)
        # Softmax and weighted sums in float32 (at least) even under autocast: low precision sums
        # over thousands of anchors lose whole pixels.
        device_type = x.device.type
        no_autocast = (
            torch.autocast(device_type=device_type, enabled=False)
            if device_type in ("cpu", "cuda", "xpu", "mps") and torch.is_autocast_enabled(device_type)
            else contextlib.nullcontext()
        )
        with no_autocast:
            dtype = sum_dtype(logits)
            logits = logits.to(dtype)
            offsets = offsets.to(dtype)
            depths = None if depths is None else depths.to(dtype)
            joints = aggregate(anchors, logits, offsets, depths)
            if self.presence_head is not None:
                return A2JPresenceOutput(joints, logits, offsets, depths, self.presence_head(c4.to(dtype)))
        return A2JOutput(joints, logits, offsets, depths)


def from_state(config: A2JConfig, state: dict[str, torch.Tensor], source: str) -> A2J:
    """The one way a trained A2J is made: ``config`` built on the meta device (no wasted random init),
    every tensor of ``state`` loaded strictly (errors name ``source`` and the tensor); eval mode."""
    with torch.device("meta"):
        model = A2J(config)
    load_state(model, state, source)
    return model.eval()


def build_a2j(architecture: str, *, backbone_weights: WeightsEnum | str | None = None, **fields: Any) -> A2J:
    """Build an A2J by backbone name (``resnet50`` or ``a2j_resnet50``); ``fields`` as ``A2JConfig``
    (``depth`` defaults to True and ``input_size`` to 176, the paper's hand crop)."""
    fields.setdefault("input_size", 176)
    fields.setdefault("depth", True)
    return A2J(A2JConfig(backbone=architecture.removeprefix("a2j_"), **fields), backbone_weights=backbone_weights)


def _a2j(backbone: str, *, num_joints: int | None, depth: bool | None, backbone_weights: WeightsEnum | str | None,
         switches: dict[str, Any], weights: Any = None) -> A2J:
    # The one builder behind the public a2j_<backbone> functions (torchvision's pattern): the
    # arguments become an A2JConfig and the builder builds; ``weights`` (an A2J weights enum) fills
    # the dataset's fields and hands over the trained state dict.
    if weights is None:
        if num_joints is None:
            raise ValueError(f"a2j_{backbone}: pass num_joints= (the dataset's joint count) or weights=")
        config = A2JConfig(backbone=backbone, num_joints=num_joints, depth=True if depth is None else depth,
                           **{"input_size": 176, **switches})
        return A2J(config, backbone_weights=backbone_weights)
    weights = resolve_a2j_weights(backbone, weights)
    meta = weights.meta
    for name, value in (("num_joints", num_joints), ("depth", depth), ("input_size", switches.get("input_size"))):
        if value is not None and value != meta[name]:
            raise ValueError(f"{weights}: {name}={value!r} but the weights are for {name}={meta[name]!r}")
    if backbone_weights is not None:
        raise ValueError(f"{weights}: pass weights= or backbone_weights=, not both")
    config = A2JConfig(backbone=backbone, num_joints=meta["num_joints"], depth=meta["depth"],
                       **{"input_size": meta["input_size"], **switches})
    return from_state(config, weights.get_state_dict(), str(weights.path()))


def load_official_checkpoint(path: str | Path, num_joints: int, depth: bool = True, *, input_size: int = 176) -> A2J:
    """Read an authors' released ``.pth`` file into an a2j ``A2J`` in eval mode.

    ``num_joints`` and ``depth`` must match the file (e.g. NYU.pth: 14, True; K2HPD.pth: 19,
    False); ``input_size`` only sets ``model.anchors`` (176 hands, 288 bodies). The returned
    model's ``joints`` equal the authors' post-processing with (row, col) swapped to (u, v).
    """
    backbone, mapped = read_official(path, num_joints, depth)
    return from_state(A2JConfig(backbone=backbone, num_joints=num_joints, depth=depth, input_size=input_size),
                      mapped, str(path))


def a2j_resnet18(
    *, num_joints: int, depth: bool = True, backbone_weights: WeightsEnum | str | None = None, **switches: Any
) -> A2J:
    """A2J on a dilated ResNet-18 (switches: the other ``A2JConfig`` fields, e.g. input_size)."""
    return _a2j("resnet18", num_joints=num_joints, depth=depth, backbone_weights=backbone_weights, switches=switches)


def a2j_resnet34(
    *, num_joints: int, depth: bool = True, backbone_weights: WeightsEnum | str | None = None, **switches: Any
) -> A2J:
    """A2J on a dilated ResNet-34 (switches: the other ``A2JConfig`` fields, e.g. input_size)."""
    return _a2j("resnet34", num_joints=num_joints, depth=depth, backbone_weights=backbone_weights, switches=switches)


def a2j_resnet50(
    *, weights: Any = None, num_joints: int | None = None, depth: bool | None = None,
    backbone_weights: WeightsEnum | str | None = None, **switches: Any,
) -> A2J:
    """A2J on a dilated ResNet-50, the paper's model (switches: the other ``A2JConfig`` fields).

    ``weights``: one of ``a2j.models.A2J_ResNet50_Weights`` (the authors' released models, read
    from the torch hub cache), which also sets joints, depth mode and input size; the model comes
    back in eval mode. Without it, a fresh network for ``num_joints`` joints (3D unless ``depth=False``).
    """
    return _a2j("resnet50", num_joints=num_joints, depth=depth, backbone_weights=backbone_weights,
                switches=switches, weights=weights)


def a2j_resnet101(
    *, num_joints: int, depth: bool = True, backbone_weights: WeightsEnum | str | None = None, **switches: Any
) -> A2J:
    """A2J on a dilated ResNet-101 (switches: the other ``A2JConfig`` fields, e.g. input_size)."""
    return _a2j("resnet101", num_joints=num_joints, depth=depth, backbone_weights=backbone_weights, switches=switches)


def a2j_mobilenet_v3_large(
    *, num_joints: int, depth: bool = True, backbone_weights: WeightsEnum | str | None = None, **switches: Any
) -> A2J:
    """A2J on a dilated MobileNetV3-Large (output stride 16; layer split in a2j.models.backbone)."""
    return _a2j(
        "mobilenet_v3_large", num_joints=num_joints, depth=depth, backbone_weights=backbone_weights, switches=switches
    )
