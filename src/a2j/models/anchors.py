"""The anchor grid of A2J (paper §3.1, spec §2).

Anchors are set densely on the input crop with a stride of 4 px: each 16×16 cell of the
stride-16 feature map owns 16 anchors at in-cell offsets (2, 6, 10, 14) in each direction.

a2j's flattening (used by every head output and by ``A2J.anchors``)::

    index = ((y_cell * W_cells) + x_cell) * 16 + a,     a = 4 * r + s
    (u, v) = (16 * x_cell + 2 + 4 * s,  16 * y_cell + 2 + 4 * r)

i.e. row-major over cells (like the feature map's memory order), then row-major inside the
cell. u is the column and v the row, both in crop pixels. The authors' released code uses
another order; ``a2j.models.official`` converts between the two.
"""

from __future__ import annotations

import torch

__all__ = ["CELL", "ANCHORS_PER_CELL", "IN_CELL_OFFSETS", "anchor_grid", "check_input_size"]

CELL = 16  # input pixels per feature-map cell (backbone output stride)
IN_CELL_OFFSETS = (2, 6, 10, 14)
ANCHORS_PER_CELL = len(IN_CELL_OFFSETS) ** 2


def check_input_size(height: int, width: int) -> None:
    """Raise ValueError unless both sides are positive multiples of 16 (the feature stride)."""
    if height <= 0 or width <= 0 or height % CELL or width % CELL:
        raise ValueError(f"A2J input size must be a positive multiple of {CELL} on both sides; got {height}x{width}")


def anchor_grid(
    height: int,
    width: int,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Anchor positions for an input crop of ``height``×``width`` pixels.

    Returns (A, 2) as (u, v) crop pixels, A = (height/16)·(width/16)·16, in a2j's flattening
    (module docstring).
    """
    check_input_size(height, width)
    offsets = torch.tensor(IN_CELL_OFFSETS, device=device, dtype=dtype)
    ys = torch.arange(height // CELL, device=device, dtype=dtype) * CELL
    xs = torch.arange(width // CELL, device=device, dtype=dtype) * CELL
    # v: (Hc, 1, 4, 1) and u: (1, Wc, 1, 4) broadcast to (Hc, Wc, r, s): cells row-major, then r, then s.
    v = (ys[:, None] + offsets[None, :])[:, None, :, None]
    u = (xs[:, None] + offsets[None, :])[None, :, None, :]
    v, u = torch.broadcast_tensors(v, u)
    return torch.stack([u, v], dim=-1).reshape(-1, 2)
