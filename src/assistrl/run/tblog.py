"""TensorBoard event files of a run: ``RUN_DIR/tb/repeat{r}/member{mm}/``, one TensorBoard run per member.

Every iteration each member's run gets the scalars of its ``results.csv`` row (``alpha``,
``eval/return``, ``eval/success``, ``train/return``, ``train/success``) and of its ``metrics.csv`` row
(``diag/<metric>``), at step = iteration. A PBT exploit is a text event ``exploit`` on the member that
was overwritten ("cloned member 3, alpha 0.012 -> 0.0096"). View with
``tensorboard --logdir RUN_DIR/tb``.

A resumed run reopens the writers with ``purge_step`` at its first iteration, so events that the
interrupted run wrote after its last checkpoint are discarded by TensorBoard and every step appears
once.

Write errors. TensorBoard writes the event files on a thread of its own; a write that fails there (a
full disk, a read-only or vanished folder) would print that thread's traceback and surface again at
the next call. While a :class:`TensorBoardLog` is open, such a thread's ``OSError`` is not printed
(:func:`threading.excepthook` passes every other thread's exception on), and every method raises the
failure as one ``OSError`` whose ``filename`` is the member's folder, as text.
"""

from __future__ import annotations

import errno
import math
import os
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

__all__ = ["TensorBoardLog"]


def _tensorboard_writer_thread(thread: threading.Thread | None) -> bool:
    return thread is not None and type(thread).__name__ == "_AsyncWriterThread" \
        and type(thread).__module__.startswith("tensorboard.")


_previous_hook: Any = None
_open_logs = 0


def _excepthook(args: threading.ExceptHookArgs) -> None:
    """Leave unprinted a TensorBoard writer thread's OSError (the writer raises it in the caller's thread
    at its next call); hand every other exception to the hook that was in place."""
    if issubclass(args.exc_type, OSError) and _tensorboard_writer_thread(args.thread):
        return
    (_previous_hook or threading.__excepthook__)(args)


def _hook_writer_threads(on: bool) -> None:
    global _previous_hook, _open_logs
    if on:
        _open_logs += 1
        if _open_logs == 1:
            _previous_hook, threading.excepthook = threading.excepthook, _excepthook
    else:
        _open_logs = max(0, _open_logs - 1)
        if _open_logs == 0 and threading.excepthook is _excepthook:
            threading.excepthook = _previous_hook or threading.__excepthook__

_RESULT_TAGS = {"alpha": "alpha", "eval_return": "eval/return", "eval_success": "eval/success",
                "train_return": "train/return", "train_success": "train/success"}


class TensorBoardLog:
    """One ``SummaryWriter`` per member of one repeat.

    :param root: the folder that holds the members' runs (``RUN_DIR/tb``)
    :param repeat: the repeat being logged
    :param population: number of members
    :param start_iteration: the first iteration this process logs (events from it on replace older ones)
    """

    def __init__(self, root: str | Path, repeat: int, population: int, start_iteration: int = 0):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as exc:  # pragma: no cover - tensorboard is a dependency
            raise RuntimeError(f"TensorBoard logging needs the tensorboard package ({exc}); "
                               "pip install tensorboard, or pass --no-tensorboard") from None
        base = Path(root) / f"repeat{repeat}"
        purge = start_iteration if start_iteration > 0 else None
        width = max(2, len(str(population - 1)))
        self.folders = [base / f"member{m:0{width}d}" for m in range(population)]
        self.writers: list[Any] = []
        #: the first write error (later calls raise it again, close() does not)
        self.error: OSError | None = None
        _hook_writer_threads(True)
        self._hooked = True
        try:
            for folder in self.folders:
                self.writers.append(SummaryWriter(str(folder), purge_step=purge, flush_secs=30))
        except OSError as exc:
            self.close()
            raise _named(exc, folder) from None
        except BaseException:
            self.close()
            raise

    def _each(self, call: Callable[[int, Any], None], members: Iterable[int] | None = None) -> None:
        """``call(m, writer)`` for every member ``m`` (or those of ``members``); a write error as one OSError
        naming the member's folder, raised again by every later call."""
        if self.error is not None:
            raise self.error
        for m in range(len(self.writers)) if members is None else members:
            try:
                call(m, self.writers[m])
            except OSError as exc:
                self.error = _named(exc, self.folders[m])
                raise self.error from None

    def log(self, iteration: int, results: list[dict], metrics: list[dict]) -> None:
        """The iteration's ``results.csv`` and ``metrics.csv`` rows, one of each per member.

        :raises OSError: an event file cannot be written (``filename``: the member's folder)
        """
        def write(m: int, w: Any) -> None:
            for key, tag in _RESULT_TAGS.items():
                _scalar(w, tag, results[m].get(key), iteration)
            for key, value in metrics[m].items():
                if key not in ("repeat", "iteration", "member"):
                    _scalar(w, f"diag/{key}", value, iteration)

        self._each(write, range(min(len(self.writers), len(results), len(metrics))))

    def exploit(self, iteration: int, member: int, parent: int, alpha_before: float, alpha_after: float) -> None:
        """A text event on ``member``: the member it cloned and its alpha before and after explore."""
        text = f"cloned member {parent}, alpha {alpha_before:.3g} -> {alpha_after:.3g}"
        self._each(lambda m, w: w.add_text("exploit", text, iteration), [member])

    def flush(self) -> None:
        """Write every pending event to disk (:raises OSError: as :meth:`log`)."""
        self._each(lambda m, w: w.flush())

    def close(self) -> None:
        """Close every writer. After a write error the pending events are dropped quietly (the error has
        been raised once already); a first error found here is raised as :meth:`log` raises it."""
        first: OSError | None = None
        for w, folder in zip(self.writers, self.folders):
            try:
                w.close()
            except OSError as exc:
                first = first or _named(exc, folder)
        self.writers = []
        if self._hooked:
            self._hooked = False
            _hook_writer_threads(False)
        if first is not None and self.error is None:
            self.error = first
            raise first


def _named(exc: OSError, folder: Path) -> OSError:
    """``exc`` as an OSError whose filename is ``folder`` (text), keeping its errno and reason."""
    code = exc.errno if exc.errno is not None else errno.EIO
    reason = exc.strerror or (str(exc) if str(exc) else os.strerror(code))
    return OSError(code, reason, str(folder))


def _scalar(writer, tag: str, value, step: int) -> None:
    if value is None:
        return
    value = float(value)
    if math.isfinite(value):
        writer.add_scalar(tag, value, step)
