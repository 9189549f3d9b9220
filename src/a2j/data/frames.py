"""Read a user's depth frames from the formats depth datasets and cameras write.

Supported files (depth is returned in the file's own unit; the predictor checks it
against the model's unit):

- ``.png`` 16-bit single channel: depth as stored (mm for ICVL, HANDS2017, most cameras);
- ``.png`` 8-bit RGB, NYU's packing: depth = (green << 8) | blue (mm);
- ``.png`` 8-bit gray, or RGB with three equal channels (K2HPD's 0-255 depth);
- ``.npy``: one (H, W) frame or a stack (N, H, W);
- ``.h5``: ITOP's ``*_depth_map.h5`` (dataset ``data`` (N, H, W) metres, names from ``id``);
- ``.bin``: MSRA's box file: six int32 (width, height, left, top, right, bottom), then
  float32 depth (mm) of the box ``[top:bottom, left:right]``, row-major.

A folder expands to the supported files inside it (sorted, not recursive); a multi-frame
file expands to one :class:`FrameRef` per frame, loaded lazily.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

# The dataset readers' parsers and checks are reused, so a file reads the same in both places.
from a2j.data.readers.files import H5_ERRORS, finite_depth, h5_dataset, h5_strings, open_h5, read_image
from a2j.data.readers.msra import read_msra_bin
from a2j.data.readers.nyu import unpack_nyu_depth

__all__ = ["FrameRef", "SUFFIXES", "list_frames", "read_depth", "read_png", "read_npy", "read_itop_h5",
           "read_msra_bin", "png_layout"]

SUFFIXES = (".png", ".npy", ".h5", ".bin")
PngMode = Literal["auto", "raw", "packed", "gray"]


@dataclass(frozen=True)
class FrameRef:
    """One frame of a file: ``index`` is its position in a multi-frame file (.h5, (N,H,W) .npy)."""

    path: Path
    index: int | None
    name: str
    png_mode: PngMode = "auto"

    def load(self, unit: str | None = None) -> np.ndarray:
        """(H, W) float32 depth in the file's unit; 0 = no measurement.

        ``unit``: the depth unit the caller expects ("mm", "m", "uint8"); an 8-bit gray PNG, which
        can only hold 0-255 levels, is then refused for a metric unit instead of read as mm.
        """
        return read_depth(self.path, self.index, png_mode=self.png_mode, unit=unit)


# Each layout and what it needs; "auto" takes the first that fits, in this order.
_PNG_MODES = {"raw": "a 16-bit single-channel PNG", "gray": "an 8-bit gray PNG",
              "packed": "an 8-bit RGB PNG (NYU's packing)"}


def _fits(image: np.ndarray, mode: str) -> bool:
    if mode == "raw":
        return image.dtype == np.uint16 and image.ndim == 2
    if mode == "gray":
        return image.dtype == np.uint8 and (image.ndim == 2 or _equal_channels(image))
    return image.dtype == np.uint8 and image.ndim == 3


def png_layout(image: np.ndarray, path: str | Path, mode: PngMode = "auto") -> str:
    """The depth layout of a decoded PNG (H, W[, C]): "raw" 16-bit, NYU's "packed" RGB or 8-bit "gray"."""
    if mode != "auto":
        if mode not in _PNG_MODES:
            raise ValueError(f"unknown PNG mode {mode!r}; use auto, raw, packed or gray")
        if not _fits(image, mode):
            bits = 8 * image.dtype.itemsize
            channels = 1 if image.ndim == 2 else image.shape[2]
            raise ValueError(f"{path}: --png-mode {mode} needs {_PNG_MODES[mode]}, but this is a {bits}-bit PNG "
                             f"with {channels} channel(s); leave --png-mode at auto")
        return mode
    found = next((m for m in _PNG_MODES if _fits(image, m)), None)
    if found is not None:
        return found
    raise ValueError(f"{path}: unsupported PNG layout dtype={image.dtype} shape={image.shape}; "
                     "expected 16-bit gray, NYU's packed RGB or 8-bit gray")


