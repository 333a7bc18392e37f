"""An experiment: a spec, the run loop over the population, and the run folder it leaves.

``ExperimentConfig`` is the whole spec (a TOML file, CLI flags, or Python); :func:`run` executes it and
writes a *run folder* (``config.json``, ``results.csv``, ``lineage.csv``, ``metrics.csv``, ``tb/``,
``checkpoint.pt``, ``final_repeat{r}.pt``): :mod:`assistrl.runfolder` owns that folder, and its docstring
says what each file holds. This module keeps :data:`COLUMNS` as another name of
:data:`~assistrl.runfolder.RESULTS_COLUMNS`.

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
from pathlib import Path

import numpy as np

from .executors import ExecutorSpec, make_executor
from .executors.local import auto_workers
from .runfolder import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    LOCK_FILE,
    RESULTS_COLUMNS,
    RESULTS_FILE,
    TB_DIR,
    final_file,
    load_checkpoint,
    lock_run_folder,
    metric_columns,
    population_seed,
    read_backend,
    read_results_rows,
    read_run_config,
    run_files_in,
    save_checkpoint,
    write_backend,
    write_run_config,
    write_tables,
)
from .spec import ALGOS, SCHEDULES, ExperimentConfig, PBTSection, load_config, merge_overrides, read_config_file

__all__ = ["COLUMNS", "ExperimentConfig", "PBTSection", "check_env", "load_config", "merge_overrides",
           "open_run_folder", "read_config_file", "run", "ALGOS", "SCHEDULES"]

#: the columns of ``results.csv``: another name of :data:`assistrl.runfolder.RESULTS_COLUMNS`, which is
#: the definition
COLUMNS = RESULTS_COLUMNS


# ---------------------------------------------------------------------------------------------------
# the run loop


def _metric_rows(repeat: int, i: int, stats, population: int, columns: list[str]) -> list[dict]:
    values = {"episodes": stats.episodes, "episode_length": stats.episode_length, **(stats.metrics or {})}
    rows = []
    for m in range(population):
        row: dict = {"repeat": repeat, "iteration": i, "member": m}
        for c in columns[3:]:
            v = values.get(c)
            row[c] = None if v is None else (int(v[m]) if c == "episodes" else float(v[m]))
        rows.append(row)
    return rows


def open_run_folder(cfg: ExperimentConfig | None, out: Path, resume: bool,
                    caller: str = "run()", restart: bool = False) -> tuple[ExperimentConfig, dict | None]:
    """The spec and the checkpoint to start from: the folder's own when resuming, else ``cfg`` validated
    (refusing a folder that already holds a run). Shared by every backend."""
    ckpt_path = out / CHECKPOINT_FILE
    if resume:
        cfg_path = out / CONFIG_FILE
        if not cfg_path.is_file():
            raise FileNotFoundError(f"cannot resume: {str(cfg_path)!r} does not exist")
        cfg = ExperimentConfig.from_dict(read_run_config(cfg_path, resuming=True), source=str(cfg_path),
                                         recorded=True)
        if ckpt_path.is_file():
            return cfg, load_checkpoint(ckpt_path)
        done = len(read_results_rows(out)) if (out / RESULTS_FILE).is_file() else 0
        if done and not restart:
            raise FileNotFoundError(
                f"cannot resume {str(out)!r}: checkpoint.pt is missing but results.csv holds {done} row(s), so the run "
                "cannot continue where it stopped; pass --restart to start it over from iteration 0 (rewriting its "
                "tables), or move the folder away")
        print(f"assistrl: {out} has no checkpoint yet; starting it from iteration 0", file=sys.stderr)
        return cfg, None
    if cfg is None:
        raise ValueError(f"{caller} needs a config unless resume=True")
    cfg.validate()
    held = run_files_in(out)
    if held:
        raise FileExistsError(f"{str(out)!r} already holds a run ({', '.join(held)}); resume it with --resume "
                              f"or choose another --out")
    check_env(cfg)
    return cfg, None


def check_env(cfg: ExperimentConfig) -> None:
    """Build one environment of ``cfg`` so that bad ``env_kwargs`` or an algorithm that cannot act in
    the environment are refused before a run folder exists, with the value named."""
    import gymnasium as gym

    from .assist import make

    try:
        env = make(cfg.env, **cfg.env_kwargs)
    except TypeError as exc:
        raise ValueError(f"env_kwargs = {cfg.env_kwargs!r} is not accepted by {cfg.env}: {exc}") from None
    try:
        if cfg.algo != "ppo" and not isinstance(env.action_space, gym.spaces.Box):
            raise ValueError(f"algo = {cfg.algo!r} needs continuous actions; {cfg.env} has {env.action_space} "
                             f"(use algo = 'ppo', or env_kwargs = {{continuous = true}} for LunarLander)")
        if cfg.algo != "ppo" and getattr(cfg, cfg.algo).get("her") and not isinstance(env.observation_space,
                                                                                       gym.spaces.Dict):
            raise ValueError(f"{cfg.algo}.her = true needs a goal-based environment (Dict observations with "
                             f"achieved_goal and desired_goal); {cfg.env} is not one")
        from .trainer.vec_env import obs_dim_of

        act = env.action_space
        act_dim = int(np.prod(act.shape)) if isinstance(act, gym.spaces.Box) else 1
        goal_dim = int(np.prod(env.observation_space["desired_goal"].shape)) \
            if isinstance(env.observation_space, gym.spaces.Dict) else 0
        check_memory(cfg, obs_dim_of(env.observation_space), act_dim, goal_dim)
    finally:
        env.close()


#: resident memory of one environment instance, measured here (MB; FetchReach holds a MuJoCo model and
#: data per instance); environments without an entry are counted at 10 MB
ENV_MEMORY_MB = {"LunarLander-v3": 0.1, "FetchReach-v4": 9.0, "FetchPush-v4": 9.0}
#: memory of one environment worker process beyond what it shares with its parent (forked, copy on write)
WORKER_MEMORY_MB = 150.0


def estimate_memory(cfg: ExperimentConfig, obs_dim: int, act_dim: int, goal_dim: int = 0) -> dict[str, float]:
    """Bytes the run of ``cfg`` will hold at its largest, by part: ``rollouts`` (PPO's rollout storage and
    its update copies), ``replay`` (DDPG/TD3 replay buffers as far as the run fills them), ``networks``
    (weights, gradients, Adam moments), ``environments`` (training and evaluation instances, and the
    worker processes). An estimate from the spec alone, by which a spec that cannot fit is refused."""
    acfg = cfg.algo_config()
    P, S = cfg.population, cfg.steps_per_iteration
    N, E = acfg.num_envs, cfg.eval_episodes
    hidden = list(acfg.hidden_sizes)
    sizes = [obs_dim, *hidden]
    params = sum(a * b + b for a, b in zip(sizes, sizes[1:])) + hidden[-1] * (act_dim + 1) + act_dim + 1
    nets = 2 if cfg.algo == "ppo" else (4 if cfg.algo == "ddpg" else 6)  # actor/critic (+ targets, twin critics)
    out = {"networks": float(P * params * nets * 4 * 4)}  # weights, gradients, two Adam moments
    if cfg.algo == "ppo":
        # the rollout (obs, action, logp, value, reward, done, advantage, return), its flattened copy for
        # the update and one epoch's permuted copy
        out["rollouts"] = float(3 * P * S * (obs_dim + act_dim + 6) * 4)
        out["replay"] = 0.0
    else:
        her = bool(getattr(cfg, cfg.algo).get("her"))
        per_transition = 4 * (2 * obs_dim + act_dim + 2 + (goal_dim if her else 0)) + (16 if her else 0)
        filled = min(int(acfg.buffer_size), cfg.iterations * S)
        out["rollouts"] = 0.0
        out["replay"] = float(P * filled * per_transition)
    workers = auto_workers(cfg, N)
    env_mb = ENV_MEMORY_MB.get(cfg.env, 10.0)
    out["environments"] = (P * (N + E) * env_mb + 2 * workers * WORKER_MEMORY_MB) * 2**20
    return out


def check_memory(cfg: ExperimentConfig, obs_dim: int, act_dim: int, goal_dim: int = 0) -> None:
    """Refuse, with the numbers, a spec whose estimated memory (:func:`estimate_memory`) exceeds what the
    machine has available, before anything is allocated."""
    from .trainer.offpolicy import available_memory_bytes

    avail = available_memory_bytes()
    if avail is None:
        return
    parts = estimate_memory(cfg, obs_dim, act_dim, goal_dim)
    need = sum(parts.values())
    if need <= 0.9 * avail:
        return
    gib = 2**30
    detail = ", ".join(f"{k} {v / gib:.1f}" for k, v in parts.items() if v >= 0.05 * gib)
    knobs = "population, steps_per_iteration" + ("" if cfg.algo == "ppo" else f" or {cfg.algo}.buffer_size") \
        + " or eval_episodes"
    raise ValueError(f"this spec needs about {need / gib:.1f} GiB of memory ({detail} GiB; population "
                     f"{cfg.population}, steps_per_iteration {cfg.steps_per_iteration}), but {avail / gib:.1f} GiB "
                     f"are available; lower {knobs}")


def run(cfg: ExperimentConfig, out_dir: str | os.PathLike, resume: bool = False, progress: bool = True,
        stop_after: int | None = None, tensorboard: bool = True, restart: bool = False,
        executor: ExecutorSpec | None = None) -> Path:
    """Run ``cfg`` and write its run folder ``out_dir``; returns the folder.

    :param resume: continue the run in ``out_dir`` from its ``checkpoint.pt`` (its ``config.json``
        is used; ``cfg`` may be None)
    :param progress: show a progress bar on stderr
    :param stop_after: stop after this many iterations in this call (for tests and time-boxed runs);
        the run can be resumed later
    :param tensorboard: also write TensorBoard event files under ``out_dir/tb`` (``assistrl.tblog``)
    :param restart: with ``resume``, start over from iteration 0 a run whose ``checkpoint.pt`` is gone
        (without it, such a resume is refused)
    :param executor: where the members train (:class:`~assistrl.executors.ExecutorSpec`; default local).
        The results do not depend on it, so a run may be resumed on another executor than it started on
        (``backend.json`` records each part).

    One process at a time writes a run folder: ``run`` holds the folder's lock (:func:`lock_run_folder`)
    from before it looks at the folder until it returns, and a second ``run`` on it is refused at once.
    """
    out = Path(out_dir)
    ckpt_path = out / CHECKPOINT_FILE
    executor = executor or ExecutorSpec()
    if not resume:
        if cfg is None:
            raise ValueError("run() needs a config unless resume=True")
        cfg.validate()
        executor.validate(cfg.population)
        check_env(cfg)
    if executor.backend == "ray":  # Ray installed, and the cluster there, before any file is touched
        from .executors.ray import check_address, check_resources, require_ray

        require_ray()
        check_address(executor.address)
        check_resources(executor.actors, executor.cpus_per_actor, executor.address)
    existed, lock_existed = out.exists(), (out / LOCK_FILE).exists()
    lock = lock_run_folder(out)
    started = False
    try:
        cfg, state = open_run_folder(cfg, out, resume, caller="run()", restart=restart)
        executor.validate(cfg.population)
        started = True
        return _run_locked(cfg, state, out, ckpt_path, resume, progress, stop_after, tensorboard, executor)
    except BaseException as exc:
        fresh_failure = (started and not resume and not ckpt_path.exists() and not isinstance(exc, KeyboardInterrupt))
        if not existed and (not started or fresh_failure):
            # a refused spec, or a new run that failed before its first checkpoint: no folder is left behind
            shutil.rmtree(out, ignore_errors=True)
        elif not started and not lock_existed:
            (out / LOCK_FILE).unlink(missing_ok=True)  # a refused command leaves the folder as it was
        raise
    finally:
        lock.close()


# C901: the driver loop (repeats, iterations, schedule or PBT decisions, checkpoint, rows) in one place
def _run_locked(cfg: ExperimentConfig, state: dict | None, out: Path, ckpt_path: Path,  # noqa: C901
                resume: bool, progress: bool, stop_after: int | None, tensorboard: bool,
                executor: ExecutorSpec) -> Path:
    if not resume:
        write_run_config(out, cfg.to_dict())
        state = None
    # backend.json gets this part once the checkpoint has loaded: a refused resume changes no file
    unrecorded = len(state["rows"]) // cfg.population if state else 0
    if progress:
        print(f"run folder: {out}", file=sys.stderr)
    if state is not None and int(state["repeat"]) >= cfg.repeats:
        print(f"assistrl: {out} is already finished ({cfg.repeats} repeat(s) x {cfg.iterations} iterations); "
              "nothing to do", file=sys.stderr)
        return out

    rows: list[dict] = list(state["rows"]) if state else []
    lineage: list[dict] = list(state["lineage"]) if state else []
    # a checkpoint written before metrics.csv existed has none: the table then starts at the resume
    metrics: list[dict] = list(state.get("metrics", [])) if state else []
    mcols = metric_columns(cfg.algo)
    start_repeat = int(state["repeat"]) if state else 0
    done_iters = 0
    bar = _progress(cfg, progress, already=len(rows) // cfg.population)
    try:
        for repeat in range(start_repeat, cfg.repeats):
            seed = population_seed(cfg.seed, repeat)
            pop = make_executor(cfg, seed, executor)
            pbt = cfg.make_pbt(repeat)
            schedule = cfg.make_schedule()  # per repeat: an adaptive schedule starts each repeat afresh
            learns = hasattr(schedule, "observe")
            if state is not None and int(state["repeat"]) == repeat and state.get("population") is not None:
                try:
                    pop.load_state_dict(state["population"])
                except (KeyError, RuntimeError, IndexError, TypeError) as exc:
                    raise ValueError(f"{ckpt_path} does not fit {out / CONFIG_FILE} (population {cfg.population}, "
                                     f"{cfg.algo} on {cfg.env}): {str(exc).splitlines()[0]}; was one of the two files "
                                     "replaced? Restore the pair, or start a new run") from None
                hparams = [dict(h) for h in state["hparams"]]
                if pbt is not None:
                    pbt.load_state_dict(state["pbt"])
                if learns and state.get("schedule") is not None:
                    schedule.load_state_dict(state["schedule"])
                wall0 = time.perf_counter() - float(state["wall_time_s"])
            else:
                hparams = pbt.initial(cfg.population) if pbt is not None else [{} for _ in range(cfg.population)]
                wall0 = time.perf_counter()
            if unrecorded is not None:
                _record_backend(out, executor, resume, unrecorded)
                unrecorded = None
            state = None
            tb = None
            try:
                if tensorboard:
                    from .tblog import TensorBoardLog

                    tb = TensorBoardLog(out / TB_DIR, repeat, cfg.population, start_iteration=pop.iteration)
                while pop.iteration < cfg.iterations:
                    if stop_after is not None and done_iters >= stop_after:
                        return out
                    i = pop.iteration
                    if pbt is None:
                        alphas = [schedule(i, m) for m in range(cfg.population)]
                        hparams = [{"alpha": a} for a in alphas]
                    else:
                        alphas = [h["alpha"] for h in hparams]
                    pop.set_alphas(alphas)
                    stats = pop.train_iteration()
                    ev = pop.evaluate(seed_key=i)
                    wall = time.perf_counter() - wall0
                    exploits = []
                    # no exploit after the last iteration: the final checkpoint then holds, for every
                    # member, the weights whose evaluation the last row records (what render shows)
                    if pbt is not None and pbt.ready(i) and i < cfg.iterations - 1:
                        exploits = pbt.step(list(ev.mean_return), hparams)
                    parent_of = {e.member: e.parent for e in exploits}
                    first_row = len(rows)
                    for m in range(cfg.population):
                        rows.append({
                            "repeat": repeat, "iteration": i, "member": m, "alpha": float(alphas[m]),
                            "train_return": float(stats.train_return[m]),
                            "train_success": float(stats.train_success[m]),
                            "eval_return": float(ev.mean_return[m]), "eval_success": float(ev.success[m]),
                            "env_steps": int(stats.env_steps[m]), "wall_time_s": round(wall, 3),
                            "cloned_from": parent_of.get(m),
                        })
                    if learns:  # the adaptive schedule learns from each member's own results only
                        for m in range(cfg.population):
                            schedule.observe(i, m, alpha=float(alphas[m]), eval_return=float(ev.mean_return[m]),
                                             train_return=float(stats.train_return[m]),
                                             eval_success=float(ev.success[m]))
                    new_metrics = _metric_rows(repeat, i, stats, cfg.population, mcols)
                    metrics.extend(new_metrics)
                    if tb is not None:
                        tb.log(i, rows[first_row:], new_metrics)
                    for e in exploits:
                        pop.copy_member(e.parent, e.member)
                        hparams[e.member] = dict(e.new)
                        lineage.append({"repeat": repeat, "iteration": i, "member": e.member, "parent": e.parent,
                                        "alpha_before": float(e.old.get("alpha", 0.0)),
                                        "alpha_after": float(e.new.get("alpha", 0.0))})
                        if tb is not None:
                            tb.exploit(i, e.member, e.parent, lineage[-1]["alpha_before"], lineage[-1]["alpha_after"])
                    save_checkpoint(ckpt_path, {
                        "repeat": repeat, "rows": rows, "lineage": lineage, "metrics": metrics,
                        "population": pop.state_dict(),
                        "hparams": hparams, "pbt": pbt.state_dict() if pbt is not None else None,
                        "schedule": schedule.state_dict() if learns else None,
                        "wall_time_s": wall,
                    })
                    write_tables(out, rows, lineage, metrics, mcols)
                    if tb is not None:
                        tb.flush()
                    done_iters += 1
                    _tick(bar, cfg, repeat, i, ev.mean_return, alphas)
                save_checkpoint(out / final_file(repeat), {"population": pop.state_dict(), "config": cfg.to_dict()})
                save_checkpoint(ckpt_path, {"repeat": repeat + 1, "rows": rows, "lineage": lineage,
                                            "metrics": metrics, "population": None, "hparams": None, "pbt": None,
                                            "wall_time_s": 0.0})
            finally:
                pop.close()
                if tb is not None:
                    tb.close()
    finally:
        if bar is not None:
            bar.close()
    write_tables(out, rows, lineage, metrics, mcols)
    return out


def _record_backend(out: Path, executor: ExecutorSpec, resume: bool, done: int) -> None:
    """``backend.json``: the executor of each part of the run, ``{"backend": <latest>, "parts": [...]}``."""
    previous = read_backend(out) if resume else None
    parts = list(previous.get("parts", [])) if previous else []
    if previous and not parts:  # a folder from before parts were recorded
        parts = [{k: v for k, v in previous.items() if k != "parts"} | {"iterations_done": 0}]
    new = executor.to_dict()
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


def _tick(bar, cfg: ExperimentConfig, repeat: int, i: int, scores: np.ndarray, alphas) -> None:
    if bar is None:
        return
    finite = scores[np.isfinite(scores)]
    a = np.asarray(alphas, dtype=float)
    bar.set_postfix_str(
        f"rep {repeat} it {i} best {finite.max() if finite.size else float('nan'):.1f} "
        f"median {np.median(finite) if finite.size else float('nan'):.1f} "
        f"alpha med {np.median(a):.2g} [{a.min():.2g}, {a.max():.2g}]"
        + (f" failed {scores.size - finite.size}" if finite.size < scores.size else "")
    )
    bar.update(1)
