"""An experiment: the run loop over the population, from a spec to the run folder it leaves.

:class:`~assistrl.spec.config.ExperimentConfig` is the whole spec (a TOML file, CLI flags, or Python);
:func:`run` executes it and writes a *run folder* (``config.json``, ``results.csv``, ``lineage.csv``, ``metrics.csv``,
``tb/``,
``checkpoint.pt``, ``final_repeat{r}.pt``): :mod:`assistrl.run.folder` owns that folder, and its docstring
says what each file holds.

Resume: ``run(..., resume=True)`` (``assistrl train --resume RUN_DIR``) reloads ``checkpoint.pt`` and
continues. Each iteration is a pure function of the checkpointed state (the running training
environments are saved as the seed and actions that rebuild them, see ``trainer/vec_env.py``), so a run
killed at any moment and resumed ends with
the same ``results.csv`` as the run left alone, except ``wall_time_s``. Every file is written to a
temporary name and renamed into place, so no reader ever sees half a file; checkpoints hold only
tensors and plain containers and are loaded with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..executors import Executor, ExecutorSpec, load_executor_state, make_executor
from ..executors.local import auto_workers
from ..run.atomic import remove_stale_temporaries
from ..run.checkpoint import load_checkpoint
from ..run.folder import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    EPISODES_FILE,
    LINEAGE_FILE,
    LOCK_FILE,
    METRICS_FILE,
    RESULTS_FILE,
    SELECTION_FILE,
    check_run_path,
    population_seed,
    run_files_in,
)
from ..run.holdpoint import check_hold, hold_point
from ..run.json_files import read_backend, read_run_config, write_backend, write_run_config
from ..run.lock import lock_run_folder
from ..run.log import RunLog
from ..run.tables import check_tables, read_results_rows, write_tables
from ..schedules.curriculum import Curriculum
from ..spec.config import ExperimentConfig, resolve_recorded

__all__ = ["check_env", "open_run_folder", "run"]


def open_run_folder(cfg: ExperimentConfig | None, out: Path, resume: bool,
                    caller: str = "run()", restart: bool = False) -> tuple[ExperimentConfig, dict | None]:
    """The spec and the checkpoint to start from: the folder's own when resuming, else ``cfg`` (already
    validated by :func:`run`, the one place a spec is checked; a folder that already holds a run is
    refused). Shared by every backend."""
    ckpt_path = out / CHECKPOINT_FILE
    if resume:
        cfg_path = out / CONFIG_FILE
        if not cfg_path.is_file():
            raise FileNotFoundError(f"cannot resume: {str(cfg_path)!r} does not exist")
        cfg = ExperimentConfig.from_dict(read_run_config(cfg_path, resuming=True), source=str(cfg_path),
                                         recorded=True)
        if ckpt_path.is_file():
            state = load_checkpoint(ckpt_path)
            _check_same_spec(cfg, state, cfg_path)
            if restart:
                done = len(state.get("rows", [])) // cfg.population
                raise ValueError(f"--restart starts over a run whose checkpoint.pt is gone, but {out} has one "
                                 f"({done} of {cfg.repeats * cfg.iterations} iterations done): leave out --restart "
                                 "to continue the run, or move the folder away and start a new run")
            return cfg, state
        if restart:
            done = 0
        else:
            try:
                done = len(read_results_rows(out)) if (out / RESULTS_FILE).is_file() else 0
            except ValueError as exc:  # a damaged results.csv, and no checkpoint to restore it from
                raise ValueError(f"{exc}; cannot resume {str(out)!r}: checkpoint.pt is missing too; pass --restart "
                                 "to start the run over from iteration 0 (rewriting its tables), or move the folder "
                                 "away") from None
        if done:
            raise FileNotFoundError(
                f"cannot resume {str(out)!r}: checkpoint.pt is missing but results.csv holds {done} row(s), so the run "
                "cannot continue where it stopped; pass --restart to start it over from iteration 0 (rewriting its "
                "tables), or move the folder away")
        print(f"assistrl: {out} has no checkpoint yet; starting it from iteration 0", file=sys.stderr)
        return cfg, None
    if cfg is None:
        raise ValueError(f"{caller} needs a config unless resume=True")
    held = run_files_in(out)  # the spec itself was validated at the edge (run)
    if held:
        raise FileExistsError(f"{str(out)!r} already holds a run ({', '.join(held)}); resume it with --resume "
                              f"or choose another --out")
    return cfg, None


def check_env(cfg: ExperimentConfig) -> None:
    """Build one environment of ``cfg`` so that bad ``env_kwargs`` or an algorithm that cannot act in
    the environment are refused before a run folder exists, with the value named."""
    import gymnasium as gym

    from ..assist import env_facts, make

    try:
        env = make(cfg.env, **cfg.env_kwargs)
    except TypeError as exc:
        options = env_facts(cfg.env).options
        own = (f"; its assist takes {', '.join(options)}, every other key goes to the environment" if options
               else "; every key goes to the environment")
        raise ValueError(f"env_kwargs = {cfg.env_kwargs!r} is not accepted by {cfg.env}: {exc}{own}") from None
    try:
        cfg.algorithm.check(cfg.algo_config(), env)
        from ..trainer.vec_env import obs_dim_of

        act: Any = env.action_space  # gymnasium types a space's shape as optional
        act_dim = int(np.prod(act.shape)) if isinstance(act, gym.spaces.Box) else 1
        obs_space: Any = env.observation_space
        is_dict = isinstance(obs_space, gym.spaces.Dict)
        goal_dim = int(np.prod(obs_space["desired_goal"].shape)) if is_dict else 0
        check_memory(cfg, obs_dim_of(env.observation_space), act_dim, goal_dim)
    finally:
        env.close()


#: memory of one environment worker process beyond what it shares with its parent (forked, copy on write)
WORKER_MEMORY_MB = 150.0


def estimate_memory(cfg: ExperimentConfig, obs_dim: int, act_dim: int, goal_dim: int = 0) -> dict[str, float]:
    """Bytes the run of ``cfg`` will hold at its largest, by part: the algorithm's own (its descriptor's
    estimate, :attr:`~assistrl.algorithms.Algorithm.memory`: ``networks``, and PPO's ``rollouts`` or
    DDPG/TD3's ``replay``) and ``environments`` (training and evaluation instances, and the worker
    processes). An estimate from the spec alone, by which a spec that cannot fit is refused."""
    acfg = cfg.algo_config()
    out = cfg.algorithm.estimate_memory(cfg, acfg, obs_dim, act_dim, goal_dim)
    P, N, E = cfg.population, acfg.num_envs, cfg.eval_episodes
    workers = auto_workers(cfg, N)
    from ..assist import env_facts

    env_mb = env_facts(cfg.env).memory_mb  # one instance (EnvFacts.memory_mb, given at registration)
    out["environments"] = (P * (N + E) * env_mb + 2 * workers * WORKER_MEMORY_MB) * 2**20
    return out


def check_memory(cfg: ExperimentConfig, obs_dim: int, act_dim: int, goal_dim: int = 0) -> None:
    """Refuse, with the numbers, a spec whose estimated memory (:func:`estimate_memory`) exceeds what the
    machine has available, before anything is allocated."""
    from ..system import available_memory_bytes

    avail = available_memory_bytes()
    if avail is None:
        return
    parts = estimate_memory(cfg, obs_dim, act_dim, goal_dim)
    need = sum(parts.values())
    if need <= 0.9 * avail:
        return
    gib = 2**30
    detail = ", ".join(f"{k} {v / gib:.1f}" for k, v in parts.items() if v >= 0.05 * gib)
    knobs = ", ".join(["population", "steps_per_iteration", *cfg.algorithm.memory_knobs]) + " or eval_episodes"
    raise ValueError(f"this spec needs about {need / gib:.1f} GiB of memory ({detail} GiB; population "
                     f"{cfg.population}, steps_per_iteration {cfg.steps_per_iteration}), but {avail / gib:.1f} GiB "
                     f"are available; lower {knobs}")


def run(cfg: ExperimentConfig | Mapping[str, Any] | None, out_dir: str | os.PathLike[str], resume: bool = False,
        progress: bool = True, stop_after: int | None = None, tensorboard: bool = True, restart: bool = False,
        executor: ExecutorSpec | None = None, device: str | None = None) -> Path:
    """Run ``cfg`` and write its run folder ``out_dir``; returns the folder.

    :param cfg: the spec: an :class:`ExperimentConfig`, or a dict of its fields (validated into one, as a
        TOML file's table is)
    :param resume: continue the run in ``out_dir`` from its ``checkpoint.pt`` (its ``config.json``
        is used; ``cfg`` may be None)
    :param progress: show a progress bar on stderr
    :param stop_after: stop after this many iterations in this call (for tests and time-boxed runs);
        the run can be resumed later
    :param tensorboard: also write TensorBoard event files under ``out_dir/tb`` (``assistrl.run.tblog``)
    :param restart: with ``resume``, start over from iteration 0 a run whose ``checkpoint.pt`` is gone
        (without it, such a resume is refused)
    :param executor: where the members train (:class:`~assistrl.executors.ExecutorSpec`; default local).
        The results do not depend on it, so a run may be resumed on another executor than it started on
        (``backend.json`` records each part).
    :param device: train on this device instead of the spec's ``device`` (``cpu``, ``cuda``, ``cuda:N``,
        ``auto``); with ``resume``, config.json keeps the device the run was started with, and a run
        started on a GPU continues on a CPU or the other way round (checkpoints hold CPU tensors; the
        iterations after the switch round as the new device does). ``backend.json`` records the device
        each part trained on. A GPU this machine does not have is refused before any file is touched.

    One process at a time writes a run folder: ``run`` holds the folder's lock (:func:`lock_run_folder`)
    from before it looks at the folder until it returns, and a second ``run`` on it is refused at once.
    """
    out = check_run_path(out_dir)
    check_hold()  # ASSISTRL_HOLD set by mistake is refused now, not when an iteration reaches it
    if executor is not None and not isinstance(executor, ExecutorSpec):
        raise ValueError(f"executor = {executor!r} is not allowed: must be an ExecutorSpec, e.g. "
                         "assistrl.executors.ExecutorSpec(backend='ray'), or None (this machine)")
    executor = executor or ExecutorSpec()
    if isinstance(cfg, Mapping):
        cfg = ExperimentConfig.from_dict(dict(cfg))
    elif cfg is not None and not isinstance(cfg, ExperimentConfig):
        raise ValueError(f"run() takes an ExperimentConfig or a dict of its fields, got {type(cfg).__name__}")
    if not resume:
        if cfg is None:
            raise ValueError("run() needs a config unless resume=True")
        cfg.validate()
        executor.validate(cfg.population)
        check_env(cfg)
        _check_device(cfg.device if device is None else device, executor, cfg)
    if executor.backend == "ray":  # Ray installed, and the cluster there, before any file is touched
        from ..executors.ray import check_address, check_resources, require_ray

        require_ray()
        check_address(executor.address)
        check_resources(executor.actors, executor.cpus_per_actor, executor.address)
    existed = out.exists()
    # the pid an earlier process left in the lock (None: no lock file yet): a refused command puts it back
    old_lock = (out / LOCK_FILE).read_bytes() if (out / LOCK_FILE).exists() else None
    lock = lock_run_folder(out)
    started = False
    try:
        cfg, state = open_run_folder(cfg, out, resume, caller="run()", restart=restart)
        if device is not None:
            cfg = cfg.model_copy(update={"device": device})
        if resume:  # the folder's own spec, read just now: its device and its population against the executor
            _check_device(cfg.device, executor, cfg)
            executor.validate(cfg.population)
        started = True
        remove_stale_temporaries(out)  # a write cut short by SIGKILL; the lock says no one else writes here
        return _run_locked(cfg, state, out, resume, progress, stop_after, tensorboard, executor)
    except BaseException as exc:
        fresh_failure = (started and not resume and not (out / CHECKPOINT_FILE).exists()
                         and not isinstance(exc, KeyboardInterrupt))
        if not existed and (not started or fresh_failure):
            # a refused spec, or a new run that failed before its first checkpoint: no folder is left behind
            shutil.rmtree(out, ignore_errors=True)
        elif not started:  # a refused command leaves the folder as it was, its lock file too
            if old_lock is None:
                (out / LOCK_FILE).unlink(missing_ok=True)
            else:
                (out / LOCK_FILE).write_bytes(old_lock)
        raise
    finally:
        lock.close()


def _run_locked(cfg: ExperimentConfig, state: dict | None, out: Path, resume: bool, progress: bool,
                stop_after: int | None, tensorboard: bool, executor: ExecutorSpec) -> Path:
    """The run, once the folder is locked and ``state`` (the checkpoint to continue from) is read."""
    if not resume:
        write_run_config(out, cfg.to_dict())
        state = None
    if progress:
        print(f"run folder: {out}", file=sys.stderr)
    if state is not None:
        _restore_damaged_tables(out, cfg, state, finished=int(state["repeat"]) >= cfg.repeats)
    if state is not None and int(state["repeat"]) >= cfg.repeats:
        print(f"assistrl: {out} is already finished ({cfg.repeats} repeat(s) x {cfg.iterations} iterations); "
              "nothing to do", file=sys.stderr)
        return out
    log = RunLog(out, cfg.algo, cfg.population, state, tensorboard, env=cfg.env, env_kwargs=cfg.env_kwargs,
                 selection=cfg.selects_on_evidence, pooled=cfg.evidence_window > 1, config=cfg.to_dict())
    driver = _Driver(cfg, out, log, executor, resume, stop_after, _progress(cfg, progress, already=log.iterations_done))
    try:
        for repeat in range(int(state["repeat"]) if state else 0, cfg.repeats):
            if not driver.run_repeat(repeat, state):
                return out
            state = None
    finally:
        if driver.bar is not None:
            driver.bar.close()
    log.write_tables()
    return out


def _restore_damaged_tables(out: Path, cfg: ExperimentConfig, state: dict, finished: bool = False) -> None:
    """Rewrite ``results.csv``, ``lineage.csv`` and ``metrics.csv`` from the checkpoint (which holds every
    row so far) when one of them is damaged, saying so in one line; intact tables are left as they are."""
    damage = check_tables(out)
    if damage is None:
        if not finished:  # a finished run is left as it is: nothing rewrites its tables
            _say_edited_rows(out, state)
        return
    print(f"assistrl: {damage}; {CHECKPOINT_FILE} holds every row so far: the tables are rewritten from it",
          file=sys.stderr)
    log = RunLog(out, cfg.algo, cfg.population, state, tensorboard=False, env=cfg.env, env_kwargs=cfg.env_kwargs,
                 selection=cfg.selects_on_evidence, pooled=cfg.evidence_window > 1)
    if "metrics" in state:
        log.write_tables()
    else:  # a checkpoint without metrics rows: metrics.csv is not rewritten
        write_tables(out, log.rows, log.lineage, results_cols=log.results_cols)


#: the tables a checkpoint holds every row of: ``(file, the checkpoint's key)``
_CHECKPOINTED_TABLES = ((RESULTS_FILE, "rows"), (LINEAGE_FILE, "lineage"), (METRICS_FILE, "metrics"),
                        (EPISODES_FILE, "episodes"), (SELECTION_FILE, "selection"))


def _say_edited_rows(out: Path, state: dict) -> None:
    """Say, one line per table, which rows of an intact table differ from the checkpoint's (edited by hand,
    or written by another run) and how many rows beyond the checkpoint's it holds: the next checkpoint
    rewrites every table from ``checkpoint.pt``, so those edits and rows are replaced or dropped."""
    from ..run.tables import rows_to_csv

    for name, key in _CHECKPOINTED_TABLES:
        path = out / name
        if not path.is_file() or key not in state:
            continue
        rows = [{**r, "failed": r.get("failed", 0)} for r in state[key]] if key == "rows" else list(state[key])
        lines = path.read_text().splitlines()
        if not lines:
            continue
        columns = [c.strip() for c in lines[0].split(",")]  # compared on the file's own columns (an older table
        want = rows_to_csv(rows, columns).splitlines()[1:]  # may lack the last ones)
        have = lines[1:]
        changed = [i for i, line in enumerate(have[:len(want)]) if line != want[i]]
        extra = len(have) - len(want)
        said = []
        if changed:
            names = [f"line {i + 2}: " + " ".join(f"{k} {rows[i][k]}" for k in ("repeat", "iteration", "member",
                                                                            "episode") if k in rows[i])
                     for i in changed[:3]]
            more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
            said.append(f"{len(changed)} row(s) differ from {CHECKPOINT_FILE} ({'; '.join(names)}{more}); they are "
                        "rewritten from the checkpoint")
        if extra > 0:
            said.append(f"{extra} row(s) after line {len(want) + 1} are not in {CHECKPOINT_FILE} and are dropped")
        if said:
            print(f"assistrl: {path}: {'; '.join(said)}", file=sys.stderr)


def _check_same_spec(cfg: ExperimentConfig, state: dict, cfg_path: Path) -> None:
    """Refuse a ``config.json`` that differs from the spec the checkpoint was trained under (a checkpoint
    written before checkpoints held their spec is not checked), naming the first setting that differs."""
    then = state.get("config")
    if not isinstance(then, dict):
        return
    then = resolve_recorded(then)  # an option it left to the environment (None) is the value it trained with
    now = cfg.to_dict()

    def first_difference(a: Any, b: Any, where: str) -> tuple[str, Any, Any] | None:
        # the settings both tables hold: a setting added to the spec since the checkpoint was written is at
        # its default in config.json as read now, and was not one of the checkpoint's
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) & set(b), key=str):
                d = first_difference(a.get(k), b.get(k), f"{where}.{k}" if where else str(k))
                if d is not None:
                    return d
            return None
        return None if a == b else (where, a, b)

    diff = first_difference(now, then, "")
    if diff is not None:
        where, a, b = diff
        raise ValueError(f"cannot resume: {cfg_path} says {where} = {a!r}, but {CHECKPOINT_FILE} was trained with "
                         f"{where} = {b!r}; restore config.json (a run keeps one spec), or start a new run")


class _Driver:
    """The driver loop: for each repeat an executor, a curriculum and the run log; for each iteration
    alphas, training, evaluation, PBT's exploits and a checkpoint."""

    def __init__(self, cfg: ExperimentConfig, out: Path, log: RunLog, executor: ExecutorSpec, resume: bool,
                 stop_after: int | None, bar):
        self.cfg, self.out, self.log, self.executor, self.resume = cfg, out, log, executor, resume
        self.stop_after, self.bar = stop_after, bar
        self.done = 0  # iterations trained in this call
        # backend.json gets this part once the checkpoint has loaded: a refused resume changes no file
        self.unrecorded: int | None = log.iterations_done

    def run_repeat(self, repeat: int, state: dict | None) -> bool:
        """Train repeat ``repeat`` to its last iteration, from ``state`` if it holds this repeat;
        False if ``stop_after`` ends the call first."""
        cfg = self.cfg
        pop = make_executor(cfg, population_seed(cfg.seed, repeat), self.executor)
        try:
            plan = cfg.make_curriculum(repeat)
            wall0 = self._start(pop, plan, state, repeat)
            if self.unrecorded is not None:
                _record_backend(self.out, self.executor, self.resume, self.unrecorded, str(pop.device))
                self.unrecorded = None
            self.log.open_repeat(repeat, pop.iteration)
            while pop.iteration < cfg.iterations:
                if self.stop_after is not None and self.done >= self.stop_after:
                    return False
                self._iteration(repeat, pop, plan, wall0)
            self.log.finish_repeat(repeat, pop.state_dict(), cfg.to_dict())
            return True
        finally:
            pop.close()
            self.log.close_repeat()

    def _start(self, pop: Executor, plan: Curriculum, state: dict | None, repeat: int) -> float:
        """Restore ``pop`` and ``plan`` from ``state`` if it holds this repeat, else start them afresh;
        the ``perf_counter`` the repeat's wall time counts from."""
        if state is None or int(state["repeat"]) != repeat or state.get("population") is None:
            plan.start(self.cfg.population)
            return time.perf_counter()
        cfg = self.cfg
        load_executor_state(pop, state["population"],
                            f"{self.out / CHECKPOINT_FILE} does not fit {self.out / CONFIG_FILE} (population "
                            f"{cfg.population}, {cfg.algo} on {cfg.env})",
                            "; was one of the two files replaced? Restore the pair, or start a new run")
        plan.load_state_dict(state)
        last = [r for r in self.log.rows if int(r["repeat"]) == repeat and int(r["iteration"]) == pop.iteration - 1]
        if last and all(r.get("failed") for r in last):
            raise RunFailed(_all_failed(repeat, pop.iteration - 1))
        return time.perf_counter() - float(state["wall_time_s"])

    def _iteration(self, repeat: int, pop: Executor, plan: Curriculum, wall0: float) -> None:
        i = pop.iteration
        alphas = plan.alphas(i)
        pop.set_alphas(alphas)
        stats = pop.train_iteration()
        hold_point(repeat, i)  # a no-op unless ASSISTRL_HOLD asks for one (run/holdpoint.py)
        ev = pop.evaluate(seed_key=i)
        wall = time.perf_counter() - wall0
        failed = failed_members(stats, ev)
        exploits = plan.decide(i, ev, failed)
        self.log.record(repeat, i, alphas, stats, ev, wall, {e.member: e.parent for e in exploits if e.copied}, failed)
        plan.observe(i, alphas, stats, ev)
        for e in exploits:
            if e.copied:
                pop.copy_member(e.parent, e.member)
            plan.adopt(e)
            self.log.exploit(repeat, i, e)
        self.log.checkpoint(repeat, pop.state_dict(), plan.state_dict(), wall)
        self.done += 1
        _tick(self.bar, self.cfg, repeat, i, ev.mean_return, alphas, failed)
        if failed.all():
            raise RunFailed(_all_failed(repeat, i, getattr(stats, "failed_why", None)))


