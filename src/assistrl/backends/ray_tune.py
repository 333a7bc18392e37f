"""The Ray backend: the experiments of ``assistrl train``, one Ray Tune trial per member.

:func:`run_ray` runs an :class:`~assistrl.experiment.ExperimentConfig` on Ray Tune, on this machine or
on a Ray cluster, and writes the same run folder as the local backend (:func:`assistrl.experiment.run`),
so ``assistrl plot``, ``report``, ``render`` and ``train --resume`` work on it unchanged.

**Trials.** Each member is a Ray Tune *function trainable* (:func:`member_trainable`) around a
one-member population. Its member index is the numeric suffix of its trial id (``a1b2c_00003`` is
member 3), never a config key: PBT's exploit copies the whole config of the parent, which would
corrupt a member index kept there. Its seed derives from the run seed, the repeat and the member, so
members differ; every member is evaluated (``alpha = 0``) on the starting states the local backend
uses, so members are compared on the same episodes. Each iteration reports ``score`` (the evaluation
return, NaN as ``-inf``: Ray's PBT leaves NaN scores out of its ranking, the local backend ranks them
last), the columns of ``results.csv``, and a weight fingerprint (the float sum of the actor's
parameters) at the start and at the end of the iteration. The member's state goes into a Tune
checkpoint with every report (``tune.report(..., checkpoint=...)``; ``torch.save`` of the population's
state dict, 136 kB for LunarLander PPO). The members' random streams differ from the local
backend's (there, one generator serves the whole population), so the two backends run the same
experiment, not bit-identical numbers.

**Exploit and explore.** ``pbt`` and ``pbt-no-assist`` are scheduled by Ray Tune's
``PopulationBasedTraining`` with the local backend's settings: ``time_attr="training_iteration"``,
``perturbation_interval``, ``quantile_fraction``, ``resample_probability`` and ``perturbation_factors``
from ``[pbt]``; initial alphas log-uniform on ``[init_low, high]``; mutations log-uniform on
``[low, high]``, and perturbed alphas clipped to ``[low, high]`` as the local backend does (Ray does not
clip; a ``custom_explore_fn`` does it). ``pbt-no-assist`` holds alpha at 0 (``hyperparam_mutations
{"alpha": [0.0]}``). ``scheduler="pb2"`` uses ``PB2`` with bounds ``{"alpha": [low, high]}`` instead.
Synchronous PBT is the default (``synch=False``: Ray's asynchronous PBT). On an exploit Tune restarts
the trial from the parent's checkpoint with the explored config; the trainable restores the state and
then sets alpha from the trial's *current* config, because ``Population.load_state_dict`` also
restores the parent's alpha and would otherwise silently undo the perturbation. A clone keeps its own
random streams (environment seeds and sampling), as in the local backend.

The fixed schedules (``none``, ``constant``, ``step``, ``linear``, ``exponential``, ``replay``) run as
independent trials under Tune's FIFO scheduler, each trial's alpha from ``cfg.make_schedule()``,
evaluated on the driver (so ``replay`` reads its source folder once, where it lives).

**One report more than there are iterations.** The local backend exploits after the last iteration
too, so the final population (``final_repeat{r}.pt``) holds the clones' copied weights. Ray's PBT never
sees the result that meets a trial's stop condition, so every trial reports once more after its last
iteration (``final``, no training) and stops at ``training_iteration = iterations + 1``: the exploit
after the last iteration happens, and the final checkpoint of every trial holds its final state.

**The run folder.** ``results.csv`` (exactly :data:`~assistrl.experiment.COLUMNS`), ``lineage.csv``,
``config.json`` (the resolved config, loadable by ``ExperimentConfig.from_dict``), ``backend.json``
(backend, scheduler, Ray version, resources per trial), ``final_repeat{r}.pt`` (the trials' final
states merged into one population state, loadable like the local backend's), ``checkpoint.pt``
(after each finished repeat, in the local backend's format), and ``ray/repeat{r}/``: Ray Tune's own
experiment folder (its ``storage_path``), which holds Tune's ``pbt_global.txt``, each trial's final
checkpoint (older ones are deleted as the run goes, see :meth:`_Collector._prune`) and
``received_results.jsonl`` (every result as the driver received it, fingerprints included); it can be
deleted. Rows come from the results the driver receives (a Tune callback), so they work on a cluster
too; Tune's per-trial ``result.json``/TensorBoard files are off (``TUNE_DISABLE_AUTO_CALLBACK_LOGGERS``).
On a cluster the run folder must be on storage every node sees (NFS), as Tune requires of its
``storage_path``: trials write their checkpoints there and clones read their parents' from there.

``cloned_from`` and ``lineage.csv`` come from Tune's ``pbt_global.txt``: one JSON line per exploit,
``[target tag, clone tag, target iteration, clone iteration, clone config, new config]``, where a tag
starts with the trial's index (``"3_alpha=0.01"``). Which member cloned which, and the explored
config, are read from it. The *iteration* of an exploit is not: Tune reads the logged iterations from
``trial.last_result``, which it updates only after the scheduler has run, so they lag by one for the
trial whose result triggered the step. Each restored trial therefore reports which member's
checkpoint, of which iteration, it started from, and the two records are matched in order (and must
agree on the parent). The row of iteration ``i`` of member ``m`` holds in ``cloned_from`` the member
whose weights ``m`` took in the exploit right after iteration ``i``, as in the local backend. In
asynchronous mode a parent's checkpoint can be of another iteration ``j`` than the clone's last one
``i``: if ``j < i`` the clone's rows after ``j`` are dropped (that training was discarded) and the
exploit is recorded at ``j``; if ``j > i`` the exploit is recorded at ``i`` and rows ``i+1 .. j`` are the
parent's (the history of the weights the clone continues from). In synchronous mode ``j == i``.

**Resume.** Repeats run one after the other, one Tune experiment each; ``checkpoint.pt`` is written
after every finished repeat. ``assistrl train --resume RUN_DIR`` on a Ray run folder keeps the finished
repeats and runs an interrupted repeat again from its start.

**Resources and restarts.** Every pause of a Tune trial is a restart (its actor is stopped, or
handed to another trial with ``reuse_actors=True``, and the trial is restored from its checkpoint
later, often in a new worker process), and Tune's synchronous PBT pauses every trial at every
perturbation, whatever the resources. :class:`_FewerPauses` keeps Tune's decisions and removes the
pauses nothing needs: when all trials fit on the cluster at once, trials wait at a perturbation with
their actors and only clones restart; when they take turns, paused trials start side by side instead
of one after another. Each trial reserves one CPU by default (``cpus_per_trial``), runs its
environments in-process (``num_workers=0``) on one torch thread, and a worker process keeps its
population for the next trial it runs (building one costs more than loading a checkpoint into it).
``benchmarks/backends.py`` measures the options.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import re
import shutil
import tempfile
import time
import warnings
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..experiment import (
    ExperimentConfig,
    _load_checkpoint,
    open_run_folder,
    _make_population,
    _save_checkpoint,
    _write_tables,
    atomic_write_text,
)
from ..trainer.base import seeds_for
from ..trainer.rng import MemberRNG
from . import BACKEND_FILE, BackendUnavailable

try:  # the module must import without Ray: the CLI and the tests of the row assembly use it
    import ray
    from ray import tune
except ImportError:  # pragma: no cover - exercised where Ray is not installed
    ray = None
    tune = None

__all__ = [
    "LoggedExploit",
    "assemble_rows",
    "check_setup",
    "member_of_trial",
    "member_seed",
    "member_trainable",
    "merge_member_states",
    "parse_pbt_log",
    "run_ray",
    "weight_fingerprint",
]

SCHEDULERS = ("pbt", "pb2")
#: the metric Tune's schedulers maximise: the evaluation return without assist (NaN reported as -inf)
METRIC = "score"
#: name of the member state file inside a Tune checkpoint directory
STATE_FILE = "member.pt"
#: the results the driver received, one JSON object a line, in ``ray/repeat{r}/``
EVENTS_FILE = "received_results.jsonl"
#: checkpoints each trial keeps during a repeat (PBT restores a parent's latest; only the final one is kept after)
KEEP_CHECKPOINTS = 4
# the metrics a trial reports that the driver keeps
_ROW_KEYS = ("member", "iteration", "alpha", "train_return", "train_success", "eval_return", "eval_success",
             "env_steps", "fp_start", "fp_end", "restored_from", "restored_iteration", "final", "first_report", "pid")


def _require_ray() -> None:
    """Import Ray Tune or raise :class:`BackendUnavailable` saying how to install it."""
    try:
        import ray  # noqa: F401  (re-imported so that a test can hide Ray after this module loaded)
        import ray.tune  # noqa: F401
    except ImportError as exc:
        raise BackendUnavailable(
            f"the Ray backend needs Ray Tune: pip install 'assistrl[ray]' (importing it failed: {exc})"
        ) from None


def _require_pb2() -> None:
    """Import PB2's extra dependencies or raise :class:`BackendUnavailable` naming them."""
    missing = []
    for module, package in (("sklearn", "scikit-learn"), ("pandas", "pandas")):
        try:
            __import__(module)
        except ImportError:
            missing.append(package)
    if missing:
        raise BackendUnavailable(
            f"--scheduler pb2 needs {' and '.join(missing)}, which Ray Tune's PB2 imports but does not "
            f"install: pip install {' '.join(missing)}"
        )


