"""The writer family: bytes, text, JSON, PNG, MATLAB ``.mat`` and NumPy ``.npz``, every one through
:func:`a2j.fileio.atomic.atomic_write` (a crash leaves the old file or the new one; links are
followed; FIFOs and character devices are written through, never replaced)."""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from a2j.fileio.atomic import atomic_write, write_json_atomic

__all__ = ["write_bytes", "write_text", "write_json", "encode_png", "write_png", "write_mat", "write_npz"]

write_json = write_json_atomic



def write_bytes(path: str | Path, data: bytes, *, fsync: bool = False) -> Path:
    """``data`` to ``path``, atomically; returns ``path``."""
    with atomic_write(path, "wb", fsync=fsync) as f:
        f.write(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """UTF-8 ``text`` to ``path`` (``\\n`` line ends), atomically."""
    return write_bytes(path, text.encode("utf-8"))


def encode_png(image: np.ndarray, *, compression: int = 3, name: str | Path = "image", filtered: bool = True) -> bytes:
    """PNG bytes of a uint8 / uint16 image (H, W) or (H, W, 3) in OpenCV's BGR order; ``compression``
    0-9 (zlib level: 1 is several times faster than 9 for depth maps, a little larger); ``filtered=False``:
    no row filter, for flat-colour pictures (overlays: about 3x faster to encode, and smaller)."""
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16) or image.ndim not in (2, 3):
        raise ValueError(f"{name}: a PNG holds (H, W) or (H, W, 3) uint8/uint16 pixels, got {image.dtype} "
                         f"{image.shape}")
    params = [cv2.IMWRITE_PNG_COMPRESSION, int(compression)]
    if not filtered and hasattr(cv2, "IMWRITE_PNG_FILTER"):  # OpenCV >= 4.11
        params += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    ok, data = cv2.imencode(".png", image, params)
    if not ok:
        raise ValueError(f"{name}: could not encode an image of shape {image.shape} as PNG")
    return data.tobytes()


def write_png(path: str | Path, image: np.ndarray, *, compression: int = 3, filtered: bool = True) -> Path:
    """``image`` (see :func:`encode_png`) as a PNG at ``path``, atomically."""
    return write_bytes(path, encode_png(image, compression=compression, name=path, filtered=filtered))


def write_mat(path: str | Path, variables: Mapping[str, np.ndarray], *, oned_as: str = "column",
              platform: str = "a2j") -> Path:
    """A MATLAB v5 ``.mat`` (readable by ``scipy.io.loadmat`` and MATLAB), atomically. Its 116-byte
    header names ``platform`` and no creation time (scipy stamps the clock there), so the same
    variables always give the same bytes."""
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, dict(variables), do_compression=False, oned_as=oned_as)
    data = bytearray(buffer.getvalue())
    header = f"MATLAB 5.0 MAT-file, Platform: {platform}, Created on: fixed for reproducibility"
    data[:116] = header.encode("ascii").ljust(116, b" ")
    return write_bytes(path, bytes(data))


def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray], *, compressed: bool = False) -> Path:
    """NumPy arrays as an ``.npz`` (``np.load`` reads it back), atomically."""
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return write_bytes(path, buffer.getvalue())
