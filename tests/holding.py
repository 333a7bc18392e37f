"""Start a run that holds still at a known iteration (``ASSISTRL_HOLD``, src/assistrl/run/holdpoint.py), and
wait for it to say it holds: the tests that kill or interrupt a run act on that event, never after a
sleep or a poll of its files, so they pass on a machine of any speed. A held run also says so on stderr,
in one line naming ASSISTRL_HOLD (:func:`without_hold_line` leaves it out of what a test reads)."""

from __future__ import annotations

import os
import select
import subprocess
import time
from typing import Any

#: how long a test waits for a run to reach its hold before it fails (a failure bound, not a rhythm)
REACH_S = 600.0


def start_held(cmd: list[str], iteration: int | str, env: dict[str, str] | None = None,
               **popen: Any) -> subprocess.Popen:
    """``subprocess.Popen(cmd)`` with a hold at ``iteration``; returns once the run holds there: the rows of
    iterations ``0 .. iteration - 1`` are written and it is inside ``iteration`` (trained, not evaluated).
    Fails (AssertionError, with the run's stderr if it was piped) if the run ends first."""
    r, w = os.pipe()
    env = {**(os.environ if env is None else env), "ASSISTRL_HOLD": f"{iteration}:/dev/fd/{w}"}
    proc = subprocess.Popen(cmd, env=env, pass_fds=(w,), **popen)
    os.close(w)
    line = b""
    try:
        end = time.monotonic() + REACH_S
        while not line.endswith(b"\n"):
            ready, _, _ = select.select([r], [], [], max(0.0, end - time.monotonic()))
            chunk = os.read(r, 256) if ready else b""
            if not chunk:  # every writer gone (the run ended or failed) or the bound passed
                break
            line += chunk
    finally:
        os.close(r)
    if not line.startswith(b"held"):
        err = ""
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        if popen.get("stderr") == subprocess.PIPE and proc.stderr is not None:
            data = proc.stderr.read()
            err = (data.decode() if isinstance(data, bytes) else data)[-2000:]
        raise AssertionError(f"the run ended (status {proc.returncode}) before its hold at iteration {iteration}: "
                             f"{err}")
    assert line.split()[-1] == str(iteration).encode(), line
    return proc


def without_hold_line(err: str) -> str:
    """``err`` (a held run's stderr) without the line in which the run says it holds (it names ASSISTRL_HOLD)."""
    return "".join(ln for ln in err.splitlines(keepends=True) if "ASSISTRL_HOLD" not in ln)


def ended(pids: list[int], bound: float = 60.0) -> list[int]:
    """Wait until each of ``pids`` (any processes, not only this one's children) has ended, or ``bound``
    seconds in all have passed; the pids still running. Each wait is on the process's ``pidfd``, which
    becomes readable the moment it ends: the wait lasts as long as the processes take, no longer."""
    end = time.monotonic() + bound
    left = []
    for pid in pids:
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            continue
        try:
            if not select.select([fd], [], [], max(0.0, end - time.monotonic()))[0]:
                left.append(pid)
        finally:
            os.close(fd)
    return left
