"""File-format helpers shared by the readers: PNG depth, .mat arrays, label text lines.

Every error names the file and the field (or line) that did not fit, so that a user with a
half-downloaded dataset learns what is wrong without reading code.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from a2j.data.readers.mat5 import check_mat5, is_mat5

__all__ = [
    "read_image",
    "read_depth_png",
    "check_image_size",
    "check_split",
    "load_mat",
    "open_h5",
    "h5_dataset",
    "h5_strings",
    "H5_ERRORS",
    "mat_array",
    "check_shape",
    "read_label_lines",
    "existing_files",
    "parse_numbers",
    "split_fields",
    "UnknownSplitError",
    "finite_depth",
    "check_png_header",
    "MAX_IMAGE_PIXELS",
]

#: Largest frame a2j decodes (width x height). Depth sensors give < 2 Mpx; a PNG header claiming
#: more is a damaged or hostile file, refused before OpenCV allocates for it.
MAX_IMAGE_PIXELS = 1 << 26
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: What h5py raises for a damaged HDF5 file: OSError (not HDF5, truncated, a bad chunk), KeyError
#: (an object header that does not parse, when opening ``f[name]``), RuntimeError (a bad link or
#: heap, from ``name in f``), ValueError (a stored number type NumPy has no dtype for). Found by
#: flipping bytes of ITOP files; none of them names the file.
H5_ERRORS = (OSError, KeyError, RuntimeError, ValueError)


@contextmanager
def open_h5(path: Path, what: str = "HDF5 file") -> Iterator:
    """``h5py.File(path, "r")`` for a ``with`` block; h5py's errors in the block (:data:`H5_ERRORS`)
    become a ValueError naming the file. Keep the block to HDF5 reads: a KeyError of other code in
    it would be reported as a damaged file too."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            yield f
    except H5_ERRORS as err:
        if isinstance(err, ValueError) and str(err).startswith(f"{path}:"):
            raise  # a2j's own check in the block, which names the file already
        raise ValueError(f"{path}: not a readable {what} ({type(err).__name__}: {err})") from err


def h5_strings(values: Iterable) -> list[str]:
    """HDF5 strings as ``str``: h5py gives bytes for fixed-length strings and for member names that
    are not UTF-8 (undecodable bytes become U+FFFD)."""
    return [v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v) for v in values]


def h5_dataset(path: Path, f, name: str, hint: str = ""):
    """The dataset ``f[name]`` (an ``h5py.Dataset``, not read yet); a ValueError naming the file and field
    when it is missing or, in a damaged file, opens as another kind of object (a group, a datatype)."""
    import h5py

    if name not in f:
        raise ValueError(f"{path}: field '{name}' missing{hint}; found {sorted(h5_strings(f.keys()))}")
    obj = f[name]
    if not isinstance(obj, h5py.Dataset):
        raise ValueError(f"{path}: field '{name}' is an HDF5 {type(obj).__name__}, not a dataset; the file is damaged")
    return obj


def finite_depth(depth: np.ndarray) -> np.ndarray:
    """``depth`` as float32 with every NaN/inf set to 0: a non-finite pixel is "no measurement".

    Float formats (.npy, MSRA .bin, ITOP .h5) can hold NaN where a sensor saw nothing; left in, one
    such pixel inside a crop turns every joint into NaN.
    """
    depth = np.asarray(depth, dtype=np.float32)
    bad = ~np.isfinite(depth)
    return np.where(bad, np.float32(0.0), depth) if bad.any() else depth


def check_png_header(path: Path, head: bytes) -> None:
    """Refuse a PNG whose IHDR chunk is truncated or claims a zero or oversized image."""
    if not head.startswith(_PNG_SIGNATURE):
        return
    if len(head) < 24 or head[12:16] != b"IHDR":
        raise ValueError(f"{path}: not a readable image (PNG header truncated or its IHDR chunk missing)")
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if width == 0 or height == 0 or width * height > MAX_IMAGE_PIXELS:
        raise ValueError(f"{path}: field 'IHDR' claims a {width}x{height} image; a2j reads frames of at most "
                         f"{MAX_IMAGE_PIXELS} pixels (damaged file?)")


