"""Prediction and ground-truth file formats.

Readers return a :class:`Keypoints` record (values (N, K, C) float64 plus where each frame came
from, so that later checks can name the file and line). Formats:

- community text: one line per test frame, ``u1 v1 d1 u2 v2 d2 ...`` (K x 3 numbers; K x 2 for
  2D datasets), in test-list order;
- HANDS2017 submission / annotation lines: ``frame/images/image_D%08d.png<TAB>x1 y1 z1 ...``
  (camera coordinates, mm);
- the A2J authors' ``.mat`` files: ``resultUVD`` (ITOP predictions: u, v px, depth m),
  ``keypoints3D`` (hands: u, v, d mm; ITOP: x, y, z m), ``keypointsTest``/``keypointsTrain``
  (K2HPD: u, v px);
- ITOP's ``*_labels.h5`` (``real_world_coordinates`` of the ``is_valid`` frames);
- a2j's own ``.npz``: array ``uvd`` (N, K, C), optional ``frames``, and a JSON ``metadata``
  string (format, version, dataset, joint_names, coords, units).

Text files: numbers are separated by whitespace or commas, a UTF-8 byte-order mark is ignored
and lines starting with ``#`` are comments (their numbers still count in messages). Every
value must be finite and at most ``MAX_COORDINATE`` in magnitude (a larger one is an overflow,
not a coordinate). Every writer is atomic (temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from a2j.data.readers.files import h5_dataset, h5_strings, load_mat, open_h5, split_fields
from a2j.data.specs import DatasetSpec, get_spec
from a2j.fileio import atomic_write, write_mat, write_npz

if TYPE_CHECKING:
    from a2j.data.specs import DatasetSpec

__all__ = [
    "Keypoints",
    "MAX_COORDINATE",
    "read_keypoints",
    "read_uvd_txt",
    "write_uvd_txt",
    "read_hands2017",
    "stated_coords",
    "written_by_a2j",
    "write_hands2017",
    "hands2017_frame_names",
    "read_keypoints_mat",
    "write_result_uvd_mat",
    "read_itop_labels_h5",
    "read_a2j_predictions",
    "write_a2j_predictions",
    "A2J_FORMAT",
]

A2J_FORMAT = "a2j-predictions"
A2J_FORMAT_VERSION = 1
HANDS2017_FRAME = "frame/images/image_D{:08d}.png"
#: Largest |coordinate| accepted in a file: pixels, mm and m all lie far below; 1e300 would turn
#: every error into inf and the report into non-standard JSON.
MAX_COORDINATE = 1e6

# Keys of the authors' .mat files -> coordinates they hold (None: decided from the values,
# because ``keypoints3D`` is u, v, d for the hand sets but x, y, z metres for ITOP).
MAT_KEYS: dict[str, str | None] = {
    "resultUVD": "uvd",
    "keypoints3D": None,
    "keypointsUVD": "uvd",
    "keypointsTest": "uv",
    "keypointsTrain": "uv",
    "joint_uvd": "uvd",  # NYU's joint_data.mat: (Kinect, N, 36, 3); Kinect 1 (frontal) is the protocol's
}


@dataclass
class Keypoints:
    """Joint coordinates read from one file.

    ``values`` (N, K, C) float64; ``coords`` is "uvd", "uv", "xyz" or None (not stated by the
    file). ``lines`` holds the 1-based text line of each frame; ``valid`` (N_all,) is ITOP's
    ``is_valid`` mask when ``values`` holds only the valid frames of a labels file.
    """

    values: np.ndarray
    coords: str | None
    path: Path
    frames: list[str] | None = None
    lines: np.ndarray | None = None
    valid: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.values.shape[0])

    def where(self, i: int) -> str:
        """Human location of frame ``i``: the file and its line or 0-based frame index."""
        if self.lines is not None:
            return f"{self.path}: line {int(self.lines[i])}"
        name = f" ({self.frames[i]})" if self.frames is not None else ""
        return f"{self.path}: frame {i} (0-based){name}"


# --------------------------------------------------------------------------- helpers
def _require_file(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    return path


def _text_lines(path: Path) -> list[str | None]:
    """The file's lines; comment lines (``#``) become None so that line numbers stay true."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a byte-order mark is not a character
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not a text file ({err.reason} at byte {err.start})") from None
    lines: list[str | None] = [None if s.lstrip().startswith("#") else s for s in text.splitlines()]
    while lines and (lines[-1] is None or not lines[-1].strip()):  # trailing blank lines carry no frame
        lines.pop()
    if not any(line is not None for line in lines):
        raise ValueError(f"{path}: file is empty" if not text.strip() else f"{path}: holds comment lines only")
    return lines


