"""The run folder: what one run leaves on disk, and the one module that writes and reads it.

:func:`assistrl.driver.experiment.run` writes a *run folder*, whichever executor trains the members
(``assistrl.executors``):

``config.json`` (:data:`CONFIG_FILE`)
    the resolved spec (every default filled in), so the folder says exactly what ran;
``results.csv`` (:data:`RESULTS_FILE`)
    one row per repeat, iteration and member, with the columns :data:`RESULTS_COLUMNS`: ``repeat,
    iteration, member, alpha, train_return, train_success, eval_return, eval_success, env_steps,
    wall_time_s, cloned_from, failed``. The row for iteration ``i`` holds the alpha the member trained with in
    iteration ``i``, its evaluation (alpha 0) after that training, and in ``cloned_from`` the member
    whose weights it took in the exploit right after (empty if none); ``env_steps`` counts that
    member's training steps so far; ``failed`` is 1 when the member has failed by the end of iteration
    ``i`` (its loss, weights or returns became non-finite: its ``train_return`` and ``eval_return`` are
    then empty, and PBT replaces it), else 0. A reader that names columns reads the table as before; a
    table without ``failed`` (an older run folder's, or another tool's) reads as all 0. Under a jump-start
    guide the columns :data:`GUIDE_RESULTS_COLUMNS` follow (:func:`results_columns`);
``lineage.csv`` (:data:`LINEAGE_FILE`)
    one row per exploit, with the columns :data:`LINEAGE_COLUMNS`: ``repeat, iteration, member, parent,
    alpha_before, alpha_after``;
``episodes.csv`` (:data:`EPISODES_FILE`)
    every evaluation episode (alpha 0), one row per repeat, iteration, member and episode, with the
    columns :data:`EPISODES_COLUMNS`: ``repeat, iteration, member, episode, return, success,
    distance``. ``return`` is the episode's return (``eval_return`` in ``results.csv`` is the mean over
    the member's episodes), ``success`` its ``info["is_success"]`` at the end (empty where the
    environment reports none), ``distance`` a goal environment's final ``||achieved_goal -
    desired_goal||`` (empty elsewhere); a failed member's cells are empty. What PBT's ``"evidence"``
    rule tests, and what :mod:`assistrl.analysis.selection` replays it from; a run folder written before
    this table existed has none;
``selection.csv`` (:data:`SELECTION_FILE`)
    the runs of ``pbt.selection = "evidence"`` only: one row per decision of each exploit step, for every
    member of the bottom quantile and every failed member, with the columns :data:`SELECTION_COLUMNS`:
    ``repeat, iteration, member, parent, tested, decided, on, p_value, alpha_before, alpha_after``.
    ``tested`` is the top-quantile member drawn and tested, ``on`` what the test compared (``return``,
    ``success`` or ``distance``) and ``p_value`` its one-sided p-value. ``decided`` is ``evidence``
    (``member`` took the weights of ``parent``, the tested member, which the test found better),
    ``explore`` (the tested member was not better: ``parent`` is empty, the member kept its weights and
    explored its own alpha) or ``failed`` (a failed member, always replaced: ``parent`` is drawn from the
    top quantile and nothing is tested). Under ``pbt.evidence_window`` above 1 two more columns,
    :data:`SELECTION_POOLED_COLUMNS`, count the episodes the test compared: ``tested_episodes`` of the
    tested member and ``member_episodes`` of the member (empty for a failed member).
    ``lineage.csv`` holds the copies alone, as under the paper rule;
``metrics.csv`` (:data:`METRICS_FILE`)
    training diagnostics, one row per repeat, iteration and member: :func:`metric_columns`, that is
    ``repeat, iteration, member``, then :data:`COMMON_METRICS` and the algorithm's (``PPO_METRICS`` or
    ``OFFPOLICY_METRICS``);
``tb/`` (:data:`TB_DIR`)
    the same numbers as TensorBoard event files, one run per member (``assistrl.run.tblog``);
``checkpoint.pt`` (:data:`CHECKPOINT_FILE`)
    everything needed to continue (population state, PBT random stream, rows so far), rewritten
    atomically after every iteration; ``final_repeat{r}.pt`` (:func:`final_file`) holds each finished
    repeat's population;
``backend.json`` (:data:`BACKEND_FILE`)
    which executor trained each part of the run (``{"backend": ..., "parts": [...]}``, a part per start
    or resume; :func:`~assistrl.run.json_files.read_backend`);
``.lock`` (:data:`LOCK_FILE`)
    the lock of the process writing the folder (:func:`~assistrl.run.lock.lock_run_folder`).

Every file is written to a temporary name and renamed into place (:func:`~assistrl.run.atomic.atomic_write_bytes`), so
no reader, and no crash, ever sees half a file; checkpoints hold only tensors and plain containers and
are loaded with ``torch.load(..., weights_only=True)``.

Writing: :func:`~assistrl.run.json_files.write_run_config`, :func:`~assistrl.run.tables.write_tables`
(``results.csv``, ``lineage.csv``, ``metrics.csv``), :func:`~assistrl.run.checkpoint.save_checkpoint`. Reading:
:func:`~assistrl.run.tables.read_results_table` is the one reader of ``results.csv`` (every cell as the text
written); :func:`~assistrl.run.tables.read_results_rows` (dicts of strings) and
:func:`~assistrl.run.tables.read_results_columns` (float arrays) are built on it;
:func:`~assistrl.run.tables.read_lineage_table`, :func:`~assistrl.run.tables.read_metrics_table`,
:func:`~assistrl.run.json_files.read_run_config`, :func:`~assistrl.run.checkpoint.load_checkpoint`.

Every table is checked when read (:func:`~assistrl.run.tables.read_csv_table`): the columns it must have, as many cells
in every row as in the header, a last row that ends, and in each cell what its column holds
(:data:`~assistrl.run.tables.RESULTS_KINDS`, :data:`~assistrl.run.tables.LINEAGE_KINDS`; ``metrics.csv``: integers in
the key columns, numbers elsewhere). A damaged table is refused in one line naming the file and the line, e.g.
``run/results.csv, line 7: 4 cell(s) where the header has 11: the row is cut or has extra cells``.

Why one module owns the folder: the driver loop on either executor, resume, the replay schedule (which
reads another run's ``results.csv``), ``render``, ``reproduce`` and the analysis all meet in these files.
With each file's name, columns and format defined here, and every write and read going through the
functions here, a change of format is made in one place, and no reader can drift from the writer (two
readers of ``results.csv``, each with its own idea of a header and an empty cell, would). The seeds a
run derives from its ``seed`` (:func:`population_seed`, :func:`pbt_seed`) are here too: what ``config.json`` means is
"this spec with these seeds", whatever executor runs it.

This module touches no file; it imports the trainer (for the algorithms' metric names,
:func:`metric_columns`) when asked for them, as its neighbours import torch (checkpoints) and pandas
(:func:`~assistrl.run.tables.read_results_table`) only when they are used.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..algorithms import COMMON_METRICS

__all__ = ["BACKEND_FILE", "CHECKPOINT_FILE", "CONFIG_FILE", "KEY_COLUMNS", "LINEAGE_COLUMNS", "LINEAGE_FILE",
           "LOCK_FILE", "METRICS_FILE", "EPISODES_COLUMNS", "EPISODES_FILE", "SELECTION_COLUMNS",
           "SELECTION_POOLED_COLUMNS", "check_run_path", "SELECTION_FILE", "GUIDE_RESULTS_COLUMNS",
           "REQUIRED_RESULTS_COLUMNS", "RESULTS_COLUMNS", "RESULTS_FILE", "RUN_FILES", "TB_DIR", "TIMING_METRICS",
           "final_file", "metric_columns", "pbt_seed", "population_seed", "run_files_in", "results_columns",
           "STAGE_METRIC"]

# ---------------------------------------------------------------------------------------------------
# the schema

CONFIG_FILE = "config.json"
RESULTS_FILE = "results.csv"
LINEAGE_FILE = "lineage.csv"
METRICS_FILE = "metrics.csv"
EPISODES_FILE = "episodes.csv"
SELECTION_FILE = "selection.csv"
CHECKPOINT_FILE = "checkpoint.pt"
TB_DIR = "tb"
BACKEND_FILE = "backend.json"
LOCK_FILE = ".lock"
#: the files (and the folder ``tb``) whose presence means a folder holds a run, besides ``final_repeat*.pt``
RUN_FILES = (RESULTS_FILE, CHECKPOINT_FILE, CONFIG_FILE, BACKEND_FILE, LINEAGE_FILE, METRICS_FILE, EPISODES_FILE,
             SELECTION_FILE, TB_DIR)

#: the columns of ``results.csv``, in order
RESULTS_COLUMNS = ["repeat", "iteration", "member", "alpha", "train_return", "train_success", "eval_return",
                   "eval_success", "env_steps", "wall_time_s", "cloned_from", "failed"]
#: the columns ``results.csv`` adds under a jump-start guide (``env_kwargs.mode = "jumpstart"``,
#: :func:`results_columns`): ``handover_solved``, the share of the iteration's training episodes already
#: solved when the guide handed over; ``learner_success``, the success over the others that the learner took a
#: step in (its own credit; empty if none); ``episode_return`` and ``episode_steps``, the mean return and
#: length of the whole training episodes, the guide's steps included whether the learner saw them or not;
#: ``all_env_steps``, every environment step of the member so far, the guide's included (``env_steps``
#: counts the steps the algorithm learned from: a hidden guide's are not among them)
GUIDE_RESULTS_COLUMNS = ["handover_solved", "learner_success", "episode_return", "episode_steps", "all_env_steps"]
#: the columns a reader of ``results.csv`` insists on (:func:`~assistrl.run.tables.read_results_columns`): all but
#: ``train_success``, which a table written by other tools may lack, and ``failed`` (absent: all 0)
REQUIRED_RESULTS_COLUMNS: tuple[str, ...] = tuple(c for c in RESULTS_COLUMNS if c not in ("train_success", "failed"))
#: the columns of ``lineage.csv``, in order
LINEAGE_COLUMNS = ["repeat", "iteration", "member", "parent", "alpha_before", "alpha_after"]
#: the columns of ``episodes.csv``, in order
EPISODES_COLUMNS = ["repeat", "iteration", "member", "episode", "return", "success", "distance"]
#: the columns of ``selection.csv``, in order
SELECTION_COLUMNS = ["repeat", "iteration", "member", "parent", "tested", "decided", "on", "p_value",
                     "alpha_before", "alpha_after"]
#: the columns ``selection.csv`` adds under ``pbt.evidence_window`` above 1: the episodes the test compared
SELECTION_POOLED_COLUMNS = ["tested_episodes", "member_episodes"]
#: the columns that say which row is which in ``results.csv`` and ``metrics.csv`` (integers, never empty)
KEY_COLUMNS = ("repeat", "iteration", "member")
#: ``COMMON_METRICS`` (from :mod:`assistrl.algorithms`, which checks an algorithm's metrics against them):
#: training episodes finished, their mean length, and the population's training steps per second of the
#: iteration (a timing column: it differs between an interrupted-and-resumed run and the same run left
#: alone, like ``wall_time_s``)
#: the column of an assist with stages: the mean ``info["stage"]`` at the end of the iteration's training
#: episodes (NaN where none ended)
STAGE_METRIC = "assist_stage"
TIMING_METRICS = ("steps_per_s",)


def metric_columns(algo: str, env: str | None = None, env_kwargs: Mapping[str, Any] | None = None) -> list[str]:
    """The columns of ``metrics.csv`` for the algorithm named ``algo`` (its descriptor's metrics,
    :mod:`assistrl.algorithms`) on ``env`` built with ``env_kwargs``: an assist reading with stages
    (FetchPush's waypoint) adds ``assist_stage``, the mean stage at the end of the training episodes."""
    from ..algorithms import algorithm

    algo_metrics = algorithm(algo).metric_names()
    from ..assist.core import stages_of

    staged = (STAGE_METRIC,) if env is not None and stages_of(env, env_kwargs) else ()
    return [*KEY_COLUMNS, *COMMON_METRICS, *algo_metrics, *staged]


def results_columns(env: str | None = None, env_kwargs: Mapping[str, Any] | None = None) -> list[str]:
    """The columns of ``results.csv`` for a run on ``env`` built with ``env_kwargs``: :data:`RESULTS_COLUMNS`,
    and :data:`GUIDE_RESULTS_COLUMNS` after them under a jump-start guide."""
    from ..assist.core import guide_mode_of

    guided = env is not None and guide_mode_of(env, env_kwargs) == "jumpstart"
    return [*RESULTS_COLUMNS, *(GUIDE_RESULTS_COLUMNS if guided else ())]


def final_file(repeat: int) -> str:
    """The name of the file holding repeat ``repeat``'s final population.

    >>> final_file(2)
    'final_repeat2.pt'
    """
    return f"final_repeat{repeat}.pt"


def run_files_in(out: Path) -> list[str]:
    """The names of the run files (:data:`RUN_FILES`, ``final_repeat*.pt``) that folder ``out`` holds."""
    out = Path(out)
    return [n for n in RUN_FILES if (out / n).exists()] + sorted(p.name for p in out.glob("final_repeat*.pt"))


# ---------------------------------------------------------------------------------------------------
# seeds


def population_seed(seed: int, repeat: int) -> int:
    """The seed of repeat ``repeat``'s population (its weights, environments and evaluation episodes)
    in a run of seed ``seed``; every backend uses it.

    >>> population_seed(0, 0), population_seed(5, 2)
    (0, 2005)
    """
    return seed + 1000 * repeat


def pbt_seed(seed: int, repeat: int) -> int:
    """The seed of repeat ``repeat``'s PBT random stream (initial alphas, explore decisions) in a run of
    seed ``seed``; every backend uses it.

    >>> pbt_seed(0, 0), pbt_seed(5, 2)
    (1, 15844)
    """
    return seed + 7919 * repeat + 1


# ---------------------------------------------------------------------------------------------------
# the folder's path, its config.json and its backend.json


def _errno_of_stat(path: Path) -> int | None:
    """The error number of ``os.stat(path)``, None when it succeeds."""
    try:
        os.stat(path)
    except OSError as exc:
        return exc.errno
    return None


def check_run_path(value: Any, name: str = "out") -> Path:
    """``value`` as the path of a run folder, or ``ValueError`` (one line naming it) when it is not a path,
    is empty, passes through a symbolic link loop, names the current folder (a run's files would then
    land beside the user's own), or is (or lies below) a file.

    >>> check_run_path("runs/a")
    PosixPath('runs/a')
    >>> check_run_path(".")
    Traceback (most recent call last):
    ...
    ValueError: out = '.' is not allowed: it is the current folder; name a folder of its own for the run
    """
    said = f"{name} {{!r}}" if name.startswith("--") else f"{name} = {{!r}}"
    if not isinstance(value, (str, os.PathLike)):
        raise ValueError(said.format(value) + " is not allowed: must be the path of the run folder (a str or "
                         "os.PathLike)")
    if not str(value).strip():
        raise ValueError(said.format(value) + " is not allowed: must be the path of the run folder (an empty path "
                         "would name the current folder)")
    path = Path(value)
    try:
        here: Path | None = path.resolve()
    except RuntimeError:  # a symbolic link loop (Python up to 3.12; later ones leave it to os.stat)
        here = None
    if here is None or _errno_of_stat(path) == errno.ELOOP:
        raise ValueError(said.format(str(value)) + " is not allowed: it passes through a symbolic link loop (a link "
                         "that points back to itself); name a folder that exists or can be made")
    if here == Path.cwd().resolve():
        raise ValueError(said.format(str(value)) + " is not allowed: it is the current folder; name a folder of its "
                         "own for the run")
    for at in (path, *path.parents):
        if at.exists() and not at.is_dir():
            what = "it is a file" if at == path else f"{at} is a file"
            raise ValueError(said.format(str(value)) + f" is not allowed: {what}, not a folder; name the folder of "
                             "the run")
    return path


