"""A line on standard error whenever a command has printed nothing for a while (default 5 s), so
that long silent work (an int8 export ranking its layer groups, a probe, a model being read) is
never mistaken for a hang, on a terminal or in a cluster's log. Anything the command writes to
standard output or error (its own lines, tqdm's and Lightning's bars) resets the clock.

``A2J_HEARTBEAT_S`` sets the interval in seconds (``0`` turns the lines off).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import Any, TextIO

__all__ = ["Heartbeat", "INTERVAL_S"]

INTERVAL_S = 5.0


class _Watched:
    """A text stream that notes the time of every write and otherwise is the stream it wraps."""

    def __init__(self, stream: TextIO, beat: Heartbeat) -> None:
        self._stream, self._beat = stream, beat

    def write(self, text: str) -> int:
        if text:
            self._beat.last = time.monotonic()
        return self._stream.write(text)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


class Heartbeat:
    """While the ``with`` block runs: ``"{what}: still working (N s)"`` on standard error after every
    ``interval`` seconds without output."""

    def __init__(self, what: str, *, enabled: bool = True, interval: float | None = None) -> None:
        if interval is None:
            try:
                interval = float(os.environ.get("A2J_HEARTBEAT_S", INTERVAL_S))
            except ValueError:
                interval = INTERVAL_S
        self.what, self.interval = what, interval
        self.enabled = enabled and interval > 0
        self.last = self.start = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._streams: tuple[TextIO, TextIO] | None = None

    def __enter__(self) -> Heartbeat:
        if not self.enabled:
            return self
        self.last = self.start = time.monotonic()
        self._streams = (sys.stdout, sys.stderr)
        sys.stdout, sys.stderr = _Watched(sys.stdout, self), _Watched(sys.stderr, self)  # type: ignore[assignment]
        self._thread = threading.Thread(target=self._run, name="a2j-heartbeat", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        tick = min(0.5, self.interval / 4)
        while not self._stop.wait(tick):
            now = time.monotonic()
            if now - self.last >= self.interval:
                print(f"{self.what}: still working ({now - self.start:.0f} s)", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join()
        if self._streams is not None and isinstance(sys.stdout, _Watched) and isinstance(sys.stderr, _Watched):
            sys.stdout, sys.stderr = self._streams
