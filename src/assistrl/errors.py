"""The errors a user can cause, and the one line each is told in.

Every refusal and failure that bad input, a busy or damaged run folder, a full disk or a missing
optional dependency can cause is one of :func:`user_errors`; :func:`one_line` is the message the
command line prints for it (``assistrl ...: error: <one line>``). The Python API
(:mod:`assistrl.api`) raises the same line as an :class:`AssistRLError`.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ["AssistRLError", "one_line", "run_folder_of", "user_errors"]


class AssistRLError(ValueError):
    """A refused spec or a failed run, with the one line the command line prints for it (the cause,
    when there is one, is chained as ``__cause__``)."""


def user_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that are the user's to fix, told in one line (:func:`one_line`), never a traceback:
    bad values (``ValueError``, :class:`AssistRLError` among them), missing or existing files, a run
    folder in use, Ray missing, the operating system's errors and running out of memory."""
    from .executors.ray import RayUnavailable, ShardLost
    from .run.lock import RunFolderBusy

    return (ValueError, FileNotFoundError, FileExistsError, RayUnavailable, ShardLost, RunFolderBusy, OSError,
            MemoryError)


#: the errors of a write that the OS reports (a full disk or quota, a read-only, unwritable or vanished
#: folder, a failing disk)
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOENT, errno.EIO}


def run_folder_of(path: Path) -> Path | None:
    """The run folder holding ``path`` (itself or up to four levels up: ``tb/repeat0/member00/...``)."""
    from .run.folder import CHECKPOINT_FILE, CONFIG_FILE

    for folder in [path, *path.parents][:5]:
        if (folder / CHECKPOINT_FILE).is_file() or (folder / CONFIG_FILE).is_file():
            return folder
    return None


def one_line(exc: BaseException, run_dir: Path | None = None, hint: str | None = None) -> str:
    """The message of ``exc`` on one line, with what an OSError is about (the file, a full disk).

    :param run_dir: the run folder the command writes, if any: a write error there says that the folder
        keeps its last checkpoint and how to continue once it is writable again (``hint``, the resume
        command), not to choose another folder
    """
    from .run.folder import CHECKPOINT_FILE

    if isinstance(exc, MemoryError):
        return ("out of memory (" + (str(exc) or "an allocation failed")
                + "); lower the population, steps or buffer size")
    if isinstance(exc, OSError) and exc.strerror:  # raised by the OS (errno set), not by assistrl's own checks
        name = os.fsdecode(exc.filename) if exc.filename is not None else None  # (TensorBoard's are bytes)
        where = f" ({name})" if name else ""
        full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
        if exc.errno in _WRITE_ERRNOS and name is not None:
            folder = run_dir if run_dir is not None else run_folder_of(Path(name))
            if folder is not None and (folder / CHECKPOINT_FILE).is_file():
                what = f"the disk is full (writing {name})" if full else f"cannot write {name}: {exc.strerror}"
                again = "there is space again" if full else "the folder is writable again"
                return (f"{what}; the run folder {folder} keeps its last checkpoint: once {again}, continue with "
                        f"{hint or 'assistrl train --resume ' + str(folder)}")
            if exc.errno == errno.ENOENT and folder is not None and not folder.exists() \
                    and Path(name).is_relative_to(folder):
                return (f"cannot write {name}: {exc.strerror}: the run folder {folder} is gone (removed, or its "
                        f"disk unmounted); if it comes back, continue with "
                        f"{hint or 'assistrl train --resume ' + str(folder)}")
        if full and run_dir is not None:
            return (f"the disk is full{where}: no iteration had finished, so no run folder is kept; free space and "
                    "start the run again")
        if full:
            return f"the disk is full{where}: free space and run the command again"
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            return f"cannot write{where}: {exc.strerror}; choose an --out you can write to"
        return f"{exc.strerror}{where}"
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.split("\n"))