def _first_line(lines: list[str | None]) -> str:
    return next(line for line in lines if line is not None)


def _parse_rows(path: Path, rows: list[list[str]], line_nos: list[int], width: int) -> np.ndarray:
    """Token rows (all of length ``width``) -> (N, width) float64, naming the line of a bad value."""
    try:
        flat = np.array([t for row in rows for t in row], dtype=np.float64)
    except ValueError:
        flat = None
    if flat is None:  # find the first token that is not a number
        for row, no in zip(rows, line_nos, strict=True):
            for j, tok in enumerate(row):
                try:
                    float(tok)
                except ValueError:
                    hint = " (a decimal comma? write 1.5)" if "," in tok else ""
                    raise ValueError(f"{path}: line {no}, value {j + 1}: {tok!r} is not a number{hint}") from None
    values = flat.reshape(len(rows), width)
    bad = ~np.isfinite(values) | (np.abs(values) > MAX_COORDINATE)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        what = "is not a finite number" if not np.isfinite(values[i, j]) else \
            f"is beyond {MAX_COORDINATE:g} in magnitude (an overflow, not a coordinate)"
        raise ValueError(f"{path}: line {line_nos[i]}, value {j + 1}: {rows[i][j]!r} {what}")
    return values


def _split_numbers(
    path: Path, lines: list[str], *, named: bool, num_joints: int | Sequence[int] | None, dims: Sequence[int]
) -> tuple[np.ndarray, list[int], list[str], int]:
    """Split text lines into tokens, checking that every line has the same, expected count."""
    rows: list[list[str]] = []
    names: list[str] = []
    nos: list[int] = []
    counts = (num_joints,) if isinstance(num_joints, int) else tuple(num_joints or ())
    allowed = {k * c for k in counts for c in dims} if counts else None
    width = None
    for no, line in enumerate(lines, 1):
        if line is None:  # a comment
            continue
        if not line.strip():
            raise ValueError(f"{path}: line {no} is empty (expected one line per test frame)")
        tokens = split_fields(line)
        if named:
            names.append(tokens[0])
            tokens = tokens[1:]
        n = len(tokens)
        if width is None:
            if allowed is not None and n not in allowed:
                want = " or ".join(f"{k} joints x {c} = {k * c}" for k in counts for c in dims)
                raise ValueError(f"{path}: line {no} has {n} numbers; expected {want}")
            if allowed is None and (n == 0 or n % dims[0]):
                raise ValueError(f"{path}: line {no} has {n} numbers, not a multiple of {dims[0]}")
            width = n
        elif n != width:
            raise ValueError(f"{path}: line {no} has {n} numbers but line {nos[0]} has {width}")
        rows.append(tokens)
        nos.append(no)
    return _parse_rows(path, rows, nos, width), nos, names, width


def _check_array(path: Path, values: np.ndarray, what: str) -> np.ndarray:
    if values.dtype.kind not in "biuf":
        raise ValueError(f"{path}: {what} holds {values.dtype} values, not numbers")
    values = values.astype(np.float64)  # uint8 K2HPD labels would wrap around in a subtraction
    if values.ndim != 3 or values.shape[-1] not in (2, 3):
        raise ValueError(f"{path}: {what} has shape {values.shape}, expected (frames, joints, 2 or 3)")
    if values.shape[0] == 0:
        raise ValueError(f"{path}: {what} holds 0 frames")
    bad = ~np.isfinite(values) | (np.abs(values) > MAX_COORDINATE)
    if bad.any():
        i, k, c = np.argwhere(bad)[0]
        extra = "" if not np.isfinite(values[i, k, c]) else f", beyond {MAX_COORDINATE:g} (an overflow)"
        raise ValueError(f"{path}: {what} frame {i} (0-based), joint {k}, coordinate {c} is {values[i, k, c]}{extra}")
    return values