class RunFailed(ValueError):
    """Every member of the run has failed: nothing is left to train (the message is one line)."""


def failed_members(stats: Any, ev: Any) -> np.ndarray:
    """Which members failed in an iteration, ``(P,)`` bools: those the trainer marks (non-finite loss,
    weights, optimiser state or training returns: ``IterationStats.failed``) and those whose evaluation
    return is not finite. Read only: it changes no member's numbers."""
    failed = np.zeros(len(ev.mean_return), dtype=bool) if getattr(stats, "failed", None) is None \
        else np.asarray(stats.failed, dtype=bool).copy()
    return failed | ~np.isfinite(np.asarray(ev.mean_return, dtype=float))


def _all_failed(repeat: int, i: int, why: Any = None) -> str:
    first = next((f"member {m}: {w}; " for m, w in enumerate(why or []) if w), "")
    return (f"every member has failed by iteration {i} of repeat {repeat} ({first}their loss, weights or returns "
            "are not finite; results.csv marks each in its failed column): the run stops here. A learning rate or "
            "an assist too large makes the numbers diverge; an algorithm of your own must keep every float tensor "
            "of _member_tensors finite (a sentinel such as -inf marks the member failed)")


def _check_device(device: str, executor: ExecutorSpec, cfg: ExperimentConfig) -> None:
    """Refuse, in one line, a device name that is not one, a GPU this machine does not have, or an
    algorithm's ``precision`` that this machine's device would emulate (a Ray cluster's GPUs and CPUs are
    asked by its actors, on the cluster, as every population asks when it is built)."""
    from ..trainer.device import check_device_name, check_precision, resolve_device

    if executor.backend == "ray":
        check_device_name(device)
        return
    dev = resolve_device(device)
    precision = getattr(cfg.algo_config(), "precision", None)
    if precision is not None:
        check_precision(precision, dev, field=f"{cfg.algo}.precision")


