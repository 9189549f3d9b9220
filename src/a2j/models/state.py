"""Tensors in and out of a network: reading a PyTorch file safely, strict loading with named errors.

Files are read with ``torch.load(weights_only=True)``: nothing but tensors is ever unpickled.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import torch
from torch import nn

from a2j.codec import anchor_grid
from a2j.fileio import check_zip_crc, model_path

__all__ = ["read_state_dict", "load_state", "check_finite", "module_state"]


def read_state_dict(path: str | Path) -> dict:
    """Read a PyTorch file with ``weights_only=True``, turning every failure into a clear error.

    Returns whatever the file holds (a dict for checkpoints). Raises FileNotFoundError, or
    ValueError naming the file for truncated/corrupt files and pickles holding Python objects.
    """
    path = model_path(path)
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the file is empty")
    check_zip_crc(path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "Weights only load failed" in str(err):
            reason = str(err).strip().splitlines()[-1]
            raise ValueError(
                f"{path}: the file holds pickled Python objects, not a plain state dict of tensors; a2j "
                f"never unpickles arbitrary objects (torch.load(weights_only=True) refused: {reason}). "
                "Re-save it as a state dict (torch.save(model.state_dict(), ...)) on a machine you trust."
            ) from None
        raise ValueError(f"{path}: not a readable PyTorch file (truncated or corrupt?): {err}") from err
    except Exception as err:  # zip/legacy readers raise OSError, RuntimeError, KeyError, EOFError...
        raise ValueError(f"{path}: not a readable PyTorch file (truncated or corrupt?): {err!r}") from err
    return obj


def module_state(state: dict[str, torch.Tensor], prefix: str = "model.") -> dict[str, torch.Tensor]:
    """The tensors of the module at attribute ``prefix`` of a Lightning ``state_dict``, named as that
    module names them (torch.compile's ``_orig_mod.`` dropped too)."""
    return {k[len(prefix):].removeprefix("_orig_mod."): v for k, v in state.items() if k.startswith(prefix)}


def check_finite(tensors: dict[str, torch.Tensor], source: str) -> None:
    """ValueError naming ``source`` and the first tensor holding NaN or infinity: such weights give
    NaN joints for every frame, so a file with them is refused when read, not when run."""
    for key, value in tensors.items():
        if value.is_floating_point() and not value.is_meta and not bool(torch.isfinite(value).all()):
            raise ValueError(f"{source}: tensor {key!r} holds NaN or infinite values; the file is corrupt")


def load_state(model: nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """Strict ``model.load_state_dict(state)`` whose errors name ``source`` and the offending tensors."""
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    if missing or unexpected:
        raise ValueError(
            f"{source}: weights do not match {model.architecture} A2J (K={model.num_joints}, depth={model.depth}): "
            f"missing {missing[:6]}{'...' if len(missing) > 6 else ''}, "
            f"unexpected {unexpected[:6]}{'...' if len(unexpected) > 6 else ''}"
        )
    for key, value in state.items():
        if tuple(value.shape) != tuple(own[key].shape):
            raise ValueError(
                f"{source}: tensor {key!r} has shape {tuple(value.shape)}, expected {tuple(own[key].shape)}"
            )
    check_finite(state, source)
    # Cast to the model's dtypes (e.g. half-precision files) before strict loading.
    state = {k: v.to(own[k].dtype) for k, v in state.items()}
    if any(t.is_meta for t in own.values()):
        # A model built under torch.device("meta") (no wasted random init) takes the tensors as they are.
        model.load_state_dict(state, strict=True, assign=True)
    else:
        model.load_state_dict(state, strict=True)
    if model.anchors.is_meta:
        device = next(model.parameters()).device
        model.anchors = anchor_grid(model.input_size, model.input_size, device=device)
