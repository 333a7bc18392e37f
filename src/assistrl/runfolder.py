"""The run folder: what one run leaves on disk, and the one module that writes and reads it.

:func:`assistrl.experiment.run` writes a *run folder*, whichever executor trains the members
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
    the same numbers as TensorBoard event files, one run per member (``assistrl.tblog``);
``checkpoint.pt`` (:data:`CHECKPOINT_FILE`)
    everything needed to continue (population state, PBT random stream, rows so far), rewritten
    atomically after every iteration; ``final_repeat{r}.pt`` (:func:`final_file`) holds each finished
    repeat's population;
``backend.json`` (:data:`BACKEND_FILE`)
    which executor trained each part of the run (``{"backend": ..., "parts": [...]}``, a part per start
    or resume; :func:`read_backend`);
``.lock`` (:data:`LOCK_FILE`)
    the lock of the process writing the folder (:func:`lock_run_folder`).

Every file is written to a temporary name and renamed into place (:func:`atomic_write_bytes`), so no
reader, and no crash, ever sees half a file; checkpoints hold only tensors and plain containers and
are loaded with ``torch.load(..., weights_only=True)``.

Writing: :func:`write_run_config`, :func:`write_tables` (``results.csv``, ``lineage.csv``,
``metrics.csv``), :func:`save_checkpoint`. Reading: :func:`read_results_table` is the one reader of
``results.csv`` (every cell as the text written); :func:`read_results_rows` (dicts of strings) and
:func:`read_results_columns` (float arrays) are built on it; :func:`read_lineage_table`,
:func:`read_metrics_table`, :func:`read_run_config`, :func:`load_checkpoint`.

Every table is checked when read (:func:`read_csv_table`): the columns it must have, as many cells in
every row as in the header, a last row that ends, and in each cell what its column holds
(:data:`RESULTS_KINDS`, :data:`LINEAGE_KINDS`; ``metrics.csv``: integers in the key columns, numbers
elsewhere). A damaged table is refused in one line naming the file and the line, e.g.
``run/results.csv, line 7: 4 cell(s) where the header has 11: the row is cut or has extra cells``.

Why one module owns the folder: the driver loop on either executor, resume, the replay schedule (which
reads another run's ``results.csv``), ``render``, ``reproduce`` and the analysis all meet in these files.
With each file's name, columns and format defined here, and every write and read going through the
functions here, a change of format is made in one place, and no reader can drift from the writer (two
readers of ``results.csv``, each with its own idea of a header and an empty cell, would). The seeds a
run derives from its ``seed`` (:func:`population_seed`, :func:`pbt_seed`) are here too: what ``config.json`` means is
"this spec with these seeds", whatever executor runs it.

This module reads and writes files only; it imports the trainer (for the algorithms' metric names,
:func:`metric_columns`), torch (checkpoints) and pandas (:func:`read_results_table`) when asked for them.
"""

from __future__ import annotations

import csv
import errno
import io
import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from .algorithms import COMMON_METRICS
from .validation import parse_cell

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "read_backend",
    "write_backend",
    "BACKEND_FILE",
    "CHECKPOINT_FILE",
    "COMMON_METRICS",
    "CONFIG_FILE",
    "KEY_COLUMNS",
    "LINEAGE_COLUMNS",
    "LINEAGE_FILE",
    "LINEAGE_KINDS",
    "LOCK_FILE",
    "METRICS_FILE",
    "EPISODES_COLUMNS",
    "EPISODES_FILE",
    "EPISODES_KINDS",
    "SELECTION_COLUMNS",
    "SELECTION_POOLED_COLUMNS",
    "check_run_path",
    "SELECTION_FILE",
    "SELECTION_KINDS",
    "read_episodes_table",
    "read_selection_table",
    "GUIDE_RESULTS_COLUMNS",
    "REQUIRED_RESULTS_COLUMNS",
    "RESULTS_COLUMNS",
    "RESULTS_FILE",
    "RESULTS_KINDS",
    "RUN_FILES",
    "TB_DIR",
    "TIMING_METRICS",
    "RunFolderBusy",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_tables",
    "final_file",
    "load_checkpoint",
    "lock_run_folder",
    "metric_columns",
    "parse_float",
    "pbt_seed",
    "population_seed",
    "read_csv_table",
    "read_lineage_table",
    "read_metrics_table",
    "read_results_columns",
    "read_results_rows",
    "read_results_table",
    "read_run_config",
    "remove_stale_temporaries",
    "rows_to_csv",
    "run_files_in",
    "save_checkpoint",
    "temporary_name",
    "write_run_config",
    "write_tables",
    "results_columns",
]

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
#: the columns a reader of ``results.csv`` insists on (:func:`read_results_columns`): all but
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
    from .algorithms import algorithm

    algo_metrics = algorithm(algo).metric_names()
    from .assist.core import stages_of

    staged = (STAGE_METRIC,) if env is not None and stages_of(env, env_kwargs) else ()
    return [*KEY_COLUMNS, *COMMON_METRICS, *algo_metrics, *staged]


