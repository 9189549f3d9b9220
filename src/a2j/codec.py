"""The A2J codec: the anchor grid, and joints to the network's targets and back (paper §3.1-3.2),
in one place.

Two halves, as in mmpose's codecs:

- inside the network (torch, also traced into every exported graph): :func:`aggregate` turns the
  heads' outputs into joints, :func:`anchor_weights` gives the softmax weights P̃_j(a) that the
  informative anchors are read from, :func:`joint_spread` how much the anchors' votes disagree
  (:func:`joint_confidence` turns it into a per-joint confidence);
- around it (NumPy, for every runtime): :class:`A2JCodec` ``encode``s image joints into crop
  targets and ``decode``s a runtime's crop joints and anchor weights into image joints and the
  informative anchors.

The anchor grid (paper §3.1, spec §2): anchors are set densely on the input crop with a stride of
4 px; each 16×16 cell of the stride-16 feature map owns 16 anchors at in-cell offsets (2, 6, 10,
14) in each direction.

a2j's flattening (used by every head output and by ``A2J.anchors``)::

    index = ((y_cell * W_cells) + x_cell) * 16 + a,     a = 4 * r + s
    (u, v) = (16 * x_cell + 2 + 4 * s,  16 * y_cell + 2 + 4 * r)

i.e. row-major over cells (like the feature map's memory order), then row-major inside the
cell. u is the column and v the row, both in crop pixels. The authors' released code uses
another order; ``a2j.models.official`` converts between the two.

The crop <-> image mapping itself (:func:`joints_to_crop`, :func:`crop_to_image`): a crop is an
image box ``(x0, y0, x1, y1)`` mapped linearly onto S×S, ``u' = (u - x0) S / (x1 - x0)``, and the
depth target is ``mu (Z - theta)`` (``a2j.data.crop`` documents the crops).

The codec sits below the data pipeline and the network, as mmpose's codecs do: the datasets
encode training targets with it, the network and every runtime decode with it.

Shapes: B batch, A anchors, K joints, C coordinates (3: u, v, d; 2 in 2D mode), crops (B, 6)
rows ``[x0, y0, x1, y1, center_depth, depth_scale]`` (``a2j.data.crop.CropInfo.to_array``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["joints_to_crop", "crop_to_image", "CELL", "ANCHORS_PER_CELL", "IN_CELL_OFFSETS", "anchor_grid",
           "check_input_size", "aggregate", "anchor_weights", "informative_anchors", "sum_dtype", "A2JCodec",
           "Anchors", "joint_spread", "joint_confidence", "ANCHOR_STRIDE"]


# A CropInfo (anything with to_array() and size) or crop rows (..., 6)
CropLike = Any  # noqa: UP007 - duck-typed: a2j.data.crop sits above the codec

CELL = 16  # input pixels per feature-map cell (backbone output stride)
IN_CELL_OFFSETS = (2, 6, 10, 14)
ANCHOR_STRIDE = IN_CELL_OFFSETS[1] - IN_CELL_OFFSETS[0]  # 4 crop pixels between neighbouring anchors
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


def sum_dtype(t: torch.Tensor) -> torch.dtype:
    """Softmax and sums over thousands of anchors need at least float32 (half precision loses pixels)."""
    return torch.promote_types(t.dtype, torch.float32)


def anchor_weights(anchor_logits: torch.Tensor) -> torch.Tensor:
    """P̃_j(a): softmax of the anchor-proposal logits over the anchors, (B, A, K) -> (B, A, K)."""
    return F.softmax(anchor_logits.to(sum_dtype(anchor_logits)), dim=1)


def aggregate(
    anchors: torch.Tensor,
    anchor_logits: torch.Tensor,
    offsets: torch.Tensor,
    depths: torch.Tensor | None = None,
) -> torch.Tensor:
    """Anchor-to-joint aggregation: Ŝ_j = Σ_a P̃_j(a)(S(a) + O_j(a)), D̂_j = Σ_a P̃_j(a) D_j(a).

    anchors (A, 2), anchor_logits (B, A, K), offsets (B, A, K, 2), depths (B, A, K) or None
    → joints (B, K, 3) as (u, v, d), or (B, K, 2) without depths. Computed in float32 at least
    (float64 inputs stay float64).
    """
    weights = anchor_weights(anchor_logits)
    dtype = weights.dtype
    # (B, A, K, 1) * ((1, A, 1, 2) + (B, A, K, 2)) summed over A -> (B, K, 2)
    uv = (weights.unsqueeze(-1) * (anchors.to(dtype)[None, :, None, :] + offsets.to(dtype))).sum(dim=1)
    if depths is None:
        return uv
    d = (weights * depths.to(dtype)).sum(dim=1)  # (B, K)
    return torch.cat([uv, d.unsqueeze(-1)], dim=-1)


def informative_anchors(anchor_logits: torch.Tensor, threshold: float = 0.02) -> torch.Tensor:
    """Informative anchors per joint: softmax weight P̃_j(a) > ``threshold``.

    anchor_logits (B, A, K) → bool (B, A, K).
    """
    return anchor_weights(anchor_logits) > threshold


def joint_spread(anchors: torch.Tensor, anchor_logits: torch.Tensor, offsets: torch.Tensor,
                 joints: torch.Tensor) -> torch.Tensor:
    """How far the anchors' own estimates of each joint lie from the joint: σ_j = sqrt(Σ_a P̃_j(a)
    |S(a) + O_j(a) − Ŝ_j|²), in crop pixels (in-plane; the weighted standard deviation of the votes).

    anchors (A, 2), anchor_logits (B, A, K), offsets (B, A, K, 2), joints (B, K, C) (the aggregate)
    → (B, K). Anchors that agree give a small σ, anchors that vote for different places a large one.
    """
    weights = anchor_weights(anchor_logits)
    dtype = weights.dtype
    votes = anchors.to(dtype)[None, :, None, :] + offsets.to(dtype)                 # (B, A, K, 2)
    square = ((votes - joints[:, None, :, :2].to(dtype)) ** 2).sum(-1)              # (B, A, K)
    return torch.sqrt((weights * square).sum(dim=1))


def joint_confidence(spread: np.ndarray) -> np.ndarray:
    """Each joint's confidence in (0, 1] from its :func:`joint_spread` σ (…, K) crop pixels:
    ``s / (s + σ)``, s the anchor stride (4 px): 1 when every anchor votes for one place, 1/2 when
    the votes spread over one stride. NaN stays NaN (a graph exported without the spread)."""
    return ANCHOR_STRIDE / (ANCHOR_STRIDE + np.asarray(spread, dtype=np.float64))


# --------------------------------------------------------------------------- point mapping
def _is_torch(x: object) -> bool:
    return type(x).__module__.startswith("torch")


def _crop_columns(crops: CropLike, joints: object, size: int | None) -> tuple[object, int]:
    """Crop rows shaped to broadcast against joints (..., K, C): returns (..., 1, 6) and S."""
    if hasattr(crops, "to_array"):  # an a2j.data.crop.CropInfo
        rows, size = crops.to_array(), crops.size
    else:
        if size is None:
            raise ValueError("crop_to_image / joints_to_crop: `size` (S) is required with an array of crops")
        rows = crops
    if _is_torch(joints):
        rows = torch.as_tensor(rows, dtype=joints.dtype, device=joints.device)
    else:
        rows = np.asarray(rows, dtype=np.result_type(np.asarray(joints).dtype, np.float32))
    if rows.shape[-1] != 6:
        raise ValueError(f"crops need 6 columns [x0, y0, x1, y1, center_depth, depth_scale], got {tuple(rows.shape)}")
    return rows[..., None, :], int(size)


def _stack(cols: list, like: object) -> object:
    if _is_torch(like):
        return torch.stack(cols, dim=-1)
    return np.stack(cols, axis=-1)


def joints_to_crop(uvd: np.ndarray, crop: CropLike, size: int | None = None) -> np.ndarray:
    """Image joints (..., K, 3|2) (u, v px, d depth units) -> crop pixels + depth target mu (Z - theta).

    ``crop`` is an ``a2j.data.crop.CropInfo`` or crop rows (..., 6) matching the leading dims (then give ``size``).
    Works on NumPy arrays and torch tensors alike.
    """
    if not _is_torch(uvd):
        uvd = np.asarray(uvd, dtype=np.float64)
    r, S = _crop_columns(crop, uvd, size)
    u = (uvd[..., 0] - r[..., 0]) * (S / (r[..., 2] - r[..., 0]))
    v = (uvd[..., 1] - r[..., 1]) * (S / (r[..., 3] - r[..., 1]))
    cols = [u, v]
    if uvd.shape[-1] == 3:
        cols.append((uvd[..., 2] - r[..., 4]) * r[..., 5])
    return _stack(cols, uvd)


def crop_to_image(joints: np.ndarray, crops: CropLike, size: int | None = None) -> np.ndarray:
    """Crop predictions (..., K, 3|2) -> image pixels (u, v) + depth in depth units; inverse of ``joints_to_crop``.

    ``crops`` is an ``a2j.data.crop.CropInfo`` or an array/tensor (B, 6) ``[x0, y0, x1, y1, center_depth, depth_scale]``
    for joints (B, K, C) (any matching leading dims); ``size`` is S. NumPy in, NumPy out; torch in,
    torch out (differentiable, on the joints' device).
    """
    if not _is_torch(joints):
        joints = np.asarray(joints, dtype=np.float64)
    r, S = _crop_columns(crops, joints, size)
    u = joints[..., 0] * ((r[..., 2] - r[..., 0]) / S) + r[..., 0]
    v = joints[..., 1] * ((r[..., 3] - r[..., 1]) / S) + r[..., 1]
    cols = [u, v]
    if joints.shape[-1] == 3:
        cols.append(joints[..., 2] / r[..., 5] + r[..., 4])
    return _stack(cols, joints)


class Anchors(NamedTuple):
    """The informative anchors of one frame: joint index (M,), position (M, 2) image px, weight (M,)."""

    joint: np.ndarray
    uv: np.ndarray
    weight: np.ndarray


class A2JCodec:
    """Image joints <-> the crop coordinates the network works in, for crops of side ``input_size``.

    ``encode(joints_uvd (..., K, C), crops) -> targets (..., K, C)``: crop pixels and depth target
    μ(Z − θ); ``decode(joints_crop (B, K, C), crops (B, 6)) -> joints_uvd (B, K, C)``: image pixels
    and depth units; ``informative(weights (B, A, K), crops, threshold)``: per frame, the anchors
    whose weight exceeds ``threshold``, in image pixels.
    """

    def __init__(self, input_size: int) -> None:
        self.input_size = int(input_size)
        self.anchors = anchor_grid(self.input_size, self.input_size).numpy().astype(np.float64)  # (A, 2)

    def encode(self, joints_uvd: np.ndarray, crops: np.ndarray) -> np.ndarray:
        return joints_to_crop(np.asarray(joints_uvd, np.float64), crops, size=self.input_size)

    def decode(self, joints_crop: np.ndarray | torch.Tensor, crops: np.ndarray | torch.Tensor) -> np.ndarray:
        """NumPy in, float64 out; torch tensors stay tensors (validation decodes on the device)."""
        if isinstance(joints_crop, torch.Tensor):
            return crop_to_image(joints_crop, crops, self.input_size)
        return crop_to_image(np.asarray(joints_crop, np.float64), crops, self.input_size)

    def anchors_in_image(self, crops: np.ndarray) -> np.ndarray:
        """(B, A, 2) image pixels of the anchors of crops (B, 6)."""
        rows = np.asarray(crops, np.float64).reshape(-1, 6)
        return crop_to_image(np.broadcast_to(self.anchors, (len(rows), *self.anchors.shape)), rows, self.input_size)

    def informative(self, weights: np.ndarray, crops: np.ndarray, threshold: float = 0.02) -> list[Anchors]:
        rows = np.asarray(crops, np.float64)
        anchors_img = self.anchors_in_image(rows)                                   # (B, A, 2)
        b_idx, a_idx, k_idx = np.nonzero(weights > threshold)                    # C order: sorted by frame
        bounds = np.searchsorted(b_idx, np.arange(len(rows) + 1))
        out = []
        for b in range(len(rows)):
            a, k = a_idx[bounds[b]:bounds[b + 1]], k_idx[bounds[b]:bounds[b + 1]]
            out.append(Anchors(k, anchors_img[b, a], weights[b, a, k].astype(np.float64)))
        return out
