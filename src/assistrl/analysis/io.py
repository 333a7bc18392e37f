"""Read run folders and figure folders written by the trainer.

This module reads *only files*: it never imports the trainer. It reads them with
:mod:`assistrl.run.folder`, which owns the run folder (its docstring says what each file holds). Of a
**run folder** it uses

* ``config.json``: the resolved config (a JSON object; keys used here: ``name``, ``figure``, ``env``,
  ``algo``, ``schedule``, ``population``, ``iterations``, ``steps_per_iteration``, ``eval_episodes``,
  ``repeats``, ``seed``, ``step_until``);
* ``results.csv``: one row per (repeat, iteration, member) with (at least) the columns in
  :data:`RESULT_COLUMNS`;
* ``metrics.csv`` (if there): the training diagnostics (:func:`load_metrics`).

A **figure folder** (``assistrl reproduce fig1``) holds one run folder per variant as a subdirectory
and possibly a ``figure.json`` (``{"figure": "fig1", "wall_time_s": ...}``).

:func:`load_run` turns a run folder into a :class:`RunData` whose :meth:`RunData.grid` gives any
numeric column as a ``(repeats, iterations, members)`` array (missing rows and empty cells are NaN).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..run.folder import CONFIG_FILE, KEY_COLUMNS, METRICS_FILE, REQUIRED_RESULTS_COLUMNS, RESULTS_FILE
from ..run.json_files import read_run_config
from ..run.tables import parse_float, read_lineage_table, read_metrics_table, read_results_columns
from ..validation import is_int

__all__ = [
    "CONFIG_FILE",
    "FIGURE_FILE",
    "RESULTS_FILE",
    "RESULT_COLUMNS",
    "RunData",
    "base_figure",
    "is_goal_env",
    "registered_facts",
    "expand_run_dirs",
    "figure_label",
    "group_by_figure",
    "is_figure_dir",
    "is_run_dir",
    "load_figure_meta",
    "load_run",
    "load_runs",
    "load_metrics",
    "METRICS_FILE",
]

#: the file of a figure folder that describes it (written by ``assistrl reproduce``)
FIGURE_FILE = "figure.json"

#: Columns every ``results.csv`` must have (:data:`assistrl.run.folder.REQUIRED_RESULTS_COLUMNS`).
RESULT_COLUMNS: tuple[str, ...] = REQUIRED_RESULTS_COLUMNS

PathArg = str | PathLike[str]


def registered_facts(env: str) -> Any:
    """The registered facts of ``env`` (:func:`assistrl.assist.env_facts`), or None for an id no assist
    is registered for in this process (a run folder of a user's environment read without its plugin)."""
    from ..assist import env_facts

    try:
        return env_facts(env)
    except ValueError:
        return None


def is_goal_env(env: str) -> bool:
    """Whether ``env`` was registered as a goal environment (:attr:`assistrl.assist.EnvFacts.goal`).

    >>> is_goal_env("FetchPush-v4"), is_goal_env("LunarLander-v3")
    (True, False)
    """
    facts = registered_facts(env)
    return facts is not None and facts.goal


@dataclass(frozen=True)
class RunData:
    """One run folder in memory.

    Attributes:
        path: the run folder.
        config: the parsed ``config.json``.
        columns: each column of ``results.csv`` as a 1-D float array (one entry per row, in file
            order; empty cells are NaN; ``cloned_from`` is NaN where no clone happened).
        repeats, iterations, members: the sorted distinct values of those columns; they index the
            axes of :meth:`grid`.
    """

    path: Path
    config: dict[str, Any]
    columns: dict[str, np.ndarray]
    repeats: np.ndarray = field(repr=False)
    iterations: np.ndarray = field(repr=False)
    members: np.ndarray = field(repr=False)

    @property
    def name(self) -> str:
        """The variant label (``config["name"]``, else the folder name)."""
        return str(self.config.get("name") or self.path.name)

    @property
    def figure(self) -> str | None:
        """``config["figure"]`` if set, else ``None``."""
        fig = self.config.get("figure")
        return str(fig) if fig else None

    @property
    def env(self) -> str:
        """The environment id (``config["env"]``, ``""`` if absent)."""
        return str(self.config.get("env") or "")

    @property
    def algo(self) -> str:
        """The algorithm (``config["algo"]``, ``""`` if absent)."""
        return str(self.config.get("algo") or "")

    @property
    def schedule(self) -> str:
        """The alpha schedule (``config["schedule"]``, ``"none"`` if absent)."""
        return str(self.config.get("schedule") or "none")

    @property
    def is_goal_env(self) -> bool:
        """True for an env registered as a goal environment (:func:`is_goal_env`)
        or when ``eval_success`` has any finite value."""
        if is_goal_env(self.env):
            return True
        return bool(np.isfinite(self.columns["eval_success"]).any())

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(repeats, iterations, members)`` of :meth:`grid`."""
        return (len(self.repeats), len(self.iterations), len(self.members))

    @property
    def iterations_planned(self) -> int | None:
        """Iterations the spec asks for, over all repeats (``repeats x iterations`` of ``config.json``;
        None when the config does not say)."""
        its, reps = self.config.get("iterations"), self.config.get("repeats", 1)
        if not is_int(its) or not is_int(reps):
            return None
        return its * reps

    @property
    def iterations_done(self) -> int:
        """Iterations with rows in ``results.csv``, over all repeats."""
        if not len(self.columns["repeat"]):
            return 0
        return len(set(zip(self.columns["repeat"].tolist(), self.columns["iteration"].tolist())))

    @property
    def finished(self) -> bool:
        """Whether the run has every iteration its spec asks for (a run whose spec does not say is)."""
        planned = self.iterations_planned
        return planned is None or self.iterations_done >= planned

    @property
    def unfinished_note(self) -> str:
        """``"unfinished: 12 of 60 iterations"`` for an unfinished run, else ``""``."""
        return "" if self.finished else f"unfinished: {self.iterations_done} of {self.iterations_planned} iterations"

    def failed_at_end(self) -> tuple[int, int]:
        """``(failed, members)``: how many members had failed (``results.csv``'s ``failed`` column) at the
        last iteration of their repeat, and how many members there are, over all repeats."""
        n_rep, _, n_mem = self.shape
        if "failed" not in self.columns:
            return 0, n_rep * n_mem
        failed = self.grid("failed")
        count = 0
        for r in range(n_rep):
            rows = np.flatnonzero(np.isfinite(failed[r]).any(axis=1))
            if rows.size:
                count += int(np.nansum(failed[r, rows[-1]] > 0))
        return count, n_rep * n_mem

    def select_repeats(self, repeats: Iterable[int]) -> RunData:
        """This run restricted to the given repeat indices (rows of other repeats dropped;
        ``config["repeats"]`` becomes their number), e.g. to compare a 3-repeat figure's first repeat
        with a 1-repeat run that has the same seed.

        Raises:
            ValueError: a requested repeat is not in the run.
        """
        want = sorted({int(r) for r in repeats})
        have = set(self.repeats.astype(int).tolist())
        missing = [r for r in want if r not in have]
        if missing or not want:
            raise ValueError(f"{self.path}: repeat(s) {missing or want} not in the run (it has {sorted(have)})")
        keep = np.isin(self.columns["repeat"], want)
        cols = {k: v[keep] for k, v in self.columns.items()}
        return RunData(path=self.path, config={**self.config, "repeats": len(want)}, columns=cols,
                       repeats=np.unique(cols["repeat"]), iterations=np.unique(cols["iteration"]),
                       members=np.unique(cols["member"]))

    def grid(self, column: str) -> np.ndarray:
        """Return ``column`` as a float array of shape :attr:`shape`; missing rows are NaN.

        If a (repeat, iteration, member) appears more than once the last row wins.
        """
        if column not in self.columns:
            raise KeyError(f"{self.path / RESULTS_FILE} has no column {column!r}")
        out = np.full(self.shape, np.nan)
        r = np.searchsorted(self.repeats, self.columns["repeat"])
        t = np.searchsorted(self.iterations, self.columns["iteration"])
        m = np.searchsorted(self.members, self.columns["member"])
        out[r, t, m] = self.columns[column]
        return out


def is_run_dir(path: PathArg) -> bool:
    """True if ``path`` is a directory holding both ``config.json`` and ``results.csv``."""
    p = Path(path)
    return p.is_dir() and (p / CONFIG_FILE).is_file() and (p / RESULTS_FILE).is_file()


def is_figure_dir(path: PathArg) -> bool:
    """True if ``path`` is a directory (not a run folder) with at least one run folder inside."""
    p = Path(path)
    if not p.is_dir() or is_run_dir(p):
        return False
    return any(is_run_dir(c) for c in p.iterdir())


def load_run(path: PathArg) -> RunData:
    """Load one run folder.

    Raises:
        FileNotFoundError: ``path`` does not exist, or lacks ``config.json`` or ``results.csv``
            (the message names the path and the missing file(s)).
        ValueError: a file is malformed (not JSON; a damaged ``results.csv``, ``lineage.csv`` or
            ``metrics.csv``, named with its line; no rows).
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"run folder {p} does not exist")
    if not p.is_dir():
        raise ValueError(f"{p} is not a directory (expected a run folder with {CONFIG_FILE} and {RESULTS_FILE})")
    missing = [f for f in (CONFIG_FILE, RESULTS_FILE) if not (p / f).is_file()]
    if missing:
        raise FileNotFoundError(f"{p} is not a run folder: missing {' and '.join(missing)}")
    config = read_run_config(p)
    if config.get("plugins"):  # the run's own extensions: its algorithm's diagnostics, its env's threshold
        from ..plugins import import_plugins

        import_plugins(config["plugins"], f"{p / CONFIG_FILE}")
    cols = read_results_columns(p, required=RESULT_COLUMNS)
    # the other tables are checked now too, so that a damaged one is refused before anything is drawn
    read_lineage_table(p)
    read_metrics_table(p)
    return RunData(
        path=p,
        config=config,
        columns=cols,
        repeats=np.unique(cols["repeat"]),
        iterations=np.unique(cols["iteration"]),
        members=np.unique(cols["member"]),
    )


def load_metrics(run: RunData) -> dict[str, np.ndarray]:
    """The training diagnostics of ``run`` (its ``metrics.csv``), each metric a ``(repeats, iterations,
    members)`` array on the axes of :meth:`RunData.grid` (rows it lacks are NaN); ``{}`` when the run
    folder has no ``metrics.csv`` (runs written before it existed)."""
    table = read_metrics_table(run.path)
    if table is None:
        return {}
    header = list(table.columns)
    out = {c: np.full(run.shape, np.nan) for c in header if c not in KEY_COLUMNS}
    keys = np.array([[int(x) for x in table[c]] for c in KEY_COLUMNS]).reshape(len(KEY_COLUMNS), -1)
    values = {c: np.array([parse_float(x) for x in table[c]], dtype=float) for c in out}
    for n in range(len(table)):
        idx = []
        for axis, k in zip((run.repeats, run.iterations, run.members), keys[:, n]):
            pos = int(np.searchsorted(axis, k))
            if pos >= len(axis) or axis[pos] != k:
                break
            idx.append(pos)
        else:
            for c in out:
                out[c][tuple(idx)] = values[c][n]
    return out


def expand_run_dirs(paths: PathArg | Iterable[PathArg]) -> list[Path]:
    """Turn run folders and figure folders into a list of run folders (duplicates removed).

    A run folder is kept as is; a figure folder is replaced by its run-folder subdirectories in
    sorted order.

    Raises:
        FileNotFoundError: a path does not exist.
        ValueError: a path is neither a run folder nor a figure folder (the message says what a
            run folder needs), or no path was given.
    """
    if isinstance(paths, (str, PathLike)):
        paths = [paths]
    out: list[Path] = []
    seen: set[Path] = set()
    given = [Path(p) for p in paths]
    if not given:
        raise ValueError("no run or figure folders given")
    for p in given:
        if not p.exists():
            raise FileNotFoundError(f"{p} does not exist")
        if is_run_dir(p):
            found = [p]
        elif is_figure_dir(p):
            found = sorted(c for c in p.iterdir() if is_run_dir(c))
        else:
            raise ValueError(
                f"{p} is neither a run folder (needs {CONFIG_FILE} and {RESULTS_FILE}) nor a figure folder "
                f"(needs subdirectories that are run folders)"
            )
        for f in found:
            key = f.resolve()
            if key not in seen:
                seen.add(key)
                out.append(f)
    return out


def load_runs(paths: PathArg | Iterable[PathArg]) -> list[RunData]:
    """:func:`expand_run_dirs` then :func:`load_run` on each."""
    return [load_run(p) for p in expand_run_dirs(paths)]


def load_figure_meta(run_path: PathArg) -> dict[str, Any] | None:
    """The ``figure.json`` of the figure folder containing ``run_path`` (its parent), or ``None``."""
    f = Path(run_path).parent / FIGURE_FILE
    if not f.is_file():
        return None
    try:
        meta = json.loads(f.read_text())
    except json.JSONDecodeError:
        return None
    return meta if isinstance(meta, dict) else None


#: a figure label: a paper figure ``fig<N>``, or an ablation of it ``fig<N>-<reading>`` (e.g. ``fig3-impulse``)
_FIGURE_LABEL = re.compile(r"fig(\d+)(?:-[a-z0-9]+)*")


def base_figure(label: str) -> str | None:
    """The paper figure a figure label is (``"fig3"``) or is an ablation of (``"fig3-impulse"`` ->
    ``"fig3"``); ``None`` for any other label."""
    m = _FIGURE_LABEL.fullmatch(label)
    return f"fig{int(m.group(1))}" if m else None


def figure_label(run: RunData) -> str:
    """The figure a run belongs to.

    In order: ``config["figure"]``; ``figure`` in the parent's ``figure.json``; the parent folder's
    name if it looks like ``fig<N>`` or ``fig<N>-<reading>`` (see :func:`base_figure`); else ``"runs"``.
    """
    if run.figure:
        return run.figure
    meta = load_figure_meta(run.path)
    if meta and meta.get("figure"):
        return str(meta["figure"])
    parent = run.path.parent.name.lower()
    if base_figure(parent) is not None:
        return parent
    return "runs"


def group_by_figure(runs: Sequence[RunData]) -> dict[str, dict[str, RunData]]:
    """Group runs as ``{figure: {variant name: run}}``, figures in natural order (fig2 < fig10), each
    ablation right after its figure (fig3 < fig3-impulse < fig3-plain < fig4).

    Raises:
        ValueError: two different run folders of one figure have the same variant name.
    """
    groups: dict[str, dict[str, RunData]] = {}
    for run in runs:
        fig = figure_label(run)
        variants = groups.setdefault(fig, {})
        if run.name in variants and variants[run.name].path.resolve() != run.path.resolve():
            raise ValueError(
                f"figure {fig!r} has two runs named {run.name!r}: {variants[run.name].path} and {run.path}"
            )
        variants[run.name] = run

    def key(fig: str) -> tuple[int, int, str]:
        m = _FIGURE_LABEL.fullmatch(fig.lower())
        return (0, int(m.group(1)), fig) if m else (1, 0, fig)

    return {f: groups[f] for f in sorted(groups, key=key)}