# ---------------------------------------------------------------------------------------------------
# the trial


def member_of_trial(trial_id: str) -> int:
    """The member index of a Tune trial: the numeric suffix of its id (``"a1b2c_00003"`` -> 3).

    Tune numbers the trials of an experiment 0, 1, ... in the order it creates them; PBT never
    changes a trial's id, while it does overwrite the trial's config with the parent's.

    :param trial_id: a trial id as made by Tune's ``BasicVariantGenerator``
    :raises ValueError: the id has no numeric suffix
    """
    m = re.search(r"_(\d+)$", str(trial_id))
    if m is None:
        raise ValueError(f"trial id {trial_id!r} has no numeric suffix (expected e.g. 'a1b2c_00003')")
    return int(m.group(1))


def member_seed(base_seed: int, member: int) -> int:
    """The seed of member ``member``'s one-member population, derived from the repeat's seed.

    :param base_seed: ``cfg.seed + 1000 * repeat`` (the local backend's population seed)
    :param member: the member index
    """
    return seeds_for(base_seed, 0x52415921, member, n=1)[0]  # 0x52415921: "RAY!", keeps it apart from other streams


def weight_fingerprint(pop: Any) -> float:
    """A cheap fingerprint of a population's policy weights: the float sum of the actor's parameters.

    Equal weights give equal fingerprints bit for bit (a checkpoint round trip keeps every bit), so a
    clone's fingerprint at the start of its next iteration equals its parent's at the end of the
    iteration it was cloned from.

    :param pop: a population with an ``actor`` module (PPO, DDPG, TD3)
    """
    import torch

    with torch.no_grad():
        return float(sum(p.detach().double().sum() for p in pop.actor.parameters()))


