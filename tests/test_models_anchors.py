"""Anchor positions and a2j's flattening, written out by hand (spec §2)."""

from __future__ import annotations

import pytest
import torch

from a2j.models import anchor_grid

# One 16×16 cell: v (row) outer, u (column) inner, at offsets 2, 6, 10, 14.
ONE_CELL = [
    (2, 2), (6, 2), (10, 2), (14, 2),
    (2, 6), (6, 6), (10, 6), (14, 6),
    (2, 10), (6, 10), (10, 10), (14, 10),
    (2, 14), (6, 14), (10, 14), (14, 14),
]


def test_single_cell() -> None:
    assert anchor_grid(16, 16).tolist() == [[float(u), float(v)] for u, v in ONE_CELL]


def test_32x32_grid_cells_row_major() -> None:
    a = anchor_grid(32, 32)
    assert a.shape == (64, 2) and a.dtype == torch.float32
    # cells in order (y=0, x=0), (y=0, x=1), (y=1, x=0), (y=1, x=1); (u, v) = column, row
    expected = (
        [(u, v) for u, v in ONE_CELL]
        + [(u + 16, v) for u, v in ONE_CELL]
        + [(u, v + 16) for u, v in ONE_CELL]
        + [(u + 16, v + 16) for u, v in ONE_CELL]
    )
    assert a.tolist() == [[float(u), float(v)] for u, v in expected]
    assert a[20].tolist() == [18.0, 6.0] and a[63].tolist() == [30.0, 30.0]


def test_non_square_grid() -> None:
    a = anchor_grid(32, 48)  # height 32, width 48: 2 rows of 3 cells
    assert a.shape == (96, 2)
    assert a[16].tolist() == [18.0, 2.0]  # second cell of the first row
    assert a[32].tolist() == [34.0, 2.0]  # third cell of the first row
    assert a[48].tolist() == [2.0, 18.0]  # first cell of the second row


@pytest.mark.parametrize("size, count", [(176, 1936), (288, 5184)])
def test_paper_anchor_counts(size: int, count: int) -> None:
    a = anchor_grid(size, size)
    assert a.shape == (count, 2)
    assert a.min().item() == 2.0 and a.max().item() == size - 2.0


@pytest.mark.parametrize("h, w", [(170, 176), (176, 8), (0, 16)])
def test_sizes_not_multiple_of_16_are_refused(h: int, w: int) -> None:
    with pytest.raises(ValueError, match="multiple of 16"):
        anchor_grid(h, w)