def results_columns(env: str | None = None, env_kwargs: Mapping[str, Any] | None = None) -> list[str]:
    """The columns of ``results.csv`` for a run on ``env`` built with ``env_kwargs``: :data:`RESULTS_COLUMNS`,
    and :data:`GUIDE_RESULTS_COLUMNS` after them under a jump-start guide."""
    from .assist.core import guide_mode_of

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
# writing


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

    Call it holding the folder's lock (:func:`lock_run_folder`): no other process writes the folder then,
    so every temporary file in it is stale, whichever process wrote it.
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


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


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


def rows_to_csv(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """``rows`` as CSV text with a header of ``columns``: ``None`` and NaN are empty cells, floats are
    written in full (``repr``), a key a row lacks is an empty cell.

    >>> print(rows_to_csv([{"a": 1, "b": 0.1}, {"a": None, "b": float("nan")}], ["a", "b"]), end="")
    a,b
    1,0.1
    ,
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
    return buf.getvalue()


def write_tables(out: Path, rows: list[dict[str, Any]], lineage: list[dict[str, Any]],
                 metrics: list[dict[str, Any]] | None = None,
                 metric_cols: list[str] | None = None, episodes: list[dict[str, Any]] | None = None,
                 selection: list[dict[str, Any]] | None = None, results_cols: list[str] | None = None) -> None:
    """Write ``results.csv`` (with ``results_cols``, :func:`results_columns`; default :data:`RESULTS_COLUMNS`)
    and ``lineage.csv`` of run folder ``out``; ``metrics.csv`` when ``metrics`` and its columns
    (:func:`metric_columns`) are given, ``episodes.csv`` and ``selection.csv`` when their rows are (None:
    the file is left as it is)."""
    out = Path(out)
    atomic_write_text(out / RESULTS_FILE, rows_to_csv(rows, results_cols or RESULTS_COLUMNS))
    atomic_write_text(out / LINEAGE_FILE, rows_to_csv(lineage, LINEAGE_COLUMNS))
    if metrics is not None and metric_cols is not None:
        atomic_write_text(out / METRICS_FILE, rows_to_csv(metrics, metric_cols))
    if episodes is not None:
        atomic_write_text(out / EPISODES_FILE, rows_to_csv(episodes, EPISODES_COLUMNS))
    if selection is not None:
        pooled = any("member_episodes" in r for r in selection)
        atomic_write_text(out / SELECTION_FILE,
                          rows_to_csv(selection, SELECTION_COLUMNS + (SELECTION_POOLED_COLUMNS if pooled else [])))


def write_run_config(out: Path, config: dict[str, Any]) -> None:
    """Write ``config`` (a resolved spec, ``ExperimentConfig.to_dict()``) as run folder ``out``'s ``config.json``."""
    atomic_write_text(Path(out) / CONFIG_FILE, json.dumps(config, indent=2) + "\n")


# ---------------------------------------------------------------------------------------------------
# reading


def write_backend(out: Path, info: dict[str, Any]) -> None:
    """Write ``backend.json``: which executor ran the run (``{"backend": ..., "parts": [...]}``)."""
    atomic_write_text(Path(out) / BACKEND_FILE, json.dumps(info, indent=2) + "\n")


def read_backend(out: str | os.PathLike[str]) -> dict[str, Any]:
    """The content of run folder ``out``'s ``backend.json``; ``{"backend": "local"}`` when it has none (a
    run folder from before the file existed, or written by a local run of an older version).

    :raises ValueError: the file is not a JSON object naming a backend
    """
    path = Path(out) / BACKEND_FILE
    if not path.is_file():
        return {"backend": "local"}
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(info, dict) or not isinstance(info.get("backend"), str):
        raise ValueError(f"{path}: expected a JSON object with a \"backend\" name")
    return info


def read_run_config(path: str | os.PathLike[str], resuming: bool = False) -> dict[str, Any]:
    """The JSON object of a run folder's ``config.json``; ``path`` is the file or the run folder.

    A damaged file is a ValueError naming it; with ``resuming`` the message adds that the run cannot be
    resumed (what a damaged spec means to ``--resume``).
    """
    path = Path(path)
    if path.is_dir():
        path = path / CONFIG_FILE
    try:
        d = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        lost = "; the run's spec is lost, so it cannot be resumed" if resuming else ""
        raise ValueError(f"{path}: not valid JSON ({exc}){lost}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: expected a JSON object (the run's spec), got {type(d).__name__}")
    return d


#: what a cell of a column must hold (:func:`read_csv_table`): ``key`` an integer, never empty;
#: ``integer`` an integer; ``integer?`` an integer or empty; ``number`` a number or empty (NaN);
#: ``flag`` 0 or 1
CellKind = str
#: the kind of every column of ``results.csv`` (a column a table lacks is not checked, see
#: :data:`REQUIRED_RESULTS_COLUMNS`)
RESULTS_KINDS: dict[str, CellKind] = {
    "repeat": "key", "iteration": "key", "member": "key", "alpha": "number", "train_return": "number",
    "train_success": "number", "eval_return": "number", "eval_success": "number", "env_steps": "integer",
    "wall_time_s": "number", "cloned_from": "integer?", "failed": "flag", "handover_solved": "number",
    "learner_success": "number", "episode_return": "number", "episode_steps": "number", "all_env_steps": "integer"}
#: the kind of every column of ``lineage.csv``
LINEAGE_KINDS: dict[str, CellKind] = {"repeat": "key", "iteration": "key", "member": "key", "parent": "integer",
                                      "alpha_before": "number", "alpha_after": "number"}
#: the kind of every column of ``episodes.csv``
EPISODES_KINDS: dict[str, CellKind] = {"repeat": "key", "iteration": "key", "member": "key", "episode": "key",
                                       "return": "number", "success": "number", "distance": "number"}
#: the kind of every column of ``selection.csv``
SELECTION_KINDS: dict[str, CellKind] = {
    "repeat": "key", "iteration": "key", "member": "key", "parent": "integer?", "tested": "integer?",
    "decided": "decision",
    "on": "on?", "p_value": "number", "alpha_before": "number", "alpha_after": "number",
    "tested_episodes": "integer?", "member_episodes": "integer?"}
#: the words of ``selection.csv``'s ``decided`` and ``on`` columns
DECISIONS = ("evidence", "explore", "failed")
EVIDENCE_ON = ("return", "success", "distance")
_WANT_CELL = {"key": "an integer", "integer": "an integer", "integer?": "an integer or empty",
              "number": "a number or empty", "flag": "0 or 1", "decision": " or ".join(DECISIONS),
              "on?": " or ".join(EVIDENCE_ON) + " or empty"}


def _cell_ok(cell: str, kind: CellKind) -> bool:
    s = cell.strip()
    if kind == "flag":
        return s in ("0", "1")
    if kind == "decision":
        return s in DECISIONS
    if kind == "on?":
        return s == "" or s in EVIDENCE_ON
    if kind == "number":
        try:
            parse_float(s)
        except ValueError:
            return False
        return True
    if s == "" and kind == "integer?":
        return True
    try:
        int(s)
    except ValueError:
        return False
    return True


def read_csv_table(path: str | os.PathLike[str], kinds: dict[str, CellKind] | None = None,
                   required: Iterable[str] = (), other: CellKind | None = None) -> pd.DataFrame:
    """One CSV table of a run folder, checked, every cell as the text written (``""`` for an empty cell),
    header names stripped of spaces; blank lines are skipped. An empty file is a table without columns.

    :param kinds: what the cells of a column must hold (:data:`CellKind`), for the columns the table has
    :param required: the columns the table must have
    :param other: the kind of every column ``kinds`` does not name (None: not checked)
    :raises FileNotFoundError: there is no file at ``path``
    :raises ValueError: the table is damaged, in one line naming the file and the line: not UTF-8 text, a
        column named twice or missing, a row with more or fewer cells than the header (a row cut in the
        middle), a file that ends inside its last row, or a cell that is not what its column holds
    """
    import pandas as pd

    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (expected a CSV table)") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        for cells in reader:
            if not cells or (len(cells) == 1 and not cells[0].strip()):
                continue  # a blank line
            if header is None:
                header = [c.strip() for c in cells]
                continue
            if len(cells) != len(header):
                raise ValueError(f"{path}, line {reader.line_num}: {len(cells)} cell(s) where the header has "
                                 f"{len(header)}: the row is cut or has extra cells")
            rows.append(cells)
            lines.append(reader.line_num)
    except csv.Error as exc:
        raise ValueError(f"{path}, line {reader.line_num}: not a readable CSV row ({exc})") from None
    if header is None:
        return pd.DataFrame()
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:
        raise ValueError(f"{path}, line 1: column(s) {', '.join(map(repr, twice))} named twice")
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (has: {', '.join(header) or 'none'})")
    if rows and not text.endswith(("\n", "\r")):
        raise ValueError(f"{path}, line {lines[-1]}: the file ends inside this row (the row is cut)")
    wanted = [(j, c, (kinds or {}).get(c, other)) for j, c in enumerate(header)]
    checks = [(j, c, k) for j, c, k in wanted if k is not None]
    for cells, line in zip(rows, lines):
        for j, c, kind in checks:
            if not _cell_ok(cells[j], kind):
                raise ValueError(f"{path}, line {line}: column {c!r} must hold {_WANT_CELL[kind]}, got {cells[j]!r}")
    return pd.DataFrame(rows, columns=header, dtype=object) if rows else pd.DataFrame(columns=header, dtype=object)


def read_results_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """The one reader of ``run_dir/results.csv``: the table, checked (:func:`read_csv_table` with
    :data:`RESULTS_KINDS` and :data:`REQUIRED_RESULTS_COLUMNS`), every cell as the text written;
    :func:`read_results_rows` and :func:`read_results_columns` are built on it.

    :raises FileNotFoundError: the folder has no ``results.csv``
    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    path = Path(run_dir) / RESULTS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} does not exist: is {str(run_dir)!r} a finished run folder?")
    return read_csv_table(path, RESULTS_KINDS, REQUIRED_RESULTS_COLUMNS)


def read_lineage_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """``run_dir/lineage.csv``, checked (:data:`LINEAGE_KINDS`, every column required), every cell as the
    text written; a folder without the file gives an empty table with the columns.

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    import pandas as pd

    path = Path(run_dir) / LINEAGE_FILE
    if not path.is_file():
        return pd.DataFrame(columns=LINEAGE_COLUMNS, dtype=object)
    return read_csv_table(path, LINEAGE_KINDS, LINEAGE_COLUMNS)


def read_episodes_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame | None:
    """``run_dir/episodes.csv``, checked (:data:`EPISODES_KINDS`, every column required), every cell as
    the text written; None when the folder has no ``episodes.csv`` (a run folder from before it existed).

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    return _read_optional(Path(run_dir) / EPISODES_FILE, EPISODES_KINDS, EPISODES_COLUMNS)


def read_selection_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame | None:
    """``run_dir/selection.csv``, checked (:data:`SELECTION_KINDS`, every column required), every cell as
    the text written; None when the folder has none (a run of the paper rule).

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    return _read_optional(Path(run_dir) / SELECTION_FILE, SELECTION_KINDS, SELECTION_COLUMNS)


def _read_optional(path: Path, kinds: dict[str, CellKind], columns: list[str]) -> pd.DataFrame | None:
    """The table at ``path`` checked with every one of ``columns`` required, or None when there is none."""
    return read_csv_table(path, kinds, columns) if path.is_file() else None


def read_metrics_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame | None:
    """``run_dir/metrics.csv``, checked (the :data:`KEY_COLUMNS` integers, every other column numbers),
    every cell as the text written; None when the folder has no ``metrics.csv``.

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        return None
    return read_csv_table(path, {c: "key" for c in KEY_COLUMNS}, KEY_COLUMNS, other="number")


def check_tables(run_dir: str | os.PathLike[str]) -> str | None:
    """The first damage found in ``run_dir``'s ``results.csv``, ``lineage.csv`` and ``metrics.csv`` (the
    reader's one-line message), or None when every table there reads (a table not written yet is fine)."""
    out = Path(run_dir)
    try:
        if (out / RESULTS_FILE).is_file():
            read_results_table(out)
        read_lineage_table(out)
        read_metrics_table(out)
        read_episodes_table(out)
        read_selection_table(out)
    except ValueError as exc:
        return str(exc)
    return None


def read_results_rows(run_dir: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The rows of ``run_dir/results.csv`` as dicts of strings (as :class:`csv.DictReader` gives them),
    in file order, checked by :func:`read_results_table`: what :func:`assistrl.lineage.lineage_trace` and
    :func:`~assistrl.lineage.best_final_member` take."""
    rows: list[dict[str, str]] = read_results_table(run_dir).to_dict("records")
    return rows


def parse_float(text: str | None) -> float:
    """One CSV cell as a float; empty, ``None``, ``nan``, ``none``, ``null`` or ``na`` give NaN
    (:func:`assistrl.validation.parse_cell`, the one rule for an empty cell).

    >>> parse_float(" 2.5 "), parse_float(""), parse_float("NaN")
    (2.5, nan, nan)

    :raises ValueError: the cell is text that is not a number
    """
    return parse_cell(text)


def _parse_column(cells: list[str]) -> tuple[np.ndarray, int | None]:
    """The cells as floats (NaN where not a number) and the index of the first non-number, if any."""
    out = np.empty(len(cells), dtype=float)
    bad = None
    for i, cell in enumerate(cells):
        try:
            out[i] = parse_float(cell)
        except ValueError:
            out[i] = math.nan
            if bad is None:
                bad = i
    return out, bad


def read_results_columns(run_dir: str | os.PathLike[str],
                         required: tuple[str, ...] = REQUIRED_RESULTS_COLUMNS) -> dict[str, np.ndarray]:
    """Each column of ``run_dir/results.csv`` as a 1-D float array, one entry per row in file order
    (empty cells are NaN, and so are the cells of a column outside :data:`RESULTS_KINDS` that are not
    numbers), read by :func:`read_results_table`.

    :raises FileNotFoundError: the folder has no ``results.csv``
    :raises ValueError: the table is damaged (:func:`read_csv_table`), a column of ``required`` is
        missing, or the table has no rows
    """
    path = Path(run_dir) / RESULTS_FILE
    table = read_results_table(run_dir)
    header = list(table.columns)
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (has: {', '.join(header) or 'none'})")
    if len(table) == 0:
        raise ValueError(f"{path}: no data rows")
    cols = {c: _parse_column(table[c].tolist())[0] for c in header}
    if "failed" not in cols:  # a table from before the column existed: no member failed
        cols["failed"] = np.zeros(len(table))
    return cols


# ---------------------------------------------------------------------------------------------------
# checkpoints


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` (tensors and plain containers) to ``path`` with ``torch.save``, atomically. A
    population's ``state_dict`` holds CPU tensors whatever its device, so the file opens anywhere."""
    import torch

    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


def load_checkpoint(path: Path, map_location: Any = "cpu") -> dict[str, Any]:
    """A checkpoint written by :func:`save_checkpoint` (``torch.load(..., weights_only=True)``); a
    damaged file is a ValueError naming it.

    :param map_location: where its tensors are put (``torch.load``'s ``map_location``). The default,
        CPU, opens a checkpoint on any machine, whatever device wrote it; a population copies its part
        onto its own device in ``load_state_dict``, and the sharded executors send CPU tensors to their
        shards.
    """
    import torch

    try:
        state = torch.load(path, weights_only=True, map_location=map_location)
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for a damaged file
        first_line = str(exc).splitlines()[0] if str(exc) else "empty"
        raise ValueError(f"{path} cannot be read ({type(exc).__name__}: {first_line}): "
                         "the file is damaged (truncated, empty or not a checkpoint), so the iterations it held cannot "
                         "be recovered; move it away, then resume with --restart to start over") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path} is not an assistrl checkpoint (it holds a {type(state).__name__})")
    return state


# ---------------------------------------------------------------------------------------------------
# the lock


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