@dataclass(frozen=True)
class _TrialSpec:
    """What every trial of one repeat shares (sent once through the object store)."""

    #: the experiment config with population 1 and environments in-process
    cfg: ExperimentConfig
    #: the local backend's population seed of this repeat (member seeds and evaluation seeds derive from it)
    base_seed: int
    iterations: int
    #: fixed schedules: alpha of iteration i and member m at [i][m]; None: alpha from the trial config
    alpha_table: tuple[tuple[float, ...], ...] | None

    def alpha(self, config: dict, iteration: int, member: int) -> float:
        """The alpha ``member`` trains with in ``iteration``."""
        if self.alpha_table is not None:
            return float(self.alpha_table[iteration][member])
        return float(config["alpha"])


# one population per worker process, reused by the next trial that actor runs (reuse_actors=True):
# building one (environments, networks) costs more than loading a checkpoint into it
_CACHE: dict[str, Any] = {"key": None, "pop": None}


def _population(cfg: ExperimentConfig, seed: int, fresh: bool) -> Any:
    """A one-member population for ``cfg``: a new one (``fresh``, weights from ``seed``), or the cached one."""
    key = json.dumps(cfg.to_dict(), sort_keys=True)
    if not fresh and _CACHE["key"] == key and _CACHE["pop"] is not None:
        return _CACHE["pop"]
    if _CACHE["pop"] is not None:
        _CACHE["pop"].close()
        _CACHE.update(key=None, pop=None)
    pop = _make_population(cfg, seed)
    _CACHE.update(key=key, pop=pop)
    return pop


def _evaluate(pop: Any, eval_seed: int, key: int):
    """Evaluate on the starting states the local backend uses (its population seed), not the member's."""
    own = pop.seed
    pop.seed = eval_seed
    try:
        return pop.evaluate(seed_key=key)
    finally:
        pop.seed = own


def _report(pop: Any, member: int, metrics: dict, eval_return: float) -> None:
    """``tune.report`` the metrics with a checkpoint of the member's state."""
    import torch

    with tempfile.TemporaryDirectory(prefix="assistrl-") as d:
        torch.save({"population": pop.state_dict(), "member": member, "eval_return": float(eval_return)},
                   Path(d) / STATE_FILE)
        tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(d))


def _read_state(checkpoint: Any) -> dict:
    with checkpoint.as_directory() as d:
        return _load_checkpoint(Path(d) / STATE_FILE)


def member_trainable(config: dict, spec: _TrialSpec) -> None:
    """One member as a Ray Tune function trainable: restore, train, evaluate, report, until the end.

    :param config: the trial's config: ``{"alpha": ...}`` under PBT/PB2 (possibly explored), else empty
    :param spec: what all trials of the repeat share (bound with ``tune.with_parameters``)
    """
    import torch

    torch.set_num_threads(1)  # a trial is one core's worth (or less): no intra-op thread pool
    member = member_of_trial(tune.get_context().get_trial_id())
    own_seed = member_seed(spec.base_seed, member)
    checkpoint = tune.get_checkpoint()
    restored_from, restored_iteration = -1, -1
    last_eval = math.nan
    if checkpoint is None:
        pop = _population(spec.cfg, own_seed, fresh=True)
    else:
        saved = _read_state(checkpoint)
        pop = _population(spec.cfg, own_seed, fresh=False)
        pop.load_state_dict(saved["population"])  # NB: this also restores the alpha saved in the state
        last_eval = float(saved["eval_return"])
        origin = int(saved["member"])
        if origin != member:  # an exploit: the parent's weights, this member's own random streams
            restored_from, restored_iteration = origin, pop.iteration - 1
            pop.seed = own_seed
            pop.rng = MemberRNG(seeds_for(own_seed, pop.iteration, 2, n=1)[0], pop.members)
    fingerprint = weight_fingerprint(pop)
    first = True  # the first report of this (re)start of the trial
    while pop.iteration < spec.iterations:
        i = pop.iteration
        alpha = spec.alpha(config, i, member)
        pop.set_alphas([alpha])  # after a restore: the trial's current (explored) alpha, not the saved one
        stats = pop.train_iteration()
        ev = _evaluate(pop, spec.base_seed, i)
        end = weight_fingerprint(pop)
        last_eval = float(ev.mean_return[0])
        metrics = {
            METRIC: last_eval if math.isfinite(last_eval) else -math.inf,
            "member": member, "iteration": i, "alpha": alpha,
            "train_return": float(stats.train_return[0]), "train_success": float(stats.train_success[0]),
            "eval_return": last_eval, "eval_success": float(ev.success[0]), "env_steps": int(stats.env_steps[0]),
            "fp_start": fingerprint, "fp_end": end, "restored_from": restored_from,
            "restored_iteration": restored_iteration, "final": False,
        }
        _report(pop, member, {**metrics, "first_report": first, "pid": os.getpid()}, last_eval)
        fingerprint = end
        restored_from, restored_iteration, first = -1, -1, False
    # one more report without training: it carries the state after the exploit that follows the last
    # iteration (see the module docstring) and meets the stop condition iterations + 1
    alpha = spec.alpha(config, spec.iterations - 1, member)
    _report(pop, member, {
        METRIC: last_eval if math.isfinite(last_eval) else -math.inf, "member": member,
        "iteration": spec.iterations, "alpha": alpha, "fp_start": fingerprint, "fp_end": fingerprint,
        "restored_from": restored_from, "restored_iteration": restored_iteration, "final": True,
        "first_report": first, "pid": os.getpid(),
    }, last_eval)


