"""The one writer of files a user keeps: atomic for regular files, written through for pipes and
character devices, following symbolic links, and cleaning the temporaries a killed writer left."""

from __future__ import annotations

import json
import os
import shutil
import stat
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_write", "staged", "pid_alive", "write_json_atomic", "umask", "write_target"]

# A temporary a2j writes: ".NAME.PID.RANDOM.tmp" beside NAME (the PID tells a live writer from a dead one).
_TMP_SUFFIX = ".tmp"
# Temporaries without a PID (older a2j) count as abandoned when untouched for this long.
_UNNAMED_STALE_SECONDS = 600.0


def write_target(path: str | Path) -> tuple[Path, str]:
    """Where a write to ``path`` lands and how: ``(target, "replace")`` for a regular file or a new
    one (``target`` is the file a chain of symbolic links ends at), ``(target, "through")`` for a FIFO or
    a character device, which are written in place and never replaced by a regular file.

    IsADirectoryError for a folder; ValueError naming ``path`` for a socket or a block device
    (writing a disk image over a device is not what an output flag is for)."""
    path = Path(path)
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        return target, "replace"
    if stat.S_ISREG(mode):
        return target, "replace"
    if stat.S_ISFIFO(mode) or stat.S_ISCHR(mode):
        return target, "through"
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(21, "is a folder, not a file", str(path))
    kind = "a socket" if stat.S_ISSOCK(mode) else "a block device" if stat.S_ISBLK(mode) else "not a regular file"
    raise ValueError(f"{path}: is {kind}; refusing to write to it (name a regular file, a FIFO or a character device)")


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _clean_stale(target: Path) -> None:
    """Remove temporaries of ``target`` that a killed writer left (its PID gone, or an unnamed one
    untouched for 10 minutes); a live writer's temporary is left alone."""
    prefix = f".{target.name}."
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(_TMP_SUFFIX)):
            continue
        middle = name[len(prefix):-len(_TMP_SUFFIX)].split(".")
        try:
            if middle[0].isdigit() and len(middle) == 2:
                stale = not pid_alive(int(middle[0]))
            else:
                stale = time.time() - entry.stat(follow_symlinks=False).st_mtime > _UNNAMED_STALE_SECONDS
            if stale and entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
        except OSError:  # raced with its owner, or not ours to remove: leave it
            continue


def _named(err: OSError, path: Path) -> OSError:
    # a failed write (ENOSPC, EIO) names no file: name the one the user asked for
    if err.filename is None and err.errno is not None:
        return type(err)(err.errno, err.strerror, str(path))
    return err


@contextmanager
def atomic_write(path: str | Path, mode: str = "wb", *, fsync: bool = False) -> Iterator[IO]:
    """Open ``path`` for writing the way :func:`write_target` says: a regular file through a temporary
    beside it that is renamed over it on success; a FIFO or character device directly.

    The only way a2j writes a file a user keeps (results, reports, checkpoints, run files): a
    crash leaves the old file or the new one, never half of one, and never a regular file where a
    link, pipe or device was. ``fsync`` flushes the data to disk before the rename, for files that a
    power cut or ``kill -9`` must not lose (checkpoints).
    """
    path = Path(path)
    target, how = write_target(path)
    kwargs = {} if "b" in mode else {"encoding": "utf-8", "newline": "\n"}
    if how == "through":
        try:
            with open(target, mode, **kwargs) as handle:
                yield handle
        except OSError as err:
            raise _named(err, path) from err
        return
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _clean_stale(target)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.{os.getpid()}.", suffix=_TMP_SUFFIX)
    except OSError as err:  # name the file asked for, not the temporary beside it (a read-only folder)
        raise type(err)(err.errno, f"{err.strerror} (no file can be created in {target.parent})", str(path)) from err
    try:
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
            if fsync:
                handle.flush()
                os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~umask())  # mkstemp creates 0600; give the file normal permissions
        os.replace(tmp, target)
    except BaseException as err:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(err, OSError):
            raise _named(err, path) from err
        raise


@contextmanager
def staged(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``'s target, for an output that must pass a check before it
    replaces anything: write it there and check it; on a normal exit it takes ``path``'s place as
    :func:`atomic_write` would (links followed, a FIFO or character device gets its bytes); on an
    exception it is removed, and whatever was at ``path`` is left as it was."""
    path = Path(path)
    target, how = write_target(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _clean_stale(target)
        fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.{os.getpid()}.", suffix=_TMP_SUFFIX)
    except OSError as err:
        raise type(err)(err.errno, f"{err.strerror} (no file can be created in {target.parent})", str(path)) from err
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if how == "through":
            with open(tmp, "rb") as src, open(target, "wb") as dst:
                shutil.copyfileobj(src, dst)
        else:
            os.chmod(tmp, 0o666 & ~umask())
            os.replace(tmp, target)
    except OSError as err:
        raise _named(err, path) from err
    finally:
        tmp.unlink(missing_ok=True)


def write_json_atomic(path: str | Path, value: Any, *, indent: int = 2, undefined_as_null: bool = False,
                      key_per_line: bool = False) -> Path:
    """``value`` as standard JSON (trailing newline) to ``path`` through :func:`atomic_write`.

    ``key_per_line``: a dict with one top-level key per line and each value on its line (a frame's
    record: readable, and a diff shows which field changed).

    A NaN or inf is a ValueError naming ``path`` before anything is written: JSON has no such numbers.
    ``undefined_as_null``: a NaN is written as ``null`` instead — for metrics where NaN means "not
    defined" (a joint that no frame labels has no mean error); an infinity is still refused.
    """
    if undefined_as_null:
        value = _nan_to_none(value)
    try:
        if key_per_line:
            text = "{\n" + ",\n".join(f" {json.dumps(key)}: {json.dumps(item, allow_nan=False)}"
                                       for key, item in value.items()) + "\n}"
        else:
            text = json.dumps(value, indent=indent, allow_nan=False)
    except ValueError as err:
        raise ValueError(f"{path}: refusing to write a non-finite number ({err})") from None
    with atomic_write(path, "w") as f:
        f.write(text)
        f.write("\n")
    return Path(path)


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
