"""Ray's processes end with the driver that started them, however the driver ends.

When ``assistrl train --backend ray`` starts Ray itself, Ray's GCS and raylet die with the driver, but
its per-node agents (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``) are reparented to init and
linger on their own: measured on the 2-core VM with Ray 2.60, about 40 s after a SIGKILL of the
driver. :func:`start_reaper` starts this module as a small watchdog process in a process group of
its own (``start_new_session``: the signals that stop the driver's process group leave it to clean
up): every half second it records the driver's descendants that are Ray's (by their command line),
and once the driver is gone it sends SIGKILL to each of them that is still the same process (its start
time unchanged). When the driver
stops Ray itself (``assistrl.executors.ray.shutdown``) it stops the watchdog first, which then kills
nothing.

The driver starts the watchdog before ``ray.init``, so Ray's agents are watched from their first
moment; in its first :data:`FAST_S` seconds, while Ray starts, the watchdog looks every
:data:`FAST_POLL_S` seconds. A line ``scan`` on the watchdog's standard input makes it look at once and
answer ``seen N`` (the Ray processes it would end) on its standard output: :func:`scan` is how a driver
makes sure its watchdog knows every process Ray has started so far (``run/holdpoint.py`` calls it before a
hold). The end of its standard input tells it that the driver may be gone, and it looks at once.

Linux only (it reads ``/proc``); elsewhere :func:`start_reaper` starts nothing. It imports nothing but
the standard library, so it starts in a fraction of a second.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time

__all__ = ["scan", "start_reaper"]

#: seconds between two looks at the driver and its descendants
POLL_S = 0.5
#: seconds between two looks in the watchdog's first :data:`FAST_S` seconds, while Ray starts its processes
FAST_POLL_S = 0.05
FAST_S = 30.0


def _stat(pid: int) -> tuple[int, int] | None:
    """``(parent pid, start time)`` of process ``pid`` from ``/proc/PID/stat``, or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            text = f.read().decode(errors="replace")
    except OSError:
        return None
    fields = text[text.rfind(")") + 2:].split()  # after the command name, which may hold spaces
    return int(fields[1]), int(fields[19])


#: the folders a path inside an installed ``ray`` package has in it
_RAY_PACKAGE = ("/site-packages/ray/", "/dist-packages/ray/")


def _cmdline(pid: int) -> list[str]:
    """The command line of process ``pid`` (``/proc/PID/cmdline``); empty if it is gone."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [a for a in f.read().decode(errors="replace").split("\0") if a]
    except OSError:
        return []


def _is_ray(argv: list[str]) -> bool:
    """Whether the command line ``argv`` is one of Ray's processes, from its first moment: it set its title
    to ``ray::...`` (the agents and the actors, once they have renamed themselves), or it runs a program
    under a ``ray/`` folder as the program itself or as the script of an interpreter (``gcs_server``,
    ``raylet``, ``python3 -u .../ray/dashboard/agent.py``, ``.../ray/_private/runtime_env/agent/main.py``,
    a worker), or any of its arguments is a path inside an installed ``ray`` package.

    >>> _is_ray(["/usr/bin/python3", "-u", "/venv/lib/python3.11/site-packages/ray/dashboard/agent.py"])
    True
    >>> _is_ray(["python", "-m", "pytest", "--out", "/data/ray/run"]), _is_ray([])
    (False, False)
    """
    if not argv:
        return False
    return (argv[0].startswith("ray::") or any("/ray/" in a for a in argv[:3])
            or any(part in a for a in argv for part in _RAY_PACKAGE))


def _descendants(root: int) -> dict[int, int]:
    """Every living descendant of ``root``: ``{pid: start time}``."""
    children: dict[int, list[int]] = {}
    start: dict[int, int] = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        st = _stat(int(name))
        if st is not None:
            children.setdefault(st[0], []).append(int(name))
            start[int(name)] = st[1]
    out: dict[int, int] = {}
    todo = [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in out:
                out[child] = start[child]
                todo.append(child)
    return out


def watch(driver: int) -> None:
    """The watchdog's body: follow ``driver``'s descendants; when it is gone, SIGKILL those still alive."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # the driver stops Ray itself: nothing to do
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    first = _stat(driver)
    if first is None:
        return
    known: dict[int, int] = {}

    def record() -> None:
        # Ray's processes only: whatever else the driver started (a user's own children) is left alone
        known.update({pid: st for pid, st in _descendants(driver).items()
                      if pid != os.getpid() and _is_ray(_cmdline(pid))})

    started = time.monotonic()
    stdin: int | None = sys.stdin.fileno() if sys.stdin is not None else None
    while True:
        now = _stat(driver)
        if now is None or now[1] != first[1]:
            break
        record()
        wait = FAST_POLL_S if time.monotonic() - started < FAST_S else POLL_S
        if stdin is None:
            time.sleep(wait)
            continue
        ready, _, _ = select.select([stdin], [], [], wait)
        if not ready:
            continue
        line = os.read(stdin, 64)
        if not line:  # the driver closed its end or is gone: look now, then by the clock only
            stdin = None
            continue
        if b"scan" in line:
            record()
            os.write(sys.stdout.fileno(), f"seen {len(known)}\n".encode())
    for pid, started_at in known.items():
        st = _stat(pid)
        if st is not None and st[1] == started_at:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


def scan(reaper: subprocess.Popen[bytes] | None) -> int:
    """Make the watchdog ``reaper`` record Ray's processes as they are now; the number it watches
    (0 without a watchdog, or when it no longer answers)."""
    if reaper is None or reaper.stdin is None or reaper.stdout is None or reaper.poll() is not None:
        return 0
    try:
        reaper.stdin.write(b"scan\n")
        reaper.stdin.flush()
        answer = reaper.stdout.readline().split()
    except OSError:
        return 0
    return int(answer[1]) if len(answer) == 2 and answer[1].isdigit() else 0


def start_reaper() -> subprocess.Popen[bytes] | None:
    """Start the watchdog of this process's descendants (see the module docstring); None off Linux."""
    if not sys.platform.startswith("linux") or not os.path.isdir("/proc"):
        return None
    return subprocess.Popen([sys.executable, "-c", "import sys; from assistrl.executors.reaper import watch; "
                             "watch(int(sys.argv[1]))", str(os.getpid())],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            start_new_session=True, close_fds=True)


if __name__ == "__main__":  # pragma: no cover - started by start_reaper
    watch(int(sys.argv[1]))
