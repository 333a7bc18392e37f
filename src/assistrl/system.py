"""What this machine offers a run: the cores this process may use and the memory the OS can still give.

The one place these are read: the executors size their shards and workers by :func:`cores_available`,
the spec's memory check and the replay buffers' warning compare with :func:`available_memory_bytes`, and
``figure.json`` records the cores. It imports nothing of assistrl.
"""

from __future__ import annotations

import os

__all__ = ["available_memory_bytes", "cores_available"]


def cores_available() -> int:
    """The cores this process may run on (its CPU affinity on Linux, else the machine's CPU count).

    >>> cores_available() >= 1
    True
    """
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def available_memory_bytes() -> int | None:
    """The memory the OS can still give this process (Linux: ``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None
