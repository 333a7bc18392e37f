"""Every file of a run folder is written to a temporary name beside it and renamed into place
(:func:`atomic_write_bytes`, :func:`atomic_write_text`), so no reader, and no crash, ever sees half a file;
:func:`remove_stale_temporaries` removes what a killed writer left (:func:`temporary_name` is the name
rule both share)."""

from __future__ import annotations

import os
from pathlib import Path

from .folder import RUN_FILES

__all__ = ["atomic_write_bytes", "atomic_write_text", "remove_stale_temporaries", "temporary_name"]


def temporary_name(path: Path, pid: int | None = None) -> Path:
    """The temporary file :func:`atomic_write_bytes` writes ``path``'s new content to in process ``pid``
    (default: this process) before renaming it into place.

    >>> temporary_name(Path("run/checkpoint.pt"), 42).as_posix()
    'run/.checkpoint.pt.tmp42'
    """
    return Path(path).with_name(f".{Path(path).name}.tmp{os.getpid() if pid is None else pid}")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader (or a crash) sees the old file or the new, never half.

    :raises OSError: the write failed (a full disk, a read-only or vanished folder); its ``filename`` is
        ``path`` as text, whatever step failed, and ``path`` holds its old content (if it had one)
    """
    path = Path(path)
    tmp = temporary_name(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            tmp.unlink(missing_ok=True)  # a failed write (a full disk, an interrupt) leaves no temporary file
        except OSError:
            pass  # the folder is gone or read-only: no temporary file was made, or none can be removed
        if isinstance(exc, OSError) and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from None
        raise


def remove_stale_temporaries(out: Path) -> list[str]:
    """Remove the temporary files (:func:`temporary_name`) of run folder ``out`` that a process killed in
    the middle of a write left behind; the names removed.

    Call it holding the folder's lock (:func:`~assistrl.run.lock.lock_run_folder`): no other process writes the folder
    then, so every temporary file in it is stale, whichever process wrote it.
    """
    out = Path(out)
    removed = []
    for p in out.glob(".*.tmp*"):
        stem, sep, pid = p.name[1:].rpartition(".tmp")
        if sep and pid.isdigit() and (stem in RUN_FILES or stem.startswith("final_repeat")) and p.is_file():
            p.unlink(missing_ok=True)
            removed.append(p.name)
    return sorted(removed)


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` as UTF-8."""
    atomic_write_bytes(path, text.encode())
