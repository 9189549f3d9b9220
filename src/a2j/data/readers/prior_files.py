"""Prior files: the centre (u, v, d) or box (x0, y0, x1, y1) of every frame of a split, as the
datasets and other methods ship them (``.mat``, ``.npy`` or text). Parsing only; priors computed
from labels or frames are :mod:`a2j.data.priors`'."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from a2j.data.readers.files import mat_array, parse_numbers

__all__ = ["CENTER_KEYS", "BOX_KEYS", "read_centers", "read_boxes"]

CENTER_KEYS = ("centre_pixel", "center_pixel")
BOX_KEYS = ("FRbndbox_test", "bndbox", "FRbndbox")


def _read_prior_file(path: str | Path, keys: tuple[str, ...], width: int, what: str, key: str | None) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} file not found")
    suffix = path.suffix.lower()
    if suffix == ".mat":
        field, values = mat_array(path, key or keys)
    elif suffix == ".npy":
        try:
            field, values = "array", np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as err:
            raise ValueError(f"{path}: not a readable .npy {what} array ({err})") from None
    else:
        field = "lines"
        try:
            with open(path, encoding="utf-8-sig") as f:  # -sig: a UTF-8 byte-order mark is not a character
                lines = f.read().splitlines()
        except UnicodeDecodeError as err:
            raise ValueError(f"{path}: not a text file ({err.reason} at byte {err.start})") from None
        while lines and not lines[-1].strip():
            lines.pop()
        numbered = [(i, s) for i, s in enumerate(lines, start=1) if not s.lstrip().startswith("#")]
        values = parse_numbers(path, [s for _, s in numbered], [i for i, _ in numbered], width)
    values = np.asarray(values)
    if values.dtype.kind not in "biuf":
        raise ValueError(f"{path}: field '{field}' holds {values.dtype} values, not numbers")
    values = values.astype(np.float64)
    if values.ndim == 3 and values.shape[1] == 1:  # V2V's N x 1 x 3
        values = values[:, 0]
    if values.ndim != 2 or values.shape[1] != width:
        raise ValueError(f"{path}: field '{field}' has shape {values.shape}, expected (N, {width}) {what}s")
    return values


def read_centers(path: str | Path, *, key: str | None = None) -> np.ndarray:
    """Centre priors (N, 3) as (u, v, d) from a ``.mat`` (``centre_pixel``), ``.npy`` or text file."""
    return _read_prior_file(path, CENTER_KEYS, 3, "centre", key)


def read_boxes(path: str | Path, *, key: str | None = None) -> np.ndarray:
    """Box priors (N, 4) as (x0, y0, x1, y1) from a ``.mat`` (``FRbndbox_test``/``bndbox``), ``.npy`` or text."""
    return _read_prior_file(path, BOX_KEYS, 4, "box", key)
