"""Model files: which kinds exist, the metadata every one carries, and how each is read.

- :mod:`~a2j.checkpoint.metadata`: the one metadata schema, its checks, the ``DatasetSpec`` it gives;
- :mod:`~a2j.checkpoint.kinds`: what a file is, parsed once (:func:`open_model_file`);
- :mod:`~a2j.checkpoint.files`: a2j's ``.safetensors`` checkpoint, and the loader of every PyTorch kind
  (``.safetensors``, Lightning ``.ckpt``, the authors' ``.pth``);
- :mod:`~a2j.checkpoint.exported`: ONNX, TorchScript and OpenVINO IR files, each kind's metadata key
  beside its reader.
"""

from __future__ import annotations

from a2j.checkpoint.exported import read_exported
from a2j.checkpoint.files import load_checkpoint, read_metadata, save_checkpoint, stored_dataset
from a2j.checkpoint.kinds import ModelFile, file_kind, open_model_file
from a2j.checkpoint.metadata import (
    FORMAT_VERSION,
    metadata_for,
    preprocessing_of,
    spec_from_metadata,
    validate_metadata,
)

__all__ = [
    "FORMAT_VERSION", "ModelFile", "metadata_for", "save_checkpoint", "load_checkpoint", "read_metadata",
    "stored_dataset", "file_kind", "open_model_file", "validate_metadata", "spec_from_metadata", "preprocessing_of",
    "read_exported",
]
