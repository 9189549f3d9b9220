"""ResNet and MobileNetV3 trunks for A2J (paper §3.1, spec §2).

conv1…layer3 form the *common trunk* (output stride 16); layer4 is the *regression trunk*
with its stride changed from 2 to 1 and dilation 2, so its output also has stride 16.

- ResNet-50/101 (Bottleneck): torchvision's ``replace_stride_with_dilation=[False, False, True]``
  (first layer4 block stride 1 undilated, the others dilation 2 in their 3×3 conv).
- ResNet-18/34 (BasicBlock): torchvision refuses dilation there, so the first layer4 block is
  set to stride 1 (undilated) and only the second 3×3 conv of every later block is dilated,
  as in the authors' code.

MobileNetV3-Large (a mobile trunk, as the NVIDIA A2J fork and HigherA2J-Mobile ship): torchvision's
``mobilenet_v3_large(dilated=True)``, which sets the last stride-2 stage (``features[13]``, 112 → 160
channels) to stride 1 and dilates ``features[13:16]`` by 2, so the whole net has output stride 16.
The split mirrors ResNet's layer3 / layer4:

- common trunk = ``features[0:13]``: everything up to the last stage at stride 16 in the undilated
  net (the 112-channel ``features[12]``), like ResNet's layer3; the proposal head reads it (C3 = 112);
- regression trunk = ``features[13:17]``: the three dilated 160-channel blocks and the final 1×1 conv
  (960 channels, hardswish), like ResNet's dilated layer4; the offset / depth heads read it (C4 = 960).
  The classifier (avgpool, linear layers) is dropped. Depth is repeated to 3 channels as for ResNets.
  Its BatchNorms get momentum 0.1, as the ResNets' (torchvision's 0.01 lags in A2J's short runs).

ImageNet initialisation goes through torchvision's weights enums; when the download fails
(offline machine) the error says which file to fetch and where to put it.
"""

from __future__ import annotations

import os
import urllib.parse
from typing import Any, NamedTuple

import torch
from torch import nn
from torchvision import models as tvm
from torchvision.models import WeightsEnum

__all__ = [
    "ResNetTrunk", "MobileNetV3Trunk", "BACKBONES", "Backbone", "resolve_weights", "fetch_imagenet", "build_trunk",
]


class Backbone(NamedTuple):
    builder: Any                    # torchvision builder
    weights: type[WeightsEnum]      # its ImageNet weights enum
    kind: str                       # "bottleneck" | "basic" (ResNet block type) | "mobilenet_v3"


BACKBONES: dict[str, Backbone] = {
    "resnet18": Backbone(tvm.resnet18, tvm.ResNet18_Weights, "basic"),
    "resnet34": Backbone(tvm.resnet34, tvm.ResNet34_Weights, "basic"),
    "resnet50": Backbone(tvm.resnet50, tvm.ResNet50_Weights, "bottleneck"),
    "resnet101": Backbone(tvm.resnet101, tvm.ResNet101_Weights, "bottleneck"),
    "mobilenet_v3_large": Backbone(tvm.mobilenet_v3_large, tvm.MobileNet_V3_Large_Weights, "mobilenet_v3"),
}

# features[:_MOBILENET_SPLIT] is the common trunk, the rest the regression trunk (module docstring).
_MOBILENET_SPLIT = 13


class ResNetTrunk(nn.Module):
    """A torchvision ResNet without avgpool/fc, returning the layer3 and layer4 maps.

    ``forward(x (B, 3, S, S)) -> (c3 (B, C3, S/16, S/16), c4 (B, C4, S/16, S/16))``.
    Module names match torchvision's (``conv1``, ``bn1``, ``layer1``…), so ImageNet state dicts
    load directly once ``fc.*`` is dropped.
    """

    def __init__(self, resnet: tvm.ResNet) -> None:
        super().__init__()
        self.conv1 = resnet.conv1
        self.bn1 = resnet.bn1
        self.relu = resnet.relu
        self.maxpool = resnet.maxpool
        self.layer1 = resnet.layer1
        self.layer2 = resnet.layer2
        self.layer3 = resnet.layer3
        self.layer4 = resnet.layer4
        self.out_channels = (_block_out(resnet.layer3), _block_out(resnet.layer4))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        c3 = self.layer3(self.layer2(self.layer1(x)))
        return c3, self.layer4(c3)


