"""TensorBoard event files of a run: ``RUN_DIR/tb/repeat{r}/member{mm}/``, one TensorBoard run per member.

Every iteration each member's run gets the scalars of its ``results.csv`` row (``alpha``,
``eval/return``, ``eval/success``, ``train/return``, ``train/success``) and of its ``metrics.csv`` row
(``diag/<metric>``), at step = iteration. A PBT exploit is a text event ``exploit`` on the member that
was overwritten ("cloned member 3, alpha 0.012 -> 0.0096"). View with
``tensorboard --logdir RUN_DIR/tb``.

A resumed run reopens the writers with ``purge_step`` at its first iteration, so events that the
interrupted run wrote after its last checkpoint are discarded by TensorBoard and every step appears
once.
"""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["TensorBoardLog"]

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
        self.writers = [SummaryWriter(str(base / f"member{m:0{width}d}"), purge_step=purge, flush_secs=30)
                        for m in range(population)]

    def log(self, iteration: int, results: list[dict], metrics: list[dict]) -> None:
        """The iteration's ``results.csv`` and ``metrics.csv`` rows, one of each per member."""
        for w, row, mrow in zip(self.writers, results, metrics):
            for key, tag in _RESULT_TAGS.items():
                _scalar(w, tag, row.get(key), iteration)
            for key, value in mrow.items():
                if key not in ("repeat", "iteration", "member"):
                    _scalar(w, f"diag/{key}", value, iteration)

    def exploit(self, iteration: int, member: int, parent: int, alpha_before: float, alpha_after: float) -> None:
        self.writers[member].add_text(
            "exploit", f"cloned member {parent}, alpha {alpha_before:.3g} -> {alpha_after:.3g}", iteration)

    def flush(self) -> None:
        for w in self.writers:
            w.flush()

    def close(self) -> None:
        for w in self.writers:
            w.close()


def _scalar(writer, tag: str, value, step: int) -> None:
    if value is None:
        return
    value = float(value)
    if math.isfinite(value):
        writer.add_scalar(tag, value, step)