def read_image(path: Path) -> np.ndarray:
    """The PNG (or any OpenCV image) as stored: (H, W) or (H, W, C), original dtype."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: file not found")
    with open(path, "rb") as f:
        check_png_header(Path(path), f.read(24))
    try:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error as err:  # e.g. a header OpenCV itself refuses
        raise ValueError(f"{path}: not a readable image ({' '.join(str(err).split())})") from None
    if img is None:
        raise ValueError(f"{path}: not a readable image (corrupt or truncated?)")
    return img


def read_depth_png(path: Path, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """A 16-bit single-channel depth PNG -> (H, W) float32 in the file's unit (mm)."""
    img = read_image(path)
    if img.ndim != 2 or img.dtype != np.uint16:
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise ValueError(f"{path}: expected a 16-bit single-channel depth PNG, "
                         f"got {img.dtype} with {channels} channels")
    check_image_size(path, img, image_size)
    return img.astype(np.float32)


def check_image_size(path: Path, img: np.ndarray, image_size: tuple[int, int] | None) -> None:
    """Raise ``"<file>: image is WxH, expected W'xH'"`` unless ``img`` (H, W, ...) is ``image_size`` (W, H)."""
    if image_size is not None and (img.shape[1], img.shape[0]) != tuple(image_size):
        W, H = image_size
        raise ValueError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, expected {W}x{H}")


class UnknownSplitError(ValueError):
    """A split name the dataset does not have: a usage error, not a finding about the folder."""


def check_split(dataset: str, split: str, splits: Sequence[str]) -> None:
    """Raise ``"<dataset>: unknown split ..."`` unless ``split`` is one of ``splits``."""
    if split not in splits:
        raise UnknownSplitError(f"{dataset}: unknown split {split!r}; expected one of {tuple(splits)}")


def load_mat(path: Path) -> dict[str, np.ndarray]:
    """Arrays of a MATLAB file: v5/v7 through SciPy, v7.3 (HDF5) through h5py.

    h5py sees MATLAB's column-major arrays with reversed axes; they are transposed back so both
    routes give the shapes MATLAB shows.
    """
    import io

    import scipy.io

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    with open(path, "rb") as f:
        header = f.read(128)
    source: str | io.BytesIO = str(path)
    if is_mat5(header):  # v7.3 (HDF5) and v4 files go to their readers unread
        raw = path.read_bytes()
        check_mat5(raw, str(path))  # SciPy's v5 reader segfaults on some corrupt tags
        source = io.BytesIO(raw)
    try:
        return {k: v for k, v in scipy.io.loadmat(source).items() if not k.startswith("__")}
    except NotImplementedError:  # MATLAB v7.3 is HDF5
        pass
    except Exception as err:  # SciPy raises many types for a broken file
        raise ValueError(f"{path}: not a readable .mat file ({err})") from err
    import h5py

    with open_h5(path, "MATLAB v7.3 (HDF5) file") as f:
        return {k: np.asarray(f[k]).T for k in f.keys() if isinstance(f[k], h5py.Dataset)}


def mat_array(path: Path, keys: Sequence[str] | str | None = None) -> tuple[str, np.ndarray]:
    """One numeric array of a .mat file: the first of ``keys`` present, or the only one.

    Returns ``(key, array)``.
    """
    content = load_mat(path)
    wanted = [keys] if isinstance(keys, str) else list(keys or [])
    for key in wanted:
        if key in content:
            return key, np.asarray(content[key])
    numeric = [k for k, v in content.items() if isinstance(v, np.ndarray) and v.dtype.kind in "iuf"]
    if not wanted and len(numeric) == 1:
        return numeric[0], np.asarray(content[numeric[0]])
    expected = f"field {' or '.join(repr(k) for k in wanted)}" if wanted else "exactly one numeric field"
    raise ValueError(f"{path}: expected {expected}, found fields {sorted(content)}")


