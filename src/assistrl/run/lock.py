"""One writer per run folder: :func:`lock_run_folder` holds the folder's ``.lock`` for as long as a run
writes it, and a second run of the same folder is refused with :class:`RunFolderBusy`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

from .folder import LOCK_FILE

__all__ = ["RunFolderBusy", "lock_run_folder"]


class RunFolderBusy(RuntimeError):
    """Another process holds the run folder's lock (it is training or resuming that run)."""


def lock_run_folder(out: Path) -> IO[str]:
    """Take the run folder's exclusive lock for the life of this process's run, or refuse at once.

    ``fcntl.flock`` on ``out/.lock``: the OS releases it when the process ends however it ends
    (SIGKILL included), so a lock is never stale. The file keeps the holder's pid for the message.
    Returns the open lock file (close it to release); creates ``out`` if needed.

    :raises RunFolderBusy: another process holds the lock
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_FILE
    f = open(path, "a+")
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        return f
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "unknown"
        f.close()
        raise RunFolderBusy(f"{str(out)!r} is in use by another assistrl process (pid {holder}); wait for it to "
                            "finish, or stop it and resume with --resume") from None
    try:
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
    except OSError as exc:  # a full disk: the lock is held, but the pid cannot be written
        f.close()
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    return f
