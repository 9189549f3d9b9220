"""Test helpers that damage files the way a disk or a copy can."""

from __future__ import annotations

import zipfile
from pathlib import Path


def flip_tensor_byte(path: Path, out: Path) -> None:
    """Copy the zip archive ``path`` to ``out`` with one byte of its largest member (a stored tensor) changed."""
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        member = max(archive.infolist(), key=lambda i: i.file_size)
    assert member.compress_type == zipfile.ZIP_STORED  # torch stores tensors uncompressed
    # the local header: 30 bytes, then the name (length at offset 26) and the extra field (offset 28)
    head = member.header_offset
    name_len, extra_len = (int.from_bytes(raw[head + i:head + i + 2], "little") for i in (26, 28))
    start = head + 30 + name_len + extra_len
    raw[start + member.file_size // 2] ^= 0x01
    out.write_bytes(raw)
