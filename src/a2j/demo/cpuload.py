"""How busy the CPU is (from ``/proc/stat``), for the demo's note that a busy machine wants ``--threads 1``."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

__all__ = ["busy_cores", "cpu_counters", "cores_in_use", "load_average"]


def busy_cores(before: Sequence[int], after: Sequence[int], cpus: int) -> float:
    """Cores in use between two readings of ``/proc/stat``'s aggregate ``cpu`` line (its first 8
    counters: user nice system idle iowait irq softirq steal; time stolen by a hypervisor is busy)."""
    delta = [b - a for a, b in zip(before[:8], after[:8], strict=True)]
    total = sum(delta)
    if total <= 0:
        return 0.0
    return cpus * (total - delta[3] - delta[4]) / total


def cpu_counters(proc_stat: str, cpus: set[int] | None = None) -> list[int]:
    """The 8 counters of ``/proc/stat`` text summed over the per-core lines ``cpuN`` of ``cpus`` (the
    cores this process may run on), or its aggregate ``cpu`` line when ``cpus`` is None."""
    total = [0] * 8
    for line in proc_stat.splitlines():
        name, *values = line.split()
        if not name.startswith("cpu"):
            continue
        core = name[3:]
        if (cpus is None and core == "") or (cpus is not None and core.isdigit() and int(core) in cpus):
            total = [t + int(v) for t, v in zip(total, values[:8], strict=True)]
    return total


def cores_in_use(seconds: float = 0.5) -> float | None:
    """Cores other processes use now on the cores this one may run on (its CPU affinity: a
    container's or taskset's cores, not the host's), or None without ``/proc/stat``. This process
    sleeps while it measures. Not the load average: a 1-minute average still counts a job that
    ended seconds ago. A CPU quota without a core set is not seen (the note is advice only)."""
    try:
        cpus: set[int] | None = set(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on every platform
        cpus = None

    def read() -> list[int]:
        with open("/proc/stat") as f:
            return cpu_counters(f.read(), cpus)

    try:
        before = read()
        time.sleep(seconds)
        after = read()
    except (OSError, ValueError):  # not Linux, or an unexpected format
        return None
    return busy_cores(before, after, len(cpus) if cpus else os.cpu_count() or 1)


def load_average() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):  # not on every platform
        return None