def read_png(path: str | Path, mode: PngMode = "auto", *, unit: str | None = None) -> np.ndarray:
    """(H, W) float32 depth from a PNG. ``mode`` "auto" picks raw 16-bit, NYU packing or gray.

    ``unit`` (optional): the depth unit expected; an 8-bit gray PNG for "mm" or "m" is an error.
    """
    path = Path(path)
    image = read_image(path)
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    layout = png_layout(image, path, mode)
    if layout == "raw":
        if image.ndim != 2:
            raise ValueError(f"{path}: expected a single-channel depth PNG, got shape {image.shape}")
        return image.astype(np.float32)
    if layout == "gray":
        if unit in ("mm", "m"):
            # 0-255 levels read as mm would pass as a (very near) metric frame and give a garbage pose
            raise ValueError(f"{path}: an 8-bit gray PNG holds 0-255 depth levels, not depth in {unit}; "
                             "the model needs metric depth (16-bit PNG, NYU's packed RGB PNG, .npy); if the "
                             "levels are a known step, rescale them (CLI: --depth-scale)")
        return (image if image.ndim == 2 else image[:, :, 0]).astype(np.float32)
    return unpack_nyu_depth(image, path)


def _equal_channels(image: np.ndarray) -> bool:
    return bool(np.array_equal(image[:, :, 0], image[:, :, 1]) and np.array_equal(image[:, :, 1], image[:, :, 2]))


def read_npy(path: str | Path, index: int | None = None) -> np.ndarray:
    """(H, W) float32 from a (H, W) or (N, H, W) ``.npy`` (frame ``index`` of a stack)."""
    path = Path(path)
    array = _load_npy(path)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{path}: expected a numeric depth array, got dtype {array.dtype}")
    if array.ndim == 2 and index in (None, 0):
        return _frame(path, array)
    if array.ndim == 3:
        if array.shape[0] == 0:
            raise ValueError(f"{path}: the stack holds 0 frames")
        if index is None or not 0 <= index < array.shape[0]:
            raise ValueError(f"{path}: frame index {index} out of range for a stack of {array.shape[0]}")
        return _frame(path, array[index])
    raise ValueError(f"{path}: expected an (H, W) or (N, H, W) depth array, got shape {array.shape}")


def _frame(path: Path, array: np.ndarray) -> np.ndarray:
    """(H, W) float32, NaN/inf as 0 (no measurement); an empty frame is refused naming the file."""
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise ValueError(f"{path}: the frame is empty ({array.shape[1]}x{array.shape[0]} pixels)")
    try:
        return finite_depth(array)
    except (ValueError, OSError) as err:  # a memory-mapped file shorter than its header says
        raise ValueError(f"{path}: depth values not readable ({err})") from err


def _load_npy(path: Path) -> np.ndarray:
    """The array of a ``.npy`` (memory-mapped); a broken, pickled or misnamed file, or an (H, W, C)
    image, is a ValueError naming it."""
    try:
        with open(path, "rb") as f:
            magic = f.read(6)
    except OSError as err:
        raise ValueError(f"{path}: not readable ({err.strerror})") from None
    if magic != b"\x93NUMPY":
        raise ValueError(f"{path}: not a .npy file (no NumPy header: a text file or another format named .npy?)")
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except ValueError as err:
        if "pickled" in str(err) or "Python objects" in str(err):  # an object array: a2j never unpickles a file
            raise ValueError(f"{path}: holds Python objects, not a numeric depth array; save a float or "
                             "integer (H, W) or (N, H, W) array") from None
        raise ValueError(f"{path}: not a readable .npy depth array ({err})") from err
    except (OSError, EOFError) as err:
        raise ValueError(f"{path}: not a readable .npy depth array ({err})") from err
    if array.ndim == 3 and array.shape[2] in (3, 4) and array.shape[0] > 4:
        raise ValueError(f"{path}: shape {array.shape} looks like an (H, W, {array.shape[2]}) colour image, not a "
                         f"stack of (N, H, W) depth frames; save the depth channel alone")
    return array


