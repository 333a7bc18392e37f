"""What a run records as it goes: its table rows, its TensorBoard events and its checkpoints.

:class:`RunLog` holds the rows of ``results.csv``, ``lineage.csv``, ``metrics.csv``, ``episodes.csv`` and
(under PBT's ``"evidence"`` rule) ``selection.csv`` (those of a resumed run's checkpoint first), writes
each iteration's rows to TensorBoard, and after every iteration saves ``checkpoint.pt`` and rewrites the
tables (:mod:`assistrl.run.folder` owns the files).
:func:`member_numbers` is one member's results of one iteration, the part of a ``results.csv`` row
that ``assistrl.tune`` reports to Tune as well.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .checkpoint import save_checkpoint
from .folder import CHECKPOINT_FILE, GUIDE_RESULTS_COLUMNS, TB_DIR, final_file, metric_columns, results_columns
from .tables import write_tables

__all__ = ["RunLog", "guide_numbers", "member_numbers"]


def member_numbers(stats: Any, ev: Any, m: int) -> dict[str, float | int]:
    """Member ``m``'s results of one iteration: ``train_return``, ``train_success``, ``eval_return``,
    ``eval_success`` (floats) and ``env_steps`` (int), from the executor's ``IterationStats`` and
    ``EvalResult``, in the order of ``results.csv``'s columns."""
    return {"train_return": float(stats.train_return[m]), "train_success": float(stats.train_success[m]),
            "eval_return": float(ev.mean_return[m]), "eval_success": float(ev.success[m]),
            "env_steps": int(stats.env_steps[m])}


def guide_numbers(stats: Any, m: int) -> dict[str, float | int | None]:
    """Member ``m``'s columns of a jump-start run (:data:`~assistrl.run.folder.GUIDE_RESULTS_COLUMNS`): the
    learner's credit and the whole episodes, from the executor's ``IterationStats``."""
    def number(name: str) -> float | None:
        a = getattr(stats, name, None)
        return None if a is None else float(a[m])

    steps = getattr(stats, "all_env_steps", None)
    return {"handover_solved": number("handover_solved"), "learner_success": number("learner_success"),
            "episode_return": number("episode_return"), "episode_steps": number("episode_steps"),
            "all_env_steps": None if steps is None else int(steps[m])}


def metric_rows(repeat: int, i: int, stats: Any, population: int, columns: list[str]) -> list[dict]:
    """The ``metrics.csv`` rows of iteration ``i``, one per member (``None`` where a metric is missing)."""
    values = {"episodes": stats.episodes, "episode_length": stats.episode_length, **(stats.metrics or {})}
    rows = []
    for m in range(population):
        row: dict = {"repeat": repeat, "iteration": i, "member": m}
        for c in columns[3:]:
            v = values.get(c)
            row[c] = None if v is None else (int(v[m]) if c == "episodes" else float(v[m]))
        rows.append(row)
    return rows


def episode_rows(repeat: int, i: int, ev: Any) -> list[dict]:
    """The ``episodes.csv`` rows of iteration ``i``'s evaluation ``ev``: one per member and episode."""
    returns = ev.returns
    success, distance = getattr(ev, "episode_success", None), getattr(ev, "distance", None)

    def cell(a: Any, m: int, e: int) -> float | None:
        if a is None:
            return None
        v = float(a[m, e])
        return v if math.isfinite(v) else None

    return [{"repeat": repeat, "iteration": i, "member": m, "episode": e, "return": cell(returns, m, e),
             "success": cell(success, m, e), "distance": cell(distance, m, e)}
            for m in range(returns.shape[0]) for e in range(returns.shape[1])]


