"""The authors' released A2J state dicts (NYU.pth, ICVL.pth, …, K2HPD.pth; spec §6) mapped to a2j's names.

The files are plain state dicts of the authors' ResNet-50 model:

- ``Backbone.model.*``: torchvision ResNet names, including the unused ``fc``
  → ``backbone.*`` (``fc`` dropped);
- ``regressionModel.*`` (offsets) → ``offset_head.*``; ``classificationModel.*`` (proposal)
  → ``proposal_head.*``; ``DepthRegressionModel.*`` (depth, absent in 2D files) → ``depth_head.*``.

What differs from a2j's layout, and how it is converted:

- offsets channel ``(a·K + j)·2 + t`` with t = 0 the row (v) and t = 1 the column (u): a2j uses
  the same channel order with t = 0 for u, so each (v, u) pair of output rows is swapped;
- the in-cell anchor index a = 4r + s at (row, col) = (2 + 4r, 2 + 4s) is the same as a2j's, so
  proposal and depth channels ``a·K + j`` map unchanged;
- their anchor flattening puts the feature column outermost (index ((x·H_cells) + y)·16 + a);
  a2j flattens cells row-major. That order comes from the heads' reshape, not from weights,
  so a2j's forward produces it without any weight change.

The key mapping is pure; :func:`read_official` is the one reader of an authors' file (through
``a2j.models.state.read_state_dict``), for the weights enums, ``load_official_checkpoint`` and
``a2j.checkpoint.load_checkpoint``.
"""

from __future__ import annotations

import re
from pathlib import Path

import torch

from a2j.codec import ANCHORS_PER_CELL
from a2j.models.state import read_state_dict

__all__ = [
    "inspect_official",
    "official_to_a2j",
    "is_official_state_dict",
    "read_official",
    "strip_module_prefix",
]

_HEADS = {
    "regressionModel.": "offset_head.",
    "classificationModel.": "proposal_head.",
    "DepthRegressionModel.": "depth_head.",
}
_BACKBONE = "Backbone.model."


def is_official_state_dict(obj: object) -> bool:
    """True for a dict that looks like the authors' A2J state dict (``Backbone.model.*`` keys,
    also behind nn.DataParallel's ``module.``)."""
    return isinstance(obj, dict) and any(
        isinstance(k, str) and k.startswith(_BACKBONE) for k in strip_module_prefix(obj))


def strip_module_prefix(state: dict) -> dict:
    # Files saved from nn.DataParallel carry "module." in front of every key.
    if state and all(isinstance(k, str) and k.startswith("module.") for k in state):
        return {k[len("module."):]: v for k, v in state.items()}
    return state


def _infer_backbone(state: dict, source: str) -> str:
    blocks = {int(m.group(1)) for k in state if (m := re.match(r"Backbone\.model\.layer3\.(\d+)\.", k))}
    bottleneck = any(k.startswith("Backbone.model.layer4.0.conv3.") for k in state)
    name = {(True, 6): "resnet50", (True, 23): "resnet101", (False, 2): "resnet18", (False, 6): "resnet34"}.get(
        (bottleneck, len(blocks))
    )
    if name is None:
        raise ValueError(
            f"{source}: Backbone.model.* is not a ResNet-18/34/50/101 "
            f"(layer3 has {len(blocks)} blocks, bottleneck={bottleneck})"
        )
    return name


def inspect_official(state: dict, source: str = "state dict") -> tuple[str, int, bool]:
    """(backbone name, K, has depth branch) of an authors' state dict; ValueError when malformed."""
    for key in ("classificationModel.output.weight", "regressionModel.output.weight"):
        if key not in state or not isinstance(state[key], torch.Tensor):
            raise ValueError(f"{source}: missing tensor {key!r}; not an A2J checkpoint of the authors' layout")
    cls_out = state["classificationModel.output.weight"].shape[0]
    reg_out = state["regressionModel.output.weight"].shape[0]
    if cls_out % ANCHORS_PER_CELL or reg_out != 2 * cls_out:
        raise ValueError(
            f"{source}: classificationModel.output has {cls_out} channels and regressionModel.output {reg_out}; "
            f"expected 16·K and 32·K"
        )
    has_depth = any(k.startswith("DepthRegressionModel.") for k in state)
    return _infer_backbone(state, source), cls_out // ANCHORS_PER_CELL, has_depth


def official_to_a2j(
    state: dict, num_joints: int, depth: bool = True, *, source: str = "state dict"
) -> tuple[str, dict]:
    """Map an authors' state dict to a2j's names and layout.

    Returns (backbone name, a2j state dict). Raises ValueError naming ``source`` when the file
    has another joint count, the wrong 2D/3D kind, or keys a2j does not know.
    """
    state = strip_module_prefix(state)
    backbone, file_joints, file_depth = inspect_official(state, source)
    if file_depth and not depth:
        raise ValueError(
            f"{source}: a 3D checkpoint (it has DepthRegressionModel.*) was loaded as a 2D model (depth=False)"
        )
    if depth and not file_depth:
        raise ValueError(
            f"{source}: a 2D checkpoint (no DepthRegressionModel.*, as K2HPD.pth) was loaded as a 3D model "
            "(depth=True); use depth=False"
        )
    if file_joints != num_joints:
        raise ValueError(
            f"{source}: the checkpoint predicts {file_joints} joints (classificationModel.output has "
            f"{16 * file_joints} = 16·{file_joints} channels), but num_joints={num_joints} was requested"
        )

    mapped: dict[str, torch.Tensor] = {}
    unexpected = []
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"{source}: entry {key!r} is a {type(value).__name__}, not a tensor")
        if key.startswith(_BACKBONE):
            rest = key[len(_BACKBONE):]
            if not rest.startswith("fc."):  # ImageNet classifier, unused by A2J
                mapped["backbone." + rest] = value
            continue
        prefix = next((p for p in _HEADS if key.startswith(p)), None)
        if prefix is None:
            unexpected.append(key)
            continue
        new_key = _HEADS[prefix] + key[len(prefix):]
        if prefix == "regressionModel." and key.startswith("regressionModel.output."):
            # rows (a·K + j)·2 + t: swap t so that t = 0 is u (column) and t = 1 is v (row)
            value = value.reshape(-1, 2, *value.shape[1:]).flip(1).reshape(value.shape)
        mapped[new_key] = value
    if unexpected:
        raise ValueError(f"{source}: unexpected keys not in the authors' A2J layout: {', '.join(unexpected[:8])}"
                         + (f" (+{len(unexpected) - 8} more)" if len(unexpected) > 8 else ""))
    return backbone, mapped


def read_official(path: str | Path | dict, num_joints: int, depth: bool = True, *,
                  source: str | None = None) -> tuple[str, dict]:
    """(backbone name, a2j state dict) of an authors' released file (or the dict it holds); ValueError
    naming the file when it is not one, or not one of ``num_joints`` joints in that mode."""
    state = path if isinstance(path, dict) else read_state_dict(path)
    source = source or str(path)
    if not is_official_state_dict(state):
        raise ValueError(f"{source}: not an authors' A2J state dict (no 'Backbone.model.*' tensors)")
    return official_to_a2j(state, num_joints, depth, source=source)
