"""The Python API: train a spec and read the run folder it leaves, as ``assistrl train`` does.

:func:`train` takes the spec the command line takes (an :class:`~assistrl.spec.config.ExperimentConfig`, a
dict, a TOML file, or nothing for the defaults) with fields on top, validates it in the same place,
trains, and returns a :class:`Run`; :func:`load` opens a run folder, finished or not. Every refusal
and failure is an :class:`~assistrl.errors.AssistRLError` carrying the one line the command line
prints.

>>> import tempfile, assistrl
>>> folder = tempfile.mkdtemp()
>>> run = assistrl.train(out=f"{folder}/run", progress=False, tensorboard=False, schedule="constant",
...                      alpha=[0.0, 0.1], population=2, iterations=2, steps_per_iteration=64, eval_episodes=1,
...                      num_workers=0, env_kwargs={"max_episode_steps": 60},
...                      ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})
>>> run.results[["iteration", "member", "alpha"]].values.tolist()
[[0.0, 0.0, 0.0], [0.0, 1.0, 0.1], [1.0, 0.0, 0.0], [1.0, 1.0, 0.1]]
>>> run.finished, run.best_member().member in (0, 1), len(run.schedule())
(True, True, 2)
>>> assistrl.load(f"{folder}/run").config.population
2
>>> assistrl.train(population=0)
Traceback (most recent call last):
assistrl.errors.AssistRLError: population = 0 is not allowed: must be >= 1
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import AssistRLError, one_line, user_errors

if TYPE_CHECKING:
    import pandas as pd

    from .executors import ExecutorSpec
    from .spec.config import ExperimentConfig

__all__ = ["Member", "Run", "default_out", "load", "resolve_spec", "resume", "train"]


@dataclass(frozen=True)
class Member:
    """One member of a run at the last iteration of its repeat (:meth:`Run.best_member`).

    :param repeat: the repeat
    :param member: the member's index
    :param eval_return: its evaluation return (alpha 0) at that iteration
    :param alpha: the alpha it trained with in that iteration
    """

    repeat: int
    member: int
    eval_return: float
    alpha: float


def resolve_spec(spec_or_path: ExperimentConfig | Mapping[str, Any] | str | os.PathLike[str] | None = None,
                 **fields: Any) -> ExperimentConfig:
    """The validated spec: ``spec_or_path`` (a spec, a flat dict as a spec file holds it, a TOML file, or
    None for the defaults) with ``fields`` merged on top as ``assistrl train``'s flags and ``--set``
    are (tables key by key: ``ppo={"learning_rate": 1e-3}`` changes one hyperparameter)."""
    from .spec.config import ExperimentConfig
    from .spec.files import load_config, merge_overrides

    if isinstance(spec_or_path, ExperimentConfig):
        if not fields:
            spec_or_path.validate()
            return spec_or_path
        return ExperimentConfig.from_dict(merge_overrides(spec_or_path.to_dict(), fields))
    if isinstance(spec_or_path, Mapping):
        return ExperimentConfig.from_dict(merge_overrides(dict(spec_or_path), fields))
    if spec_or_path is None:
        return ExperimentConfig.from_dict(merge_overrides({}, fields))
    if isinstance(spec_or_path, (str, os.PathLike)):
        return load_config(spec_or_path, fields)
    raise ValueError(f"spec_or_path = {spec_or_path!r} is not allowed: must be an ExperimentConfig, a dict, the "
                     "path of a TOML spec, or None")


def default_out(cfg: ExperimentConfig) -> Path:
    """The run folder ``assistrl train`` writes when none is given: ``runs/<name>-<env>-<date-time>``."""
    return Path(f"runs/{cfg.name}-{cfg.env}-{time.strftime('%Y%m%d-%H%M%S')}")


def train(spec_or_path: ExperimentConfig | Mapping[str, Any] | str | os.PathLike[str] | None = None,
          out: str | os.PathLike[str] | None = None, *, progress: bool = True, tensorboard: bool = True,
          executor: ExecutorSpec | None = None, **fields: Any) -> Run:
    """Train a spec and return its :class:`Run` (what ``assistrl train`` does).

    :param spec_or_path: the spec (see :func:`resolve_spec`); None: the defaults
    :param out: the run folder to write (default: :func:`default_out`); it must not hold a run yet
    :param progress: show a progress bar on stderr
    :param tensorboard: also write TensorBoard event files under ``out/tb``
    :param executor: where the members train (default: this process, :class:`~assistrl.executors.ExecutorSpec`)
    :param fields: spec fields on top of ``spec_or_path`` (``iterations=2``, ``ppo={"num_envs": 4}``)
    :raises AssistRLError: the spec is refused, or the run fails (the message is one line)
    """
    from .run.folder import check_run_path

    try:
        folder = None if out is None else check_run_path(out)
        _check_flags(progress=progress, tensorboard=tensorboard)
    except ValueError as exc:
        raise AssistRLError(str(exc)) from None
    try:
        from .driver.experiment import run

        cfg = resolve_spec(spec_or_path, **fields)
        folder = default_out(cfg) if folder is None else folder
        # run() is the one gate: the spec, the executor, one environment of the spec and the device are
        # checked there, before the folder is touched
        run(cfg, folder, progress=progress, tensorboard=tensorboard, executor=executor)
    except user_errors() as exc:
        hint = None if folder is None else f"assistrl train --resume {folder}"
        raise AssistRLError(one_line(exc, folder, hint)) from exc
    return Run(folder, cfg)  # the spec validated above is the one config.json holds


def resume(path: str | os.PathLike[str], *, progress: bool = True, tensorboard: bool = True,
           executor: ExecutorSpec | None = None, device: str | None = None, restart: bool = False) -> Run:
    """Continue the interrupted run in folder ``path`` from its last checkpoint and return its :class:`Run`
    (what ``assistrl train --resume`` does): its ``config.json`` is the spec, checked once; a finished run
    is left as it is.

    :param executor: where the members train now (the results do not depend on it)
    :param device: train on this device from now on (``cpu``, ``cuda``, ``auto``); config.json keeps the
        device the run started with
    :param restart: start over from iteration 0 a run whose ``checkpoint.pt`` is gone
    :raises AssistRLError: an argument is refused (a ``path`` that is not a folder's, an ``executor`` that is
        not an :class:`~assistrl.executors.ExecutorSpec`, a flag that is not True or False), the folder cannot
        be resumed, or the run fails (the message is one line)
    """
    from .run.folder import check_run_path

    folder: Path | None = None
    try:
        folder = check_run_path(path, "path")
        _check_flags(progress=progress, tensorboard=tensorboard, restart=restart)
        from .driver.experiment import run

        run(None, folder, resume=True, progress=progress, tensorboard=tensorboard, executor=executor,
            device=device, restart=restart)
    except user_errors() as exc:
        hint = None if folder is None else f"assistrl train --resume {folder}"
        raise AssistRLError(one_line(exc, folder, hint)) from exc
    assert folder is not None
    return load(folder)


def _check_flags(**flags: Any) -> None:
    """Refuse, in one line naming it, a flag of :func:`train` or :func:`resume` that is not True or False."""
    for name, value in flags.items():
        if not isinstance(value, bool):
            raise ValueError(f"{name} = {value!r} is not allowed: must be True or False")


def load(path: str | os.PathLike[str]) -> Run:
    """The :class:`Run` in folder ``path``, finished or not (its ``config.json`` must be there).

    :raises AssistRLError: ``path`` is not a run folder, or its spec cannot be read
    """
    from .run.folder import CONFIG_FILE
    from .run.json_files import read_run_config
    from .spec.config import ExperimentConfig

    folder = Path(path)
    try:
        if not (folder / CONFIG_FILE).is_file():
            raise FileNotFoundError(f"{str(folder)!r} is not a run folder: it has no {CONFIG_FILE}")
        cfg = ExperimentConfig.from_dict(read_run_config(folder / CONFIG_FILE), source=str(folder / CONFIG_FILE),
                                         recorded=True)
    except user_errors() as exc:
        raise AssistRLError(one_line(exc)) from exc
    return Run(folder, cfg)


def _numeric(table: pd.DataFrame) -> pd.DataFrame:
    """A table read as text with every column as numbers (an empty cell: NaN)."""
    import pandas as pd

    return table.apply(lambda col: pd.to_numeric(col.mask(col == "")))


class Run:
    """A run folder and its spec (:func:`train`, :func:`load`). The tables are read when asked for, so
    a run still training shows the iterations it has finished.

    :param path: the run folder
    :param config: its spec (``config.json``)
    """

    def __init__(self, path: Path, config: ExperimentConfig):
        self.path = path
        self.config = config

    def __repr__(self) -> str:
        cfg = self.config
        done = len(self.results) // cfg.population
        return (f"Run({str(self.path)!r}, {cfg.schedule} {cfg.algo} on {cfg.env}, {done} of "
                f"{cfg.repeats * cfg.iterations} iterations)")

    def _read(self, reader: Any) -> Any:
        try:
            return reader(self.path)
        except user_errors() as exc:
            raise AssistRLError(one_line(exc)) from exc

    @property
    def results(self) -> pd.DataFrame:
        """``results.csv``: one row per repeat, iteration and member (no rows before the first iteration)."""
        import pandas as pd

        from .run.folder import RESULTS_COLUMNS, RESULTS_FILE
        from .run.tables import read_results_table

        if not (self.path / RESULTS_FILE).is_file():
            return pd.DataFrame(columns=RESULTS_COLUMNS, dtype=float)
        return _numeric(self._read(read_results_table))

    @property
    def lineage(self) -> pd.DataFrame:
        """``lineage.csv``: one row per PBT exploit (none for a schedule without PBT)."""
        from .run.tables import read_lineage_table

        return _numeric(self._read(read_lineage_table))

    @property
    def metrics(self) -> pd.DataFrame:
        """``metrics.csv``: the training diagnostics, one row per repeat, iteration and member."""
        import pandas as pd

        from .run.folder import metric_columns
        from .run.tables import read_metrics_table

        table = self._read(read_metrics_table)
        if table is None:
            columns = metric_columns(self.config.algo, self.config.env, self.config.env_kwargs)
            return pd.DataFrame(columns=columns, dtype=float)
        return _numeric(table)

    @property
    def finished(self) -> bool:
        """Whether every repeat has trained every iteration."""
        cfg = self.config
        return len(self.results) >= cfg.repeats * cfg.iterations * cfg.population

    def best_member(self, repeat: int | None = None) -> Member:
        """The member with the best evaluation return at the last iteration of ``repeat`` (None: of the
        repeat where that return is highest), as ``assistrl render`` picks it.

        :raises AssistRLError: the run has no results yet
        """
        from .run.lineage import best_final_member
        from .run.tables import read_results_rows

        rows = self._read(read_results_rows)
        repeats = sorted({int(r["repeat"]) for r in rows}) if repeat is None else [repeat]
        if not rows or not repeats:
            raise AssistRLError(f"{self.path} has no results yet: no iteration has finished")
        best: Member | None = None
        for r in repeats:
            try:
                m = best_final_member(rows, repeat=r)
            except ValueError as exc:
                raise AssistRLError(one_line(exc)) from exc
            row = next(x for x in reversed(rows) if int(x["repeat"]) == r and int(x["member"]) == m)
            cand = Member(r, m, float(row["eval_return"] or "nan"), float(row["alpha"]))
            if best is None or cand.eval_return > best.eval_return or best.eval_return != best.eval_return:
                best = cand
        assert best is not None
        if not math.isfinite(best.eval_return):
            which = "its repeats" if repeat is None else f"repeat {repeat}"
            raise AssistRLError(f"{self.path}: no member has a finite evaluation return at the last iteration of "
                                f"{which} (every member failed; results.csv marks each in its failed column)")
        return best

    def schedule(self) -> pd.Series:
        """The learned alpha per iteration: the median alpha of the top half of the members (ranked by
        evaluation return) at each iteration, pooled over repeats, the statistic the alpha plots draw
        (:func:`~assistrl.analysis.stats.top_half_median`).

        :raises AssistRLError: the run has no results yet
        """
        import pandas as pd

        from .analysis.io import load_run
        from .analysis.stats import top_half_median

        data = self._read(load_run)
        curve = top_half_median(data.grid("alpha"), data.grid("eval_return"))
        return pd.Series(curve, index=pd.Index(data.iterations.astype(int), name="iteration"), name="alpha")