class RunLog:
    """The records of a run in folder ``out``, continued from checkpoint ``state`` (None: a new run).

    :param out: the run folder
    :param algo: the run's algorithm (it chooses the columns of ``metrics.csv``)
    :param env: the run's environment (an assist with stages adds ``assist_stage`` to them)
    :param env_kwargs: its keyword arguments (the assist's reading among them: ``mode``)
    :param population: number of members
    :param state: the checkpoint the run continues from, or None
    :param tensorboard: also write TensorBoard events under ``out/tb``
    :param selection: write ``selection.csv``, the decisions of PBT's ``"evidence"`` rule
    :param pooled: ``selection.csv`` counts the episodes each test compared (``pbt.evidence_window`` > 1)
    :param config: the resolved spec (``config.json``'s), kept in every checkpoint so that a resume can
        refuse a ``config.json`` edited since
    """

    def __init__(self, out: Path, algo: str, population: int, state: dict | None, tensorboard: bool,
                 env: str | None = None, env_kwargs: Mapping[str, Any] | None = None, selection: bool = False,
                 pooled: bool = False, config: dict | None = None):
        self.out, self.population, self.tensorboard, self.pooled = out, population, tensorboard, pooled
        self.config = config
        # rows of a checkpoint written before results.csv had its failed column: none failed
        self.rows: list[dict] = [{**r, "failed": r.get("failed", 0)} for r in state["rows"]] if state else []
        self.lineage: list[dict] = list(state["lineage"]) if state else []
        # a checkpoint written before metrics.csv existed has none: the table then starts at the resume
        self.metrics: list[dict] = list(state.get("metrics", [])) if state else []
        # a checkpoint written before episodes.csv existed has none: the table then starts at the resume
        self.episodes: list[dict] = list(state.get("episodes", [])) if state else []
        self.selection: list[dict] | None = (list(state.get("selection", [])) if state else []) if selection else None
        self.metric_cols = metric_columns(algo, env, env_kwargs)
        self.results_cols = results_columns(env, env_kwargs)
        self.guided = GUIDE_RESULTS_COLUMNS[0] in self.results_cols
        self.tb: Any = None

    @property
    def iterations_done(self) -> int:
        """Iterations recorded so far, over all repeats."""
        return len(self.rows) // self.population

    def open_repeat(self, repeat: int, start_iteration: int) -> None:
        """Start TensorBoard writers for ``repeat`` from ``start_iteration`` (later events replace older ones)."""
        if self.tensorboard:
            from .tblog import TensorBoardLog

            self.tb = TensorBoardLog(self.out / TB_DIR, repeat, self.population, start_iteration=start_iteration)

    def close_repeat(self) -> None:
        if self.tb is not None:
            self.tb.close()
            self.tb = None

    def record(self, repeat: int, i: int, alphas: list[float], stats: Any, ev: Any, wall: float,
               parent_of: dict[int, int], failed: Any = None) -> None:
        """Iteration ``i``'s ``results.csv`` and ``metrics.csv`` rows (``parent_of``: the members PBT
        overwrites after it, and with whom; ``failed``: one flag per member, the ``failed`` column), and
        their TensorBoard scalars."""
        first = len(self.rows)
        for m in range(self.population):
            self.rows.append({"repeat": repeat, "iteration": i, "member": m, "alpha": float(alphas[m]),
                              **member_numbers(stats, ev, m), "wall_time_s": round(wall, 3),
                              "cloned_from": parent_of.get(m),
                              "failed": int(bool(failed[m])) if failed is not None else 0,
                              **(guide_numbers(stats, m) if self.guided else {})})
        new_metrics = metric_rows(repeat, i, stats, self.population, self.metric_cols)
        self.metrics.extend(new_metrics)
        self.episodes.extend(episode_rows(repeat, i, ev))
        if self.tb is not None:
            self.tb.log(i, self.rows[first:], new_metrics)

    def exploit(self, repeat: int, i: int, e: Any) -> None:
        """The records of PBT's decision ``e`` after iteration ``i``: a ``lineage.csv`` row (and a
        TensorBoard text event) when it copies weights, a ``selection.csv`` row under the evidence rule."""
        before, after = float(e.old.get("alpha", 0.0)), float(e.new.get("alpha", 0.0))
        if self.selection is not None:
            self.selection.append({"repeat": repeat, "iteration": i, "member": e.member,
                                   "parent": e.parent if e.copied else None, "tested": e.tested,
                                   "decided": e.decided, "on": e.on,
                                   "p_value": None if e.p_value is None else float(e.p_value),
                                   "alpha_before": before, "alpha_after": after,
                                   **({"tested_episodes": None if e.episodes is None else e.episodes[0],
                                       "member_episodes": None if e.episodes is None else e.episodes[1]}
                                      if self.pooled else {})})
        if not e.copied:
            return
        row = {"repeat": repeat, "iteration": i, "member": e.member, "parent": e.parent,
               "alpha_before": before, "alpha_after": after}
        self.lineage.append(row)
        if self.tb is not None:
            self.tb.exploit(i, e.member, e.parent, row["alpha_before"], row["alpha_after"])

    def checkpoint(self, repeat: int, population: dict, plan: dict, wall: float) -> None:
        """Save ``checkpoint.pt`` (the rows so far, the population's state and the curriculum's
        ``plan``: hparams, PBT and schedule state), then rewrite the tables and flush TensorBoard."""
        save_checkpoint(self.out / CHECKPOINT_FILE, {
            "repeat": repeat, "rows": self.rows, "lineage": self.lineage, "metrics": self.metrics,
            **self._extra_tables(), "population": population, **plan, "wall_time_s": wall,
            **({} if self.config is None else {"config": self.config}),
        })
        self.write_tables()
        if self.tb is not None:
            self.tb.flush()

    def finish_repeat(self, repeat: int, population: dict, config: dict) -> None:
        """Save repeat ``repeat``'s final population, and a checkpoint that starts the next repeat."""
        save_checkpoint(self.out / final_file(repeat), {"population": population, "config": config})
        save_checkpoint(self.out / CHECKPOINT_FILE, {"repeat": repeat + 1, "rows": self.rows, "lineage": self.lineage,
                                                     "metrics": self.metrics, **self._extra_tables(),
                                                     "population": None, "hparams": None, "pbt": None,
                                                     "wall_time_s": 0.0,
                                                     **({} if self.config is None else {"config": self.config})})

    def _extra_tables(self) -> dict[str, list[dict]]:
        """The rows of ``episodes.csv`` and (evidence rule) ``selection.csv``, as a checkpoint holds them."""
        return {"episodes": self.episodes, **({} if self.selection is None else {"selection": self.selection})}

    def write_tables(self) -> None:
        """Rewrite every table of the run (``results.csv``, ``lineage.csv``, ``metrics.csv``, ``episodes.csv``
        and, under the evidence rule, ``selection.csv``) from the rows so far."""
        write_tables(self.out, self.rows, self.lineage, self.metrics, self.metric_cols, self.episodes,
                     self.selection, self.results_cols)
