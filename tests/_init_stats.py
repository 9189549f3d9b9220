"""The authors' head initialisation (spec §4.2, their model.py) as statistics to check a head against.

For a 3x3 convolution with C_in inputs and C_out outputs: Xavier-normal weights have std
sqrt(2 / (9 C_in + 9 C_out)); PyTorch's default bias is uniform in ±1/sqrt(9 C_in), whose std is
that bound / sqrt(3). BatchNorm starts at weight 1, bias 0.
"""

from __future__ import annotations

import math

import torch


def expected(c_in: int, c_out: int) -> tuple[float, float]:
    """(weight std, bias bound) of a 3x3 convolution C_in -> C_out."""
    return math.sqrt(2.0 / (9 * c_in + 9 * c_out)), 1.0 / math.sqrt(9 * c_in)


def check_authors_init(head: torch.nn.Module, c_in: int, out_channels: int) -> None:
    """AssertionError naming the layer whose weights do not look like the authors' initialisation."""
    layers = [(f"conv{i}", c_in if i == 1 else 256, 256) for i in range(1, 5)] + [("output", 256, out_channels)]
    for name, a, b in layers:
        conv = getattr(head, name)
        w, bias = conv.weight.detach().double(), conv.bias.detach().double()
        std, bound = expected(a, b)
        assert abs(float(w.mean())) < 0.02 * std, (name, float(w.mean()))
        assert abs(float(w.std()) / std - 1) < 0.03, (name, float(w.std()), std)
        # normal, not uniform: about 68.3 % of the weights within one std
        inside = float((w.abs() < std).double().mean())
        assert abs(inside - 0.6827) < 0.02, (name, inside)
        assert float(bias.abs().max()) <= bound, (name, float(bias.abs().max()), bound)
        assert abs(float(bias.std()) / (bound / math.sqrt(3)) - 1) < 0.2, (name, float(bias.std()), bound)
    for i in range(1, 5):
        bn = getattr(head, f"bn{i}")
        assert torch.equal(bn.weight.detach(), torch.ones_like(bn.weight)), f"bn{i} weight"
        assert torch.equal(bn.bias.detach(), torch.zeros_like(bn.bias)), f"bn{i} bias"
