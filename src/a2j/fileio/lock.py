"""One writer per output folder: ``a2j synth``, ``data pack``, ``train``, ``predict`` and ``demo`` hold a
lock on the folder they fill, so that a second command into the same folder is refused at once
instead of mixing its files with the first one's.

The lock is ``flock`` on ``FOLDER/.a2j.lock``: the kernel drops it when its process ends, however it
ends (``kill -9`` included), so a killed writer's lock is simply taken over. The file holds who
holds it, for the second writer's message, and is removed when the holder is done. (``filelock``
truncates the file when it opens it, which would erase that note, and removing its file on release
needs the inode check below.) Where the OS has no ``flock`` (Windows) the folder is not locked."""

from __future__ import annotations

import errno
import json
import os
import socket
import stat
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_FILE", "FolderLocked", "lock_folder", "is_lock_file"]

LOCK_FILE = ".a2j.lock"


def is_lock_file(name: str) -> bool:
    """Whether a file name in an output folder is the lock's (checks for an empty folder skip it)."""
    return name == LOCK_FILE


class FolderLocked(ValueError):
    """Another a2j process is writing into this folder (exit 2: the user's choice of folder)."""


def _holder(path: Path) -> str:
    try:
        who = json.loads(path.read_text())
        return f"a2j {who['command']} (process {who['pid']} on {who['host']}, since {who['since']})"
    except (OSError, ValueError, KeyError, TypeError):  # not written yet, or being written
        return "another a2j process"


def _open_lock(path: Path) -> int:
    """``path`` opened (created) as a2j's lock file; never through a link and never a special file,
    since the note is written into it: a ValueError names what is there instead."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o644)
    except OSError as err:
        if err.errno == errno.ELOOP or path.is_symlink():
            raise ValueError(f"{path}: is a symbolic link, not a2j's lock file; a2j writes its lock note "
                             "there, so it does not follow the link: remove the link") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ValueError(f"{path}: is not a regular file, so not a2j's lock file; remove it")
    return fd


def _acquire(path: Path) -> int | None:
    """An open descriptor holding ``path``'s lock, or None when another process holds it."""
    while True:
        fd = _open_lock(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        # The holder before us removes the file as it lets go: a lock on that removed file would
        # admit a second writer beside one that creates the file anew. Take the lock of the file
        # the path names now.
        try:
            current = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            return fd
        os.close(fd)


def file_above(path: str | Path) -> Path | None:
    """The nearest existing parent of ``path`` when it is not a folder (``out.txt/b`` under a file)."""
    above = next((p for p in Path(path).parents if p.exists()), None)
    return None if above is None or above.is_dir() else above


def check_folder(folder: str | Path, option: str = "") -> Path:
    """A folder a command will create or fill: a ValueError for an existing non-folder or a path
    under a file, naming ``option`` (``--out``, ``trainer.run_dir``) when given."""
    folder = Path(folder)
    where = f"{option} {folder}" if option else str(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{where}: exists and is not a folder")
    above = file_above(folder)
    if above is not None:
        raise ValueError(f"{where}: {above} is a file, not a folder")
    return folder


@contextmanager
def lock_folder(folder: str | Path, command: str, option: str = "") -> Iterator[Path]:
    """Hold ``folder``'s lock (creating the folder) while the block runs; :class:`FolderLocked` naming
    the folder and its holder when another process holds it. ``command``: what this process is, for
    the message a second writer prints (``"train"``, ``"data pack"``); ``option``: the flag or key
    that named the folder, for the messages.

    A folder this call creates and the block leaves empty is removed again, so that a command that
    fails before writing anything leaves nothing."""
    folder = Path(folder)
    check_folder(folder, option)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    if fcntl is None:  # pragma: no cover - not POSIX
        yield folder
        return
    fd = _acquire(path)
    if fd is None:
        raise FolderLocked(f"{folder}: {_holder(path)} is writing into this folder; wait for it to end "
                           "or choose another folder")
    try:
        note = {"command": command, "pid": os.getpid(), "host": socket.gethostname(),
                "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        try:
            os.ftruncate(fd, 0)
            os.write(fd, (json.dumps(note) + "\n").encode())
        except OSError:  # the note is for the message only; a full disk must not stop the work
            pass
        yield folder
    finally:
        try:
            if os.lstat(path).st_ino == os.fstat(fd).st_ino:  # ours still (never a link put there since)
                os.unlink(path)  # while still holding it: see _acquire
        except OSError:
            pass
        os.close(fd)
        if created:
            try:
                folder.rmdir()  # only when empty
            except OSError:
                pass
