"""Atomic file writes shared by every stage (result files, reports and metadata are never left half-written),
and the integrity check of the zip archives torch writes."""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_write", "write_json_atomic", "umask", "check_zip_crc", "model_path"]


@contextmanager
def atomic_write(path: str | Path, mode: str = "wb", *, fsync: bool = False) -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success move it onto ``path`` atomically.

    The only way a2j writes a file a user keeps (results, reports, checkpoints, run files): a
    crash leaves the old file or the new one, never half of one. ``fsync`` flushes the data to
    disk before the rename, for files that a power cut or ``kill -9`` must not lose (checkpoints).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        kwargs = {} if "b" in mode else {"encoding": "utf-8", "newline": "\n"}
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
            if fsync:
                handle.flush()
                os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~umask())  # mkstemp creates 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException as err:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(err, OSError) and err.filename is None and err.errno is not None:
            # a failed write (ENOSPC, EIO) names no file: name the one the user asked for
            raise type(err)(err.errno, err.strerror, str(path)) from err
        raise


def write_json_atomic(path: str | Path, value: Any, *, indent: int = 2, undefined_as_null: bool = False) -> None:
    """``value`` as standard JSON (trailing newline) to ``path`` through :func:`atomic_write`.

    A NaN or inf is a ValueError naming ``path`` before anything is written: JSON has no such numbers.
    ``undefined_as_null``: a NaN is written as ``null`` instead — for metrics where NaN means "not
    defined" (a joint that no frame labels has no mean error); an infinity is still refused.
    """
    if undefined_as_null:
        value = _nan_to_none(value)
    try:
        text = json.dumps(value, indent=indent, allow_nan=False)
    except ValueError as err:
        raise ValueError(f"{path}: refusing to write a non-finite number ({err})") from None
    with atomic_write(path, "w") as f:
        f.write(text)
        f.write("\n")


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float):
        return None if value != value else value
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_nan_to_none(v) for v in value]
    return value


def umask() -> int:
    """The process's current umask (read without changing it for longer than a call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def model_path(path: str | Path) -> Path:
    """``path`` as a Path; FileNotFoundError when it is not a file (the one "checkpoint not found")."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    return path


def check_zip_crc(path: str | Path) -> None:
    """ValueError naming ``path`` when a zip archive (``torch.save``, TorchScript) fails its own CRC-32 check.

    torch's reader skips the checksums the writer stores, so a changed byte in a tensor's data loads
    as a silently different weight; reading the archive once more through :mod:`zipfile` (about a
    sixth of the time ``torch.jit.load`` takes) catches it. A file that is no zip archive (torch's
    legacy pickle format, before 1.6) has no checksums and passes. OSError (an unreadable disk) passes through.
    """
    if not zipfile.is_zipfile(path):
        return
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, EOFError, ValueError, NotImplementedError, zlib.error) as err:
        raise ValueError(f"{path}: a damaged zip archive ({type(err).__name__}: {err})") from None
    if bad is not None:
        raise ValueError(f"{path}: archive member {bad!r} fails its CRC-32 check; the file is corrupt "
                         "(copy, download or export it again)")