# --------------------------------------------------------------------------- community text
def read_uvd_txt(
    path: str | Path, num_joints: int | Sequence[int] | None = None, dims: Sequence[int] = (3,)
) -> Keypoints:
    """Community text format -> Keypoints (N, K, C). ``num_joints``: accepted joint count(s);
    ``dims``: accepted numbers per joint (the first that fits is used)."""
    path = _require_file(path)
    values, nos, _, width = _split_numbers(path, _text_lines(path), named=False, num_joints=num_joints, dims=dims)
    counts = (num_joints,) if isinstance(num_joints, int) else tuple(num_joints or ())
    c = next(c for c in dims if width % c == 0 and (not counts or width // c in counts))
    coords = "uvd" if c == 3 else "uv"
    return Keypoints(values.reshape(len(nos), width // c, c), coords, path, lines=np.asarray(nos))


# In a header: written by `a2j test` from a model's output (in the model's unit by construction), so
# scored as written, without the unit check a user's file gets.
WRITTEN_BY_A2J = "written by a2j test"


def write_uvd_txt(path: str | Path, uvd: np.ndarray, fmt: str = "%.6f", *, header: str | None = None) -> None:
    """Write (N, K, C) as one line per frame (the community format), atomically; ``header``: a first
    ``#`` line (NumPy's and a2j's readers skip it)."""
    uvd = np.asarray(uvd, dtype=np.float64)
    if uvd.ndim != 3 or not np.isfinite(uvd).all():
        raise ValueError(f"{path}: refusing to write: need finite (N, K, C) values, got shape {uvd.shape}")
    with atomic_write(path, "w") as f:
        if header:
            f.write(f"# {header}\n")
        np.savetxt(f, uvd.reshape(len(uvd), -1), fmt=fmt, delimiter=" ")


def written_by_a2j(path: str | Path) -> bool:
    """Whether a prediction file says ``a2j test`` wrote it: in a text header, in an ``.npz``'s metadata
    (``written_by``), in a ``.mat``'s header. Such a file is scored as written (the model's own unit)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                return json.loads(str(npz["metadata"])).get("written_by") == WRITTEN_BY_A2J
        with open(path, "rb") as f:
            head = f.read(512)
    except (OSError, KeyError, ValueError, AttributeError):
        return False
    if path.suffix.lower() == ".mat":
        return b"Platform: " + WRITTEN_BY_A2J.encode() in head[:116]
    return any(line.lstrip().startswith(b"#") and WRITTEN_BY_A2J.encode() in line for line in head.splitlines()[:5])


# --------------------------------------------------------------------------- HANDS2017
def hands2017_frame_names(n: int, start: int = 1) -> list[str]:
    """Frame names of the HANDS2017 frame-based test set, ``frame/images/image_D00000001.png`` ..."""
    return [HANDS2017_FRAME.format(i) for i in range(start, start + n)]


def read_hands2017(path: str | Path, num_joints: int | Sequence[int] | None = None) -> Keypoints:
    """``name<TAB>x1 y1 z1 ...`` lines (submission) or ``name x1 ...`` (annotation) -> xyz Keypoints."""
    path = _require_file(path)
    values, nos, names, width = _split_numbers(path, _text_lines(path), named=True, num_joints=num_joints, dims=(3,))
    first_line: dict[str, int] = {}
    for name, no in zip(names, nos, strict=True):
        if name in first_line:
            raise ValueError(f"{path}: line {no}: frame {name!r} is listed twice (also line {first_line[name]})")
        first_line[name] = no
    stated = stated_coords(path)
    return Keypoints(values.reshape(len(nos), width // 3, 3), stated or "xyz", path, frames=names,
                     lines=np.asarray(nos), metadata={"named_lines": True, "stated_coords": stated})


def stated_coords(path: str | Path) -> str | None:
    """What a ``#`` header of a text file says its numbers are: ``x1 y1 z1`` -> "xyz", ``u1 v1 d1`` -> "uvd"
    (as a2j's writers state them), else None."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            head = [line for _, line in zip(range(5), f, strict=False) if line.lstrip().startswith("#")]
    except OSError:
        return None
    text = " ".join(head)
    return "xyz" if "x1 y1 z1" in text else "uvd" if "u1 v1 d1" in text else None


def write_hands2017(
    path: str | Path, xyz: np.ndarray, frames: Sequence[str] | None = None, fmt: str = "%.4f", *,
    header: bool = False,
) -> None:
    """Write the HANDS2017 submission: ``frame<TAB>x1 y1 z1 ...`` (camera mm), atomically. ``header``: a
    first line ``# frame x1 y1 z1 ...`` saying so (for the datasets whose own named lines are u, v, d;
    the challenge's submission has none)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[-1] != 3 or not np.isfinite(xyz).all():
        raise ValueError(f"{path}: refusing to write: need finite (N, K, 3) camera coordinates, got {xyz.shape}")
    frames = list(frames) if frames is not None else hands2017_frame_names(len(xyz))
    if len(frames) != len(xyz):
        raise ValueError(f"{path}: {len(frames)} frame names for {len(xyz)} frames")
    with atomic_write(path, "w") as f:
        if header:
            f.write(f"# frame x1 y1 z1 ... (camera mm); {WRITTEN_BY_A2J}\n")
        for name, row in zip(frames, xyz.reshape(len(xyz), -1), strict=True):
            f.write(name + "\t" + " ".join(fmt % v for v in row) + "\n")


# --------------------------------------------------------------------------- .mat / .h5
def read_keypoints_mat(path: str | Path) -> Keypoints:
    """The authors' ``.mat`` label / result files and NYU's ``joint_data.mat`` (see ``MAT_KEYS``)."""
    path = _require_file(path)
    mat = load_mat(path)
    key = next((k for k in MAT_KEYS if k in mat), None)
    if key is None:
        raise ValueError(f"{path}: no known keypoint variable ({', '.join(MAT_KEYS)}); found: {', '.join(mat)}")
    values = np.asarray(mat[key])
    if key == "joint_uvd" and values.ndim == 4:
        values = values[0]  # Kinect 1
    values = _check_array(path, values, f"variable {key!r}")
    coords = MAT_KEYS[key]
    if coords is not None and len(coords) != values.shape[-1]:
        raise ValueError(f"{path}: variable {key!r} has {values.shape[-1]} coordinates, expected {coords}")
    return Keypoints(values, coords, path, metadata={"key": key})


def write_result_uvd_mat(path: str | Path, uvd: np.ndarray, *, platform: str = "a2j") -> None:
    """Write ITOP predictions as the authors' ``resultUVD`` (N, 15, 3: u, v px, depth m), atomically;
    ``platform`` goes into the .mat header."""
    uvd = np.asarray(uvd, dtype=np.float64)
    if uvd.ndim != 3 or uvd.shape[-1] != 3 or not np.isfinite(uvd).all():
        raise ValueError(f"{path}: refusing to write: need finite (N, K, 3) values, got shape {uvd.shape}")
    write_mat(path, {"resultUVD": uvd}, platform=platform)


def read_itop_labels_h5(path: str | Path) -> Keypoints:
    """ITOP ``*_labels.h5``: ``real_world_coordinates`` (metres) of the ``is_valid`` frames only."""
    path = _require_file(path)
    with open_h5(path, "ITOP labels file (HDF5)") as h5:
        missing = [k for k in ("is_valid", "real_world_coordinates") if k not in h5]
        if missing:
            raise ValueError(f"{path}: missing field(s) {', '.join(missing)} of an ITOP labels file")
        valid = np.asarray(h5_dataset(path, h5, "is_valid")[()]).astype(bool).reshape(-1)
        xyz = np.asarray(h5_dataset(path, h5, "real_world_coordinates")[()])
        ids = h5_strings(np.asarray(h5_dataset(path, h5, "id")[()]).reshape(-1)) if "id" in h5 else None
    if len(valid) != len(xyz):
        raise ValueError(f"{path}: is_valid has {len(valid)} entries but real_world_coordinates {len(xyz)} frames")
    values = _check_array(path, xyz[valid], "real_world_coordinates")
    frames = [n for n, ok in zip(ids, valid, strict=True) if ok] if ids is not None else None
    return Keypoints(values, "xyz", path, frames=frames, valid=valid)


# --------------------------------------------------------------------------- a2j's own format
def write_a2j_predictions(
    path: str | Path,
    uvd: np.ndarray,
    *,
    dataset: str | DatasetSpec,
    frames: Sequence[str] | None = None,
    metadata: dict[str, Any] | None = None,
) -> None:
    """Write a2j's ``.npz``: ``uvd`` (N, K, C) in image pixels + the dataset's depth unit, atomically.

    ``dataset``: a name in ``DATASETS`` or a ``DatasetSpec`` (custom datasets read from a meta.json).
    """
    spec = dataset if isinstance(dataset, DatasetSpec) else get_spec(dataset)
    uvd = np.asarray(uvd, dtype=np.float64)
    if uvd.ndim != 3 or uvd.shape[1] != spec.num_joints or not np.isfinite(uvd).all():
        raise ValueError(
            f"{path}: refusing to write: need finite (N, {spec.num_joints}, C) values for {spec.name}, got {uvd.shape}"
        )
    meta = {
        "format": A2J_FORMAT,
        "version": A2J_FORMAT_VERSION,
        "dataset": spec.name,
        "joint_names": list(spec.joint_names),
        "coords": "uvd" if uvd.shape[-1] == 3 else "uv",
        "units": {"u": "px", "v": "px", "d": spec.depth_unit},
        **(metadata or {}),
    }
    arrays: dict[str, np.ndarray] = {"uvd": uvd, "metadata": np.asarray(json.dumps(meta))}
    if frames is not None:
        if len(frames) != len(uvd):
            raise ValueError(f"{path}: {len(frames)} frame names for {len(uvd)} frames")
        arrays["frames"] = np.asarray(list(frames), dtype=str)
    write_npz(path, arrays, compressed=True)


def read_a2j_predictions(path: str | Path) -> Keypoints:
    """Read a2j's ``.npz`` predictions (see :func:`write_a2j_predictions`)."""
    path = _require_file(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            if not hasattr(npz, "files") or "uvd" not in npz or "metadata" not in npz:
                raise ValueError(f"{path}: not an a2j predictions file (needs arrays 'uvd' and 'metadata')")
            values = np.asarray(npz["uvd"])
            meta = json.loads(str(npz["metadata"]))
            frames = [str(f) for f in npz["frames"]] if "frames" in npz else None
    except ValueError as err:
        if str(err).startswith(str(path)):
            raise
        raise ValueError(f"{path}: cannot read as an a2j .npz predictions file ({err})") from None
    except Exception as err:  # a damaged zip: BadZipFile, zlib.error, EOFError, OSError, ...
        raise ValueError(f"{path}: cannot read as an a2j .npz predictions file ({type(err).__name__}: "
                         f"{err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: array 'metadata' is not a JSON object")
    if meta.get("format") != A2J_FORMAT:
        raise ValueError(f"{path}: metadata field 'format' is {meta.get('format')!r}, expected {A2J_FORMAT!r}")
    values = _check_array(path, values, "array 'uvd'")
    return Keypoints(values, meta.get("coords", "uvd"), path, frames=frames, metadata=meta)


# --------------------------------------------------------------------------- dispatch
def read_keypoints(
    path: str | Path, *, num_joints: int | Sequence[int] | None = None, dims: Sequence[int] = (3,)
) -> Keypoints:
    """Read any supported file, chosen by suffix (``.mat``, ``.h5``, ``.npz``) or, for text, by its
    first token (a number: community format; a name: HANDS2017 lines)."""
    path = _require_file(path)
    suffix = path.suffix.lower()
    if suffix == ".mat":
        return read_keypoints_mat(path)
    if suffix in (".h5", ".hdf5"):
        return read_itop_labels_h5(path)
    if suffix == ".npz":
        return read_a2j_predictions(path)
    first = split_fields(_first_line(_text_lines(path)))
    if first and _is_frame_name(first[0]):
        return read_hands2017(path, num_joints=num_joints)
    return read_uvd_txt(path, num_joints=num_joints, dims=dims)


def _is_frame_name(token: str) -> bool:
    # An image path such as ``frame/images/image_D00000001.png``; a stray word in a numeric file
    # is left to the numeric reader, which names its line and position.
    try:
        float(token)
        return False
    except ValueError:
        return "." in token or "/" in token
