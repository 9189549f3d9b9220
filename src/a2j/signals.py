"""SIGTERM treated as Ctrl-C: what Slurm, Kubernetes and ``timeout`` send before they stop a job.

:func:`install` makes SIGTERM raise :class:`Terminated`, a ``KeyboardInterrupt``, so that every
command saves and stops exactly as it does at a Ctrl-C; :func:`exit_status` is then 143 (128 + 15)
instead of 130. Training's own handler (``a2j.training.callbacks.stop_on_sigint``) takes both
signals while it runs and records which one came here too.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

__all__ = ["Terminated", "install", "note", "exit_status", "received"]

_received: list[int] = []


class Terminated(KeyboardInterrupt):
    """The process got SIGTERM; raised where a Ctrl-C would raise KeyboardInterrupt."""


def note(signum: int) -> None:
    """Record that ``signum`` asked the process to stop (the exit status follows the first)."""
    _received.append(int(signum))


def received() -> int | None:
    """The first stopping signal this process got, or None."""
    return _received[0] if _received else None


def _raise(signum: int, frame: Any) -> None:
    note(signum)
    raise Terminated(f"signal {signum}")


def install() -> None:
    """SIGTERM -> :class:`Terminated` (main thread only, where Python delivers signals); forgets
    earlier signals, for a fresh command in the same process."""
    _received.clear()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise)


def exit_status() -> int:
    """143 after SIGTERM, 130 after Ctrl-C (or nothing recorded)."""
    return 128 + signal.SIGTERM if received() == signal.SIGTERM else 130
