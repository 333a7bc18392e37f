"""A point where a run holds still, so that whoever signals it (a test, a person at a debugger) acts at a
known moment instead of after a guessed delay.

With ``ASSISTRL_HOLD="ITERATION:PATH"`` in the environment, the driver loop stops in the first iteration
numbered ``ITERATION`` (of any repeat), after that iteration's training and before its evaluation: the
rows of every earlier iteration are written and the checkpoint holds iteration ``ITERATION - 1``. It
then writes one line ``"held REPEAT ITERATION\\n"`` to ``PATH`` (a file it creates, a FIFO, or the write
end of a pipe the caller passed down, ``/dev/fd/N``) and sleeps until a signal ends it. After
:data:`HOLD_S` seconds with no signal it goes on, so a hold nobody acts on only slows the run.

``ASSISTRL_HOLD="ray-started:PATH"`` holds instead at the moment the Ray executor's ``ray.init`` has
returned (Ray's processes are up, no actor yet), with the line ``"held ray-started"``
(:func:`hold_named`).

Before it writes the line it calls every function registered with :func:`before_hold` (the Ray executor
registers one that makes its watchdog record Ray's processes as they are at that moment) and says on
stderr, in one line naming the variable, that the run holds and how to release it: ``SIGUSR1`` ends the
hold and the run goes on (``kill -USR1 PID``); Ctrl-C or SIGTERM stops the run as anywhere else.
Without the variable, :func:`hold_point` returns at once and the run is unchanged. The variable is read
by the process that drives the run only: it is a hook for whoever starts that process, and trusts them.
A run checks it when it starts (:func:`check_hold`): a value that is not ``ITERATION:PATH``, or a
``PATH`` that cannot be written, is refused then, in one line naming the variable.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["ENV_VAR", "HOLD_S", "POINTS", "before_hold", "check_hold", "hold_named", "hold_point"]

#: the environment variable that asks for a hold: ``"ITERATION:PATH"``
ENV_VAR = "ASSISTRL_HOLD"
#: how long a hold lasts when no signal ends it, in seconds
HOLD_S = 600.0
#: the named points a run can hold at (besides an iteration number)
POINTS = ("ray-started",)

_BEFORE: list[Callable[[], None]] = []
_HELD = False  # one hold per process


def before_hold(fn: Callable[[], None]) -> None:
    """Call ``fn()`` at a hold, before the line that announces it is written (once per function)."""
    if fn not in _BEFORE:
        _BEFORE.append(fn)


#: what every refusal of the variable ends with
_WHAT = f"{ENV_VAR} is a test hook that holds a run inside an iteration; unset it to run without holds"


def _parse(value: str) -> tuple[int | str, str]:
    head, sep, path = value.partition(":")
    head = head.strip()
    if not sep or not (head.isdigit() or head in POINTS) or not path:
        raise ValueError(f"{ENV_VAR} = {value!r} is not allowed: must be ITERATION:PATH or one of "
                         f"{', '.join(POINTS)} then :PATH, e.g. 2:/tmp/held ({_WHAT})")
    return (int(head) if head.isdigit() else head), path


def _unwritable(path: str) -> str | None:
    """Why ``path`` cannot be opened for writing (None: it can, as far as the permissions say)."""
    if os.path.isdir(path):
        return "it is a folder"
    if os.path.exists(path):
        return None if os.access(path, os.W_OK) else "it is not writable"
    parent = os.path.dirname(path) or "."
    if not os.path.isdir(parent):
        return f"the folder {parent} does not exist"
    return None if os.access(parent, os.W_OK | os.X_OK) else f"the folder {parent} is not writable"


def check_hold() -> None:
    """Refuse, in one line naming :data:`ENV_VAR`, a value of it that is not ``ITERATION:PATH`` (or a point
    of :data:`POINTS` then ``:PATH``), or whose ``PATH`` cannot be written; unset, it passes. A run calls
    it when it starts, before any iteration."""
    value = os.environ.get(ENV_VAR)
    if not value:
        return
    _, path = _parse(value)
    why = _unwritable(path)
    if why is not None:
        raise ValueError(f"{ENV_VAR} = {value!r} is not allowed: cannot write {path} ({why}); {_WHAT}")


def hold_point(repeat: int, iteration: int) -> None:
    """Hold here if :data:`ENV_VAR` names ``iteration`` (see the module docstring); else return at once."""
    _hold(iteration, f"held {repeat} {iteration}", f"inside iteration {iteration} of repeat {repeat}")


def hold_named(point: str) -> None:
    """Hold here if :data:`ENV_VAR` names ``point`` (one of :data:`POINTS`); else return at once."""
    _hold(point, f"held {point}", f"at {point}")


def _hold(at_here: int | str, line: str, where: str) -> None:
    global _HELD
    value = os.environ.get(ENV_VAR)
    if not value or _HELD:
        return
    at, path = _parse(value)
    if at != at_here:
        return
    _HELD = True
    for fn in _BEFORE:
        fn()
    released: list[int] = []
    old: Any = None
    main = threading.current_thread() is threading.main_thread()
    if main:  # SIGUSR1 ends the hold (a signal's handler runs in the main thread only)
        old = signal.signal(signal.SIGUSR1, lambda signum, frame: released.append(signum))
    how = f"kill -USR1 {os.getpid()}" if main else f"wait {HOLD_S:.0f} s"
    try:
        print(f"assistrl: {ENV_VAR} = {value!r} holds this run {where} for up to {HOLD_S:.0f} s: release it with "
              f"{how} (Ctrl-C stops the run); unset {ENV_VAR} to run without holds", file=sys.stderr, flush=True)
        try:
            with open(path, "w") as f:
                f.write(line + "\n")
        except OSError as exc:
            raise ValueError(f"{ENV_VAR} = {value!r}: cannot write {path} ({exc.strerror or exc}); {_WHAT}") from None
        end = time.monotonic() + HOLD_S
        while not released and (left := end - time.monotonic()) > 0:
            time.sleep(min(left, 1.0))  # a signal's handler runs between two sleeps
    finally:
        if main:
            signal.signal(signal.SIGUSR1, old if old is not None else signal.SIG_DFL)
