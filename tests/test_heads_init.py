"""The heads start from the authors' initialisation (spec §4.2): checked per layer against statistics
computed by hand, with a control that today's-before (Kaiming, zero bias, N(0, 0.01) output) fails."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from _init_stats import check_authors_init, expected
from a2j.models import a2j_resnet18
from a2j.models.heads import A2JHead


def test_hand_computed_statistics() -> None:
    # conv1 of an offset head on ResNet-50's layer4: 2048 -> 256; conv2-4: 256 -> 256; NYU output: 256 -> 16*14*2
    assert expected(2048, 256) == pytest.approx((math.sqrt(2 / (18432 + 2304)), 1 / math.sqrt(18432)))
    assert expected(256, 256)[0] == pytest.approx(0.0208333, rel=1e-5)   # sqrt(2 / 4608)
    assert expected(256, 448) == pytest.approx((0.0177667, 0.0208333), rel=1e-4)  # sqrt(2 / 6336), 1/48


def test_every_head_of_a_fresh_model_starts_from_the_authors_init() -> None:
    torch.manual_seed(0)
    model = a2j_resnet18(num_joints=14, input_size=32)
    check_authors_init(model.offset_head, 512, 16 * 14 * 2)
    check_authors_init(model.depth_head, 512, 16 * 14)
    check_authors_init(model.proposal_head, 256, 16 * 14)


def test_the_check_refuses_another_init() -> None:
    torch.manual_seed(0)
    head = A2JHead(512, 14, 2)
    for i in range(1, 5):  # the init a2j used before: Kaiming(fan_out), zero bias, N(0, 0.01) output
        conv = getattr(head, f"conv{i}")
        nn.init.kaiming_normal_(conv.weight, mode="fan_out", nonlinearity="relu")
        nn.init.zeros_(conv.bias)
    nn.init.normal_(head.output.weight, std=0.01)
    nn.init.zeros_(head.output.bias)
    with pytest.raises(AssertionError):
        check_authors_init(head, 512, 16 * 14 * 2)
    head.reset_parameters()
    check_authors_init(head, 512, 16 * 14 * 2)