class _ClipAlpha:
    """``custom_explore_fn`` of PBT: clip an explored alpha to ``[low, high]`` (as the local backend does)."""

    def __init__(self, low: float, high: float) -> None:
        self.low, self.high = float(low), float(high)

    def __call__(self, config: dict) -> dict:
        config["alpha"] = float(min(max(float(config["alpha"]), self.low), self.high))
        return config


class _FewerPauses:
    """Mixin for Tune's ``PopulationBasedTraining`` and ``PB2``: the same decisions, fewer trial restarts.

    Tune's PBT pauses trials where nothing requires it, and every pause of a function trainable is a
    restart: the actor is stopped (or, with ``reuse_actors``, handed to another trial) and the trial is
    later restored from its checkpoint, often in a new worker process (3-5 s on 2 busy cores, longer
    than one member's iteration). Measured here, 8 trials on 2 CPUs: with plain Tune, after the first
    perturbation one worker process ran every trial in turn. What this mixin changes (exploit and
    explore decisions, and who waits for whom, stay Tune's):

    * **all trials fit** (``all_fit``: the trials' CPUs fit the cluster at once), synchronous: a trial
      that reaches the perturbation point early is not paused but left idle with its actor (decision
      ``NOOP``; its function trainable waits inside ``tune.report``). When the last one arrives, PBT
      perturbs as usual (the exploited trials are paused and restored from their parents'
      checkpoints, the only restarts left), and the waiting trials that were not exploited are told to
      continue, through the controller's own decision queue. Without that queue (another Ray
      version) it falls back to Tune's pausing.
    * **all trials fit**, asynchronous: Tune pauses a reporting trial whenever another trial is
      pending or paused, to share the cluster; the trials fit, so the trial continues instead.
    * **trials take turns** (more trials than CPUs): Tune asks the scheduler for one trial to run per
      step of its event loop, and PBT names the same trial until it runs, so one trial is staged at
      a time, and a freed actor goes to that trial, killing the actor being started for it. Here
      another paused trial is offered while the chosen one waits, and once all are staged, the one
      staged last gets a freed actor. In synchronous mode the trial whose result completed a
      perturbation continues if it was not exploited.
    """

    #: set by :func:`_scheduler`: whether every trial can run at the same time
    all_fit = False

    def on_trial_result(self, tune_controller: Any, trial: Any, result: dict) -> str:
        from ray.tune.experiment import Trial
        from ray.tune.schedulers import TrialScheduler

        before = self._next_perturbation_sync  # type: ignore[attr-defined]
        decision = super().on_trial_result(tune_controller, trial, result)  # type: ignore[misc]
        # PAUSE of a trial still running: Tune's choice, not an exploit (an exploited trial is paused
        # already, and gets NOOP)
        pause = decision == TrialScheduler.PAUSE and trial.status == Trial.RUNNING
        if not self._synch:  # type: ignore[attr-defined]
            return TrialScheduler.CONTINUE if pause and self.all_fit else decision
        waiting: set = self.__dict__.setdefault("_waiting", set())
        if self._next_perturbation_sync == before:  # type: ignore[attr-defined]  # not the last to arrive
            controller = getattr(tune_controller, "_tune_controller", tune_controller)
            can_resume = all(hasattr(controller, a) for a in ("_queue_decision", "_maybe_execute_queued_decision"))
            if pause and self.all_fit and can_resume:
                waiting.add(trial)  # idle at the barrier, its actor kept
                return TrialScheduler.NOOP
            return decision
        # this result completed a perturbation: whoever waits and was not exploited carries on,
        # whether or not this trial itself was exploited
        controller = getattr(tune_controller, "_tune_controller", tune_controller)
        for other in list(waiting):
            if other is not trial and other.status == Trial.RUNNING:
                controller._queue_decision(other, TrialScheduler.CONTINUE)
                if not other.is_saving:  # else Tune runs the queued decision once the save is in
                    controller._maybe_execute_queued_decision(other)
        waiting.clear()
        return TrialScheduler.CONTINUE if pause else decision

    def choose_trial_to_run(self, tune_controller: Any) -> Any:
        from ray.tune.experiment import Trial

        trial = super().choose_trial_to_run(tune_controller)  # type: ignore[misc]
        if trial is None or trial.status != Trial.PENDING:
            self._note_staged(trial)
            return trial
        state = self._trial_state  # type: ignore[attr-defined]

        def eligible(t: Any) -> bool:
            return t in state and (not self._synch  # type: ignore[attr-defined]
                                   or state[t].last_train_time < self._next_perturbation_sync)  # type: ignore[attr-defined]

        trials = [t for t in tune_controller.get_trials() if eligible(t)]
        paused = [t for t in trials if t.status == Trial.PAUSED]
        if paused:
            pick = min(paused, key=lambda t: state[t].last_train_time)
            self._note_staged(pick)
            return pick
        order = getattr(self, "_staged_order", {})
        pending = [t for t in trials if t.status == Trial.PENDING]
        return max(pending, key=lambda t: order.get(t.trial_id, -1)) if pending else trial

    def _note_staged(self, trial: Any) -> None:
        """Remember the order in which this scheduler had trials staged (a paused trial it names gets staged)."""
        from ray.tune.experiment import Trial

        if trial is not None and trial.status == Trial.PAUSED:
            self._staged_count = getattr(self, "_staged_count", 0) + 1
            self.__dict__.setdefault("_staged_order", {})[trial.trial_id] = self._staged_count


# ---------------------------------------------------------------------------------------------------
# the driver: collect results, parse Tune's PBT log, assemble the run folder