def check_shape(path: Path, field: str, array: np.ndarray, expected: Sequence[int | None], text: str) -> None:
    """Raise ``"<file>: field '<f>' has shape (...), expected <text>"`` unless ``array`` fits.

    ``expected`` holds a size per axis, None for "any" (e.g. the frame count N).
    """
    ok = array.ndim == len(expected) and all(e is None or e == s for e, s in zip(expected, array.shape, strict=True))
    if not ok:
        raise ValueError(f"{path}: field '{field}' has shape {tuple(array.shape)}, expected {text}")


def read_label_lines(
    path: Path, num_values: int, *, allow_unlabelled: bool = False
) -> tuple[list[str], np.ndarray | None, np.ndarray]:
    """Lines ``<name> v1 ... vM``; blank lines and lines starting with '#' are skipped.

    Returns the names, the values (N, M) float64 and the 1-based line number of each row. With
    ``allow_unlabelled`` a file whose lines hold names only gives ``None`` values.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    names: list[str] = []
    rests: list[str] = []
    line_numbers: list[int] = []
    # utf-8-sig: a byte-order mark (Windows editors) is not part of the first name
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            stripped = line.strip()
            if not stripped or stripped.startswith("#"):
                continue
            parts = _separated(stripped).split(None, 1)
            names.append(parts[0])
            rests.append(parts[1] if len(parts) > 1 else "")
            line_numbers.append(number)
    numbers = np.asarray(line_numbers, dtype=np.int64)
    if allow_unlabelled and not any(rests):
        return names, None, numbers
    return names, parse_numbers(path, rests, line_numbers, num_values, with_name=True), numbers


_CSV_LINE = re.compile(r"[^\s,]+(?:\s*,\s*[^\s,]+)+")


def split_fields(line: str) -> list[str]:
    """The fields of a text line: comma-separated when commas separate every field (CSV), else
    whitespace-separated. A line mixing both (``1 2 1,5``) keeps ``1,5`` as one field, which is
    then refused as "not a number" instead of silently read as two values."""
    text = line.strip()
    if "," in text and _CSV_LINE.fullmatch(text):
        return [t.strip() for t in text.split(",")]
    return text.split()


def _separated(text: str) -> str:
    """``text`` with its fields joined by single spaces (see :func:`split_fields`)."""
    return " ".join(split_fields(text))


def existing_files(root: Path, relative: Sequence[str]) -> np.ndarray:
    """(N,) bool: which ``root/relative[i]`` exist, listing each folder once (fast on 300k lines)."""
    listing: dict[str, set[str]] = {}
    present = np.zeros(len(relative), dtype=bool)
    for i, rel in enumerate(relative):
        folder, _, name = rel.rpartition("/")
        if folder not in listing:
            try:
                listing[folder] = set(os.listdir(Path(root) / folder))
            except OSError:
                listing[folder] = set()
        present[i] = name in listing[folder]
    return present


def parse_numbers(
    path: Path, rows: Iterable[str], line_numbers: Sequence[int], num_values: int, *, with_name: bool = False
) -> np.ndarray:
    """Numbers separated by whitespace or commas, ``num_values`` per row -> (N, num_values) float64.

    The fast path hands all rows to NumPy's C parser; on failure the rows are scanned once to
    name the first bad line.
    """
    rows = [_separated(r) for r in rows]
    if not rows:
        return np.zeros((0, num_values), dtype=np.float64)
    try:
        with warnings.catch_warnings():  # an empty row is reported below, by its line
            warnings.simplefilter("ignore", UserWarning)
            values = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments=None)
        # loadtxt drops blank rows silently: the row count must match too.
        if values.shape == (len(rows), num_values):
            return values
    except ValueError:
        pass
    prefix = 1 if with_name else 0
    for row, number in zip(rows, line_numbers, strict=True):
        tokens = row.split()
        if len(tokens) != num_values:
            what = f"a name and {num_values} numbers" if with_name else f"{num_values} numbers"
            raise ValueError(f"{path}, line {number}: expected {what}, got {len(tokens) + prefix} fields")
        try:
            [float(t) for t in tokens]
        except ValueError:
            raise ValueError(f"{path}, line {number}: not a number in {row[:60]!r}") from None
    raise ValueError(f"{path}: could not parse the numbers")  # unreachable in practice
