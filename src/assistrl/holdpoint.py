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
registers one that makes its watchdog record Ray's processes as they are at that moment). Without the
variable, :func:`hold_point` returns at once and the run is unchanged. The variable is read by the
process that drives the run only: it is a hook for whoever starts that process, and trusts them.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

__all__ = ["ENV_VAR", "HOLD_S", "POINTS", "before_hold", "hold_named", "hold_point"]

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


def _parse(value: str) -> tuple[int | str, str]:
    head, sep, path = value.partition(":")
    head = head.strip()
    if not sep or not (head.isdigit() or head in POINTS) or not path:
        raise ValueError(f"{ENV_VAR} = {value!r} is not allowed: must be ITERATION:PATH or one of "
                         f"{', '.join(POINTS)} then :PATH, e.g. 2:/tmp/held")
    return (int(head) if head.isdigit() else head), path


def hold_point(repeat: int, iteration: int) -> None:
    """Hold here if :data:`ENV_VAR` names ``iteration`` (see the module docstring); else return at once."""
    _hold(iteration, f"held {repeat} {iteration}")


def hold_named(point: str) -> None:
    """Hold here if :data:`ENV_VAR` names ``point`` (one of :data:`POINTS`); else return at once."""
    _hold(point, f"held {point}")


def _hold(at_here: int | str, line: str) -> None:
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
    with open(path, "w") as f:
        f.write(line + "\n")
    end = time.monotonic() + HOLD_S
    while (left := end - time.monotonic()) > 0:
        time.sleep(min(left, 1.0))  # a signal's handler runs between two sleeps