class _Collector(tune.Callback if tune is not None else object):  # type: ignore[misc]
    """A Tune callback on the driver: keeps every result a trial reports, in arrival order."""

    def __init__(self, population: int, on_progress=None, keep: int = KEEP_CHECKPOINTS) -> None:
        self.population = population
        self.events: list[dict] = []
        self.experiment_paths: set[str] = set()
        self.t0 = time.perf_counter()
        self._on_progress = on_progress
        self._done = 0
        self.keep = keep
        self._checkpoints: dict[str, list[Path]] = defaultdict(list)

    def __getstate__(self) -> dict:  # Tune pickles its run config; the progress hook stays behind
        state = dict(self.__dict__)
        state["_on_progress"] = None
        return state

    def on_trial_start(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self.experiment_paths.add(str(trial.local_experiment_path))

    def on_trial_result(self, iteration: int, trials: list, trial: Any, result: dict, **info: Any) -> None:
        event = {k: result.get(k) for k in _ROW_KEYS}
        event["trial_id"] = trial.trial_id
        event["wall_time_s"] = round(time.perf_counter() - self.t0, 3)
        self.events.append(event)
        self._prune(trial, result)
        if not event["final"]:
            self._done += 1
            if self._on_progress is not None and self._done % self.population == 0:
                self._on_progress(self._done // self.population, result)


    def _prune(self, trial: Any, result: dict) -> None:
        """Delete the trial's checkpoints older than its ``keep`` newest.

        Tune's own rotation (``CheckpointConfig.num_to_keep``) is not used: PBT re-registers the
        checkpoint of a trial it saves for an exploit, and Tune's rotation then deletes that directory
        twice ("Error handling checkpoint ... Path not found") or, worse, while it is the latest.
        A parent's checkpoint is needed until its clone has restored it; in synchronous PBT the parent
        is at most one checkpoint further by then, so the newest ``keep`` (4) are plenty.
        """
        name = result.get("checkpoint_dir_name")
        if not name or trial.path is None:
            return
        kept = self._checkpoints[trial.trial_id]
        path = Path(trial.path) / name
        if path not in kept:
            kept.append(path)
        while len(kept) > self.keep:
            shutil.rmtree(kept.pop(0), ignore_errors=True)

    def prune_to_final(self) -> None:
        """After the repeat: keep each trial's final checkpoint only."""
        for kept in self._checkpoints.values():
            while len(kept) > 1:
                shutil.rmtree(kept.pop(0), ignore_errors=True)


@dataclass(frozen=True)
class LoggedExploit:
    """One line of Tune's ``pbt_global.txt``: ``member`` took ``parent``'s checkpoint and ``new_config``."""

    member: int
    parent: int
    #: the iterations Tune logged (``training_iteration`` of ``trial.last_result``; may lag by one)
    member_iteration: int
    parent_iteration: int
    new_config: dict


def _member_of_tag(tag: str) -> int:
    head = str(tag).split("_", 1)[0].split("@", 1)[0]
    if not head.isdigit():
        raise ValueError(f"PBT log: trial tag {tag!r} does not start with the trial's index")
    return int(head)


def parse_pbt_log(path: str | os.PathLike) -> list[LoggedExploit]:
    """The exploits Ray Tune's PBT logged in ``pbt_global.txt``, in order (empty if there is no file).

    Each line is ``[target tag, clone tag, target iteration, clone iteration, clone config, new config]``
    (Ray 2.x); a tag is the trial's original experiment tag, which starts with the trial's index.

    :param path: the ``pbt_global.txt`` of a Tune experiment
    :raises ValueError: a line is not such a record
    """
    path = Path(path)
    if not path.is_file():
        return []
    out = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            target, clone, t_iter, c_iter, _clone_config, new_config = json.loads(line)
        except (json.JSONDecodeError, ValueError, TypeError):
            raise ValueError(f"{path}, line {lineno}: not a PBT log record: {line[:200]!r}") from None
        out.append(LoggedExploit(_member_of_tag(target), _member_of_tag(clone), int(t_iter), int(c_iter),
                                 dict(new_config)))
    return out


def _row(repeat: int, event: dict) -> dict:
    return {
        "repeat": repeat, "iteration": int(event["iteration"]), "member": int(event["member"]),
        "alpha": float(event["alpha"]), "train_return": float(event["train_return"]),
        "train_success": float(event["train_success"]), "eval_return": float(event["eval_return"]),
        "eval_success": float(event["eval_success"]), "env_steps": int(event["env_steps"]),
        "wall_time_s": float(event["wall_time_s"]), "cloned_from": None,
    }


def assemble_rows(events: list[dict], exploits: list[LoggedExploit], repeat: int, population: int,
                  iterations: int) -> tuple[list[dict], list[dict]]:
    """``results.csv`` rows and ``lineage.csv`` rows of one repeat from the trials' results and Tune's log.

    :param events: every result the trials reported, in the order the driver received them: dicts with
        the keys of ``results.csv`` (``member``, ``iteration``, ``alpha``, ...) plus ``final`` (the
        report after the last iteration), ``restored_from`` and ``restored_iteration`` (the member and
        iteration of the checkpoint a trial restarted from after an exploit, else -1) and
        ``wall_time_s``
    :param exploits: the lines of Tune's ``pbt_global.txt`` (:func:`parse_pbt_log`), in order
    :param repeat: the repeat index written into the rows
    :param population: number of members
    :param iterations: iterations per member
    :return: ``(rows, lineage)``: one row per iteration and member, sorted by iteration then member, and
        one lineage row per exploit, in the order they happened
    :raises RuntimeError: rows are missing, or Tune's log and the trials' restores disagree
    """
    logged: dict[int, list[LoggedExploit]] = defaultdict(list)
    for e in exploits:
        logged[e.member].append(e)
    history: dict[int, list[dict]] = {m: [] for m in range(population)}
    lineage: list[dict] = []
    for ev in events:
        m = int(ev["member"])
        if m not in history:
            raise RuntimeError(f"a trial reported member {m}, but the population has {population} members")
        h = history[m]
        origin = ev.get("restored_from")
        if origin is not None and int(origin) >= 0:
            parent, j = int(origin), int(ev["restored_iteration"])
            if not logged[m]:
                raise RuntimeError(f"member {m} restarted from member {parent}'s checkpoint (iteration {j}), "
                                   "but Tune's PBT log records no such exploit")
            entry = logged[m].pop(0)
            if entry.parent != parent:
                raise RuntimeError(f"Tune's PBT log says member {m} cloned member {entry.parent}, but the trial "
                                   f"restored member {parent}'s checkpoint")
            if not h:
                raise RuntimeError(f"member {m} was exploited before it reported any iteration")
            i = len(h) - 1
            alpha_before = h[-1]["alpha"]
            if j <= i:
                del h[j + 1:]  # that training was thrown away: the weights continue from the parent's after j
                at = j
            else:  # the parent was ahead: the clone continues the history of the parent's weights
                at = i
                for k in range(i + 1, j + 1):
                    if k >= len(history[parent]):
                        raise RuntimeError(f"member {m} restored member {parent}'s checkpoint of iteration {j}, "
                                           f"but member {parent} reported no iteration {k}")
                    h.append({**history[parent][k], "member": m})
            h[at]["cloned_from"] = parent
            lineage.append({"repeat": repeat, "iteration": at, "member": m, "parent": parent,
                            "alpha_before": float(alpha_before),
                            "alpha_after": float(entry.new_config.get("alpha", 0.0))})
        if ev.get("final"):
            continue
        it = int(ev["iteration"])
        if it > len(h):
            raise RuntimeError(f"member {m} reported iteration {it} after iteration {len(h) - 1}")
        del h[it:]  # a result for an iteration seen before (a trial restarted from an older checkpoint): latest wins
        h.append(_row(repeat, ev))
    left = {m: len(v) for m, v in logged.items() if v}
    if left:
        raise RuntimeError(f"Tune's PBT log records exploits that no trial restored from: {left} (member: count)")
    rows = []
    for m in range(population):
        if len(history[m]) != iterations:
            raise RuntimeError(f"member {m} has {len(history[m])} of {iterations} iterations")
        rows.extend(history[m])
    rows.sort(key=lambda r: (r["iteration"], r["member"]))
    return rows, lineage


def merge_member_states(states: list[dict]) -> dict:
    """One population state (as ``Population.state_dict()``) from one-member states, member order.

    Per-member tensors are concatenated along their first (member, or member-major environment) axis;
    the random generator and the counters are taken from member 0 (they are not per member).

    :param states: ``Population.state_dict()`` of one-member populations, member 0 first
    """
    import torch

    if not states:
        raise ValueError("no member states to merge")

    def merge(values: list[Any]) -> Any:
        first = values[0]
        if isinstance(first, dict):
            return {k: merge([v[k] for v in values]) for k in first}
        if isinstance(first, torch.Tensor) and first.dim() >= 1:
            return torch.cat(values, dim=0)
        return first

    out = {k: merge([s[k] for s in states]) for k in states[0] if k not in ("seed", "envs")}
    # every trial's one-member population is member 0 of its own seed: the merged streams are the
    # trials' own, renumbered as members 0..P-1
    out["rng"]["members"] = torch.arange(len(states), dtype=torch.int64)
    envs = [s.get("envs") for s in states]
    if all(e is not None for e in envs):  # the running training environments: lists of recipes, member-major
        out["envs"] = {k: ([x for e in envs for x in e[k]] if isinstance(envs[0][k], list) else merge([e[k] for e in envs]))
                       for k in envs[0]}
    else:
        out["envs"] = None
    out["seed"] = states[0]["seed"]
    return out


# ---------------------------------------------------------------------------------------------------
# run_ray


def _local_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


#: CPUs a trial reserves by default: one (a trial is single-threaded; see ``cpus_per_trial`` of run_ray)
DEFAULT_CPUS_PER_TRIAL = 1.0


def _scheduler(cfg: ExperimentConfig, scheduler: str, synch: bool):
    """The Tune scheduler and initial param space for ``cfg`` (None and {} for fixed schedules)."""
    p = cfg.pbt
    if cfg.schedule not in ("pbt", "pbt-no-assist"):
        if scheduler == "pb2":
            raise ValueError(f"--scheduler pb2 searches alpha: it needs schedule = 'pbt', not {cfg.schedule!r}")
        return None, {}
    # Tune's quantile is ceil(n * q); the local backend's is ceil(round(n * q, 9)) (10 * 0.3 gives 3, not 4):
    # a hair below q gives Tune the local backend's count
    quantile = max(float(p.quantile_fraction) - 1e-9, 1e-12)
    # metric and mode go to TuneConfig (Tune refuses them in both places)
    common = dict(time_attr="training_iteration", perturbation_interval=p.perturbation_interval,
                  quantile_fraction=quantile, synch=synch)
    if scheduler == "pb2":
        if cfg.schedule != "pbt":
            raise ValueError("--scheduler pb2 searches alpha: it cannot run schedule = 'pbt-no-assist'")
        _require_pb2()
        from ray.tune.schedulers.pb2 import PB2

        class _PB2(_FewerPauses, PB2):
            pass

        return (_PB2(hyperparam_bounds={"alpha": [p.low, p.high]}, custom_explore_fn=_ClipAlpha(p.low, p.high),
                    **common),
                {"alpha": tune.loguniform(p.init_low, p.high)})
    from ray.tune.schedulers import PopulationBasedTraining

    class _PBT(_FewerPauses, PopulationBasedTraining):
        pass

    if cfg.schedule == "pbt":
        mutations: dict = {"alpha": tune.loguniform(p.low, p.high)}
        space: dict = {"alpha": tune.loguniform(p.init_low, p.high)}
        explore = _ClipAlpha(p.low, p.high)
    else:
        mutations, space, explore = {"alpha": [0.0]}, {"alpha": 0.0}, None
    return (_PBT(hyperparam_mutations=mutations, resample_probability=p.resample_probability,
                 perturbation_factors=tuple(p.perturbation_factors), custom_explore_fn=explore, **common),
            space)


def check_setup(cfg: ExperimentConfig, scheduler: str = "pbt", synch: bool = True) -> None:
    """Refuse, before anything runs, what :func:`run_ray` would refuse: no Ray, PB2 without its
    dependencies, an unknown scheduler, PB2 with a schedule it cannot search.

    :raises BackendUnavailable: a package is missing (the message says what to install)
    :raises ValueError: a bad combination
    """
    _require_ray()
    if scheduler not in SCHEDULERS:
        raise ValueError(f"scheduler = {scheduler!r} is not allowed: must be one of {', '.join(SCHEDULERS)}")
    _scheduler(cfg, scheduler, synch)


def _init_ray(address: str | None, progress: bool) -> bool:
    """Start Ray on this machine (no ``address``) or join a cluster; False if Ray was already running."""
    if ray.is_initialized():
        return False
    level = logging.WARNING if progress else logging.ERROR
    if address:
        if address.startswith("ray://"):
            raise ValueError(f"--address {address!r}: Ray Client addresses are not supported; run assistrl on a "
                             "node of the cluster and give the head's HOST:6379")
        ray.init(address=address, log_to_driver=False, logging_level=level)
    else:
        ray.init(address="local", num_cpus=_local_cores(), include_dashboard=False, log_to_driver=False,
                 logging_level=level)
    return True


def _read_exploits(collector: _Collector, experiment_path: str) -> list[LoggedExploit]:
    """Tune's PBT log of the experiment: in its storage folder, else in the driver's staging folder."""
    for folder in [experiment_path, *sorted(collector.experiment_paths)]:
        path = Path(folder) / "pbt_global.txt"
        if path.is_file():
            return parse_pbt_log(path)
    return []


def _final_state(grid: Any, population: int) -> dict:
    states: dict[int, dict] = {}
    for result in grid:
        if result.checkpoint is None:
            raise RuntimeError(f"trial {result.metrics.get('trial_id')} left no checkpoint")
        saved = _read_state(result.checkpoint)
        states[int(result.metrics["member"])] = saved["population"]
    if sorted(states) != list(range(population)):
        raise RuntimeError(f"final checkpoints for members {sorted(states)}, expected 0 .. {population - 1}")
    return merge_member_states([states[m] for m in range(population)])


def run_ray(cfg: ExperimentConfig | None, out_dir: str | os.PathLike, address: str | None = None,
            scheduler: str = "pbt", synch: bool = True, progress: bool = True, resume: bool = False,
            cpus_per_trial: float | None = None) -> Path:
    """Run ``cfg`` on Ray Tune (one trial per member) and write its run folder ``out_dir``; returns the folder.

    :param cfg: the experiment (None with ``resume``)
    :param out_dir: the run folder; Tune's experiments go to ``out_dir/ray/repeat{r}``
    :param address: a Ray cluster to join (``HOST:6379``, as printed by ``ray start --head``); None starts
        Ray on this machine with one CPU per core
    :param scheduler: ``"pbt"`` (Ray Tune's PopulationBasedTraining) or ``"pb2"`` (PB2; needs
        scikit-learn and pandas); only used by ``schedule = "pbt"`` / ``"pbt-no-assist"``
    :param synch: synchronous PBT (every member waits for the population at each perturbation, as in
        the local backend); False: Ray's asynchronous PBT
    :param progress: show a progress bar and Ray's warnings on stderr
    :param resume: continue the run in ``out_dir``: finished repeats are kept, an interrupted repeat is
        run again from its start (``cfg``, ``scheduler`` and ``synch`` come from the folder)
    :param cpus_per_trial: CPUs each trial reserves (default 1: a trial runs one thread). When all
        trials fit at once (``cpus_per_trial * population <= cluster CPUs``), no trial is paused except
        to clone (see :class:`_FewerPauses`); otherwise trials take turns, and Tune pauses each at every
        perturbation. A fraction (e.g. ``CPUs / population``) makes them all fit on a small machine, but
        measured on 2 busy cores (``benchmarks/backends.py``) it was not faster than taking turns with
        1 CPU each: starting a worker process per member at once costs more than the pauses it saves
    :raises BackendUnavailable: Ray (or PB2's dependencies) is not installed
    """
    _require_ray()
    if scheduler not in SCHEDULERS:
        raise ValueError(f"scheduler = {scheduler!r} is not allowed: must be one of {', '.join(SCHEDULERS)}")
    if cpus_per_trial is not None and not (isinstance(cpus_per_trial, (int, float)) and 0 < cpus_per_trial):
        raise ValueError(f"cpus_per_trial = {cpus_per_trial!r} is not allowed: must be a number > 0")
    out = Path(out_dir).resolve()
    ckpt_path = out / "checkpoint.pt"
    cfg, state = open_run_folder(cfg, out, resume, caller="run_ray()")
    if resume:
        info_path = out / BACKEND_FILE
        info = json.loads(info_path.read_text()) if info_path.is_file() else {}
        scheduler, synch = info.get("scheduler", scheduler), bool(info.get("synch", synch))
    is_pbt = cfg.schedule in ("pbt", "pbt-no-assist")
    check_setup(cfg, scheduler, synch)  # refuse a bad combination before starting Ray
    rows: list[dict] = list(state["rows"]) if state else []
    lineage: list[dict] = list(state["lineage"]) if state else []
    start_repeat = int(state["repeat"]) if state else 0
    if not resume:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.json", json.dumps(cfg.to_dict(), indent=2) + "\n")

    if not progress:
        logging.getLogger("ray").setLevel(logging.ERROR)
        logging.getLogger("ray.tune").setLevel(logging.ERROR)
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # with verbose=0: no status tables on stdout
    # no per-trial result.json/progress.csv/TensorBoard files: results.csv and received_results.jsonl hold
    # every result, and Tune's loggers warn on every PBT restore (set it to 0 to get them back)
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    started = _init_ray(address, progress)
    bar = None
    try:
        cores = float(ray.cluster_resources().get("CPU", 1.0))
        cpus = float(cpus_per_trial) if cpus_per_trial is not None else DEFAULT_CPUS_PER_TRIAL
        atomic_write_text(out / BACKEND_FILE, json.dumps({
            "backend": "ray", "ray_version": ray.__version__, "scheduler": scheduler if is_pbt else "fifo",
            "synch": synch, "address": address, "cluster_cpus": cores, "cpus_per_trial": cpus,
            "reuse_actors": True, "tune_storage": "ray",
        }, indent=2) + "\n")
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.repeats * cfg.iterations, initial=start_repeat * cfg.iterations,
                       desc=f"{cfg.name} {cfg.env} (ray)", unit="it", dynamic_ncols=True)
        for repeat in range(start_repeat, cfg.repeats):
            new_rows, new_lineage, final = _run_repeat(cfg, out, repeat, scheduler, synch, cpus,
                                                       cpus * cfg.population <= cores + 1e-9, bar, progress)
            rows.extend(new_rows)
            lineage.extend(new_lineage)
            _save_checkpoint(out / f"final_repeat{repeat}.pt", {"population": final, "config": cfg.to_dict()})
            _write_tables(out, rows, lineage)
            _save_checkpoint(ckpt_path, {"repeat": repeat + 1, "rows": rows, "lineage": lineage,
                                         "population": None, "hparams": None, "pbt": None, "wall_time_s": 0.0})
    finally:
        if bar is not None:
            bar.close()
        if started:
            ray.shutdown()
    _write_tables(out, rows, lineage)
    return out


def _run_repeat(cfg: ExperimentConfig, out: Path, repeat: int, scheduler: str, synch: bool, cpus: float,
                all_fit: bool, bar: Any, progress: bool) -> tuple[list[dict], list[dict], dict]:
    """One repeat as one Tune experiment; returns its rows, its lineage and the merged final state."""
    sched, space = _scheduler(cfg, scheduler, synch)
    if sched is not None:
        sched.all_fit = all_fit
    base_seed = cfg.seed + 1000 * repeat
    table = None
    if sched is None:
        schedule = cfg.make_schedule()
        table = tuple(tuple(float(schedule(i, m)) for m in range(cfg.population)) for i in range(cfg.iterations))
    spec = _TrialSpec(cfg=replace(cfg, population=1, num_workers=0), base_seed=base_seed,
                      iterations=cfg.iterations, alpha_table=table)
    # the initial alphas and every explore decision are drawn on the driver from these two streams
    seed = cfg.seed + 7919 * repeat + 1
    random.seed(seed)
    np.random.seed(seed % 2**32)

    def on_progress(done: int, result: dict) -> None:
        if bar is not None:
            bar.n = repeat * cfg.iterations + min(done, cfg.iterations)
            bar.set_postfix_str(f"rep {repeat} it {done - 1}")
            bar.refresh()

    collector = _Collector(cfg.population, on_progress)
    storage = out / "ray"
    shutil.rmtree(storage / f"repeat{repeat}", ignore_errors=True)  # an interrupted attempt of this repeat
    trainable = tune.with_resources(tune.with_parameters(member_trainable, spec=spec), {"cpu": cpus})
    tuner = tune.Tuner(
        trainable,
        param_space=space,
        tune_config=tune.TuneConfig(num_samples=cfg.population, metric=METRIC, mode="max", scheduler=sched,
                                    reuse_actors=True),
        run_config=tune.RunConfig(
            name=f"repeat{repeat}", storage_path=str(storage), verbose=0, callbacks=[collector],
            stop={"training_iteration": cfg.iterations + 1},
            # a failed member fails the run, at once (trials waiting at a perturbation would wait for it)
            failure_config=tune.FailureConfig(max_failures=0, fail_fast=True),
        ),
    )
    with warnings.catch_warnings():
        if not progress:  # e.g. PB2's scikit-learn ConvergenceWarnings
            warnings.simplefilter("ignore")
        grid = tuner.fit()
    if grid.errors:
        raise RuntimeError(f"{len(grid.errors)} Ray Tune trial(s) failed; the first: {grid.errors[0]}")
    exploits = _read_exploits(collector, grid.experiment_path)
    # every result as the driver received it, fingerprints included (for checks and debugging)
    atomic_write_text(storage / f"repeat{repeat}" / EVENTS_FILE,
                      "".join(json.dumps(e) + "\n" for e in collector.events))
    rows, lineage = assemble_rows(collector.events, exploits, repeat, cfg.population, cfg.iterations)
    final = _final_state(grid, cfg.population)
    collector.prune_to_final()
    return rows, lineage, final