def read_itop_h5(path: str | Path, index: int) -> np.ndarray:
    """(H, W) float32 metres: frame ``index`` of an ITOP ``*_depth_map.h5`` (dataset ``data``)."""
    path = Path(path)
    with open_h5(path) as f:
        data = _h5_data(f, path)
        if not 0 <= index < data.shape[0]:
            raise ValueError(f"{path}: frame index {index} out of range for 'data' with {data.shape[0]} frames")
        try:
            return finite_depth(data[index])
        except H5_ERRORS as err:  # a damaged chunk shows only when read
            raise ValueError(f"{path}: field 'data' frame {index} is not readable ({err})") from err


def _h5_data(f, path: Path):
    data = h5_dataset(path, f, "data", " (expected ITOP's *_depth_map.h5)")
    if data.ndim != 3:
        raise ValueError(f"{path}: 'data' must be (N, H, W), got shape {data.shape}")
    return data


def _itop_names(path: Path) -> list[str]:
    with open_h5(path) as f:
        n = _h5_data(f, path).shape[0]
        ids = h5_dataset(path, f, "id") if "id" in f else None
        if ids is not None and ids.shape == (n,):
            return [f"{path.stem}_{i}" for i in h5_strings(ids[()])]
        return [f"{path.stem}_{i:06d}" for i in range(n)]


def read_depth(path: str | Path, index: int | None = None, *, png_mode: PngMode = "auto",
               unit: str | None = None) -> np.ndarray:
    """(H, W) float32 depth of frame ``index`` (multi-frame files) of ``path``, in the file's unit.

    ``unit``: the depth unit expected, used to refuse 8-bit gray PNGs for metric models.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such depth file")
    suffix = path.suffix.lower()
    if suffix == ".png":
        return read_png(path, png_mode, unit=unit)
    if suffix == ".npy":
        return read_npy(path, index)
    if suffix == ".h5":
        return read_itop_h5(path, 0 if index is None else index)
    if suffix == ".bin":
        return read_msra_bin(path)
    raise ValueError(f"{path}: unsupported depth file type {suffix!r}; supported: {', '.join(SUFFIXES)}")


def list_frames(inputs: Iterable[str | os.PathLike], *, png_mode: PngMode = "auto",
                defer_errors: bool = False) -> list[FrameRef]:
    """Expand files and folders to one :class:`FrameRef` per frame, in input order (folders sorted).

    A multi-frame file that cannot be opened raises here, unless ``defer_errors``: then it stays one
    :class:`FrameRef` whose ``load()`` raises the same error, so that a caller skipping bad frames
    can skip it and go on.
    """
    refs: list[FrameRef] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in SUFFIXES)
            if not files:
                raise FileNotFoundError(f"{path}: folder holds no depth frames ({', '.join(SUFFIXES)})")
        elif path.is_file():
            files = [path]
        else:
            raise FileNotFoundError(f"{path}: no such file or folder")
        for file in files:
            try:
                refs.extend(_expand(file, png_mode))
            except ValueError:
                if not defer_errors or file.suffix.lower() not in SUFFIXES:
                    raise
                refs.append(FrameRef(file, None, file.stem, png_mode))
    return refs


def _expand(path: Path, png_mode: PngMode) -> list[FrameRef]:
    suffix = path.suffix.lower()
    if suffix == ".h5":
        return [FrameRef(path, i, name) for i, name in enumerate(_itop_names(path))]
    if suffix == ".npy":
        shape = _load_npy(path).shape
        if len(shape) == 3 and shape[0] == 0:
            raise ValueError(f"{path}: the stack holds 0 frames")
        if len(shape) == 3:
            return [FrameRef(path, i, f"{path.stem}_{i:06d}") for i in range(shape[0])]
        return [FrameRef(path, None, path.stem)]
    if suffix not in SUFFIXES:
        raise ValueError(f"{path}: unsupported depth file type {suffix!r}; supported: {', '.join(SUFFIXES)}")
    return [FrameRef(path, None, path.stem, png_mode)]
