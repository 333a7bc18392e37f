"""The package of an earlier git revision, checked out for a benchmark to run beside this tree's.

Used by the benchmarks that compare trainers (``identity.py``, ``versions.py``, ``ppo_parity.py``): the
revision goes into a temporary git worktree, a subprocess imports it with ``PYTHONPATH=<worktree>/src``,
and the worktree is removed afterwards, whatever happened.
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: the repository these benchmarks belong to
REPO = Path(__file__).resolve().parent.parent


@contextmanager
def worktree(rev: str) -> Iterator[Path]:
    """A temporary worktree of ``rev`` (its package under ``src``), removed on leaving the block."""
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "trainer"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(wt), rev], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            yield wt
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], check=True)


def tree_label() -> str:
    """This tree's short commit, with ``" + changes"`` when its package differs from the commit."""
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no", "src"],
                           capture_output=True, text=True, check=True).stdout.strip()
    return f"{head}{' + changes' if dirty else ''}"