def _record_backend(out: Path, executor: ExecutorSpec, resume: bool, done: int, device: str) -> None:
    """``backend.json``: the executor and the device (resolved: ``auto`` is recorded as what it became)
    of each part of the run, ``{"backend": <latest>, "device": <latest>, "parts": [...]}``."""
    previous = read_backend(out) if resume else None
    parts = list(previous.get("parts", [])) if previous else []
    if previous and not parts:  # a folder from before parts were recorded
        parts = [{k: v for k, v in previous.items() if k != "parts"} | {"iterations_done": 0}]
    new = executor.to_dict() | {"device": device}
    if previous and previous.get("backend", "local") != executor.backend:
        print(f"assistrl: {out} was run with the {previous.get('backend', 'local')} backend so far and continues on "
              f"{executor.backend}; the results do not depend on the backend", file=sys.stderr)
    parts.append(new | {"iterations_done": done})
    write_backend(out, {**new, "parts": parts})


def _progress(cfg: ExperimentConfig, enabled: bool, already: int):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=cfg.repeats * cfg.iterations, initial=already, desc=f"{cfg.name} {cfg.env}", unit="it",
                dynamic_ncols=True)


def _tick(bar, cfg: ExperimentConfig, repeat: int, i: int, scores: np.ndarray, alphas, failed: np.ndarray) -> None:
    if bar is None:
        return
    finite = scores[np.isfinite(scores) & ~failed]
    a = np.asarray(alphas, dtype=float)
    bar.set_postfix_str(
        f"rep {repeat} it {i} best {finite.max() if finite.size else float('nan'):.1f} "
        f"median {np.median(finite) if finite.size else float('nan'):.1f} "
        f"alpha med {np.median(a):.2g} [{a.min():.2g}, {a.max():.2g}]"
        + (f" failed {int(failed.sum())} of {failed.size}" if failed.any() else "")
    )
    bar.update(1)
