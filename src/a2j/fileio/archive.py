"""Reading the files a user hands over: the one "checkpoint not found", and the CRC check of the
zip archives torch writes."""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

__all__ = ["model_path", "check_zip_crc"]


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