class MobileNetV3Trunk(nn.Module):
    """torchvision's dilated MobileNetV3 ``features`` split in two (module docstring).

    ``forward(x (B, 3, S, S)) -> (c3 (B, 112, S/16, S/16), c4 (B, 960, S/16, S/16))``. ``features``
    keeps torchvision's indices, so ImageNet state dicts load once ``classifier.*`` is dropped.
    """

    def __init__(self, net: tvm.MobileNetV3) -> None:
        super().__init__()
        self.features = net.features
        self.out_channels = (
            _mobilenet_out(net.features[_MOBILENET_SPLIT - 1]), _mobilenet_out(net.features[-1])
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c3 = self.features[:_MOBILENET_SPLIT](x)
        return c3, self.features[_MOBILENET_SPLIT:](c3)


def _mobilenet_out(block: nn.Module) -> int:
    return [m for m in block.modules() if isinstance(m, nn.BatchNorm2d)][-1].num_features


def _block_out(layer: nn.Sequential) -> int:
    last = layer[-1]
    return (last.bn3 if hasattr(last, "bn3") else last.bn2).num_features


def _dilate_basic_layer4(resnet: tvm.ResNet) -> None:
    """Stride 1 in layer4 of a BasicBlock ResNet; dilation 2 in conv2 of every non-first block."""
    first = resnet.layer4[0]
    first.conv1.stride = (1, 1)
    if first.downsample is not None:
        first.downsample[0].stride = (1, 1)
    for block in list(resnet.layer4)[1:]:
        block.conv2.dilation = (2, 2)
        block.conv2.padding = (2, 2)  # keeps the spatial size of a 3×3 conv at dilation 2


def resolve_weights(name: str, weights: WeightsEnum | str | None) -> WeightsEnum | None:
    """``None`` | ``"imagenet"`` | a torchvision ``WeightsEnum`` → the enum to load (or None).

    ``"imagenet"`` means ``IMAGENET1K_V1``: the weights torchvision served as ``pretrained=True``
    when the paper was written.
    """
    if weights is None:
        return None
    enum_cls = BACKBONES[name][1]
    if isinstance(weights, str):
        if weights.lower() == "imagenet":
            return enum_cls.IMAGENET1K_V1
        try:
            return enum_cls[weights]
        except KeyError:
            known = ", ".join(["imagenet", *enum_cls.__members__])
            raise ValueError(f"unknown backbone_weights {weights!r} for {name}; known: {known}") from None
    if not isinstance(weights, enum_cls):
        raise ValueError(f"backbone_weights {weights!r} are not {name} weights (expected a {enum_cls.__name__})")
    return weights


def _load_imagenet(weights: WeightsEnum) -> dict[str, torch.Tensor]:
    filename = os.path.basename(urllib.parse.urlparse(weights.url).path)
    target = os.path.join(torch.hub.get_dir(), "checkpoints", filename)
    try:
        # Uses the cached file when present, downloads otherwise.
        return torch.hub.load_state_dict_from_url(weights.url, map_location="cpu", progress=True, weights_only=True)
    except Exception as err:  # offline: URLError/OSError/HTTPError; corrupt file: RuntimeError/pickle error
        raise RuntimeError(
            f"could not load the ImageNet weights {filename} ({err}). On an offline machine, download "
            f"{weights.url} elsewhere and put the file at {target} (set $TORCH_HOME to choose another "
            f"cache directory), or start from random weights: model.pretrained=false for a2j train, no "
            f"--pretrained for a2j demo, backbone_weights=None in Python."
        ) from err


def _entry(name: str) -> Backbone:
    """``BACKBONES[name]``, or a ValueError listing the known names."""
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}; known: {', '.join(BACKBONES)}")
    return BACKBONES[name]


def fetch_imagenet(name: str, weights: WeightsEnum | str = "imagenet") -> None:
    """Put trunk ``name``'s ImageNet file in torch's cache (checked by loading it), building nothing.

    Raises the same one-line ``RuntimeError`` as :func:`build_trunk` when it cannot be had.
    """
    _entry(name)
    _load_imagenet(resolve_weights(name, weights))


def build_trunk(name: str, weights: WeightsEnum | str | None = None) -> ResNetTrunk | MobileNetV3Trunk:
    """Build the dilated trunk ``name`` (``BACKBONES``), optionally ImageNet-initialised."""
    builder, _, kind = _entry(name)
    enum = resolve_weights(name, weights)
    if kind == "mobilenet_v3":
        net = builder(weights=None, dilated=True)
        # torchvision builds these BatchNorms with momentum 0.01 (its long ImageNet recipe). A2J
        # trains for a few hundred to a few thousand steps, and the huge activation variances of
        # the first steps from scratch would linger in the running statistics (0.99**400 = 2 %),
        # so that eval mode scores far worse than train mode. 0.1 is what the ResNet trunks use.
        for module in net.modules():
            if isinstance(module, nn.BatchNorm2d):
                module.momentum = 0.1
        if enum is not None:
            state = {k: v for k, v in _load_imagenet(enum).items() if not k.startswith("classifier.")}
            net.features.load_state_dict({k.removeprefix("features."): v for k, v in state.items()}, strict=True)
        return MobileNetV3Trunk(net)
    if kind == "bottleneck":
        resnet = builder(weights=None, replace_stride_with_dilation=[False, False, True])
    else:
        resnet = builder(weights=None)
        _dilate_basic_layer4(resnet)
    if enum is not None:
        state = _load_imagenet(enum)
        # fc is ImageNet's classifier; A2J does not use it.
        resnet.load_state_dict(state, strict=True)
    return ResNetTrunk(resnet)
