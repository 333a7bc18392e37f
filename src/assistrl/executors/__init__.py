"""Executors: where a population's members train. One driver loop (``assistrl.driver.experiment``) runs over any.

The driver makes every decision (the schedule's alphas, PBT's exploit and explore, the checkpoints); an
executor only does what it is told, for all members at once:

==========================  ==========================================================================
``P``, ``iteration``        the number of members; iterations trained so far
``device``                  the device the members train on (resolved; ``backend.json`` records it)
``set_alphas(alphas)``      each member's alpha for the next iteration
``train_iteration()``       one iteration for every member -> ``IterationStats`` (arrays of length P)
``evaluate(seed_key=i)``    every member without assist -> ``EvalResult``
``get_member_state(i)``     a copy of member ``i``'s weights, optimiser and statistics
``set_member_state(i, s)``  overwrite member ``i`` with ``s``; ``copy_member(src, dst)`` does both
``state_dict()``            everything needed to continue exactly; ``load_state_dict(s)`` restores it
``close()``                 stop every process the executor started
==========================  ==========================================================================

``local``
    the population itself (:class:`assistrl.trainer.PPOPopulation` or ``OffPolicyPopulation``): every
    member stacked in this process, one forward pass for all, environments on worker processes.
``local`` with ``shards = K > 1``
    :class:`assistrl.executors.process.ProcessExecutor`: ``K`` processes of this machine, each a stacked
    population of a contiguous shard of the members, stepping its environments itself.
``ray``
    :class:`assistrl.executors.ray.RayExecutor`: ``K`` Ray actors, each holding a stacked population of
    a contiguous shard of the members, on this machine or on a Ray cluster.

A member's random numbers are its own (``trainer/rng.py``), so all give the same numbers: the same
spec writes the same ``results.csv`` (except ``wall_time_s``) with ``local`` at any number of shards and
with ``ray`` at any number of actors, and a checkpoint of one resumes on another.

The executors import the spec (a shard rebuilds it from its ``to_dict()``), the run's hold point
(:mod:`assistrl.run.holdpoint`), :mod:`assistrl.system` and :mod:`assistrl.validation`, and the trainer
only inside the functions that build a population, so that importing them imports no torch; the driver
and the front ends import them. Inside, ``shards`` and ``reaper`` import no other module of the package,
``local`` builds the population, ``process`` and ``ray`` run ``local``'s population in shards.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

from ..spec.config import ExperimentConfig
from ..validation import check_int, check_real
from .shards import shard_sizes

__all__ = ["EXECUTORS", "Executor", "ExecutorSpec", "load_executor_state", "make_executor", "shard_sizes"]

#: the executors ``assistrl train --backend`` accepts
EXECUTORS = ("local", "ray")


class Executor(Protocol):
    """What the driver loop needs of an executor (see the module docstring)."""

    P: int
    iteration: int
    device: Any

    def set_alphas(self, alphas: Sequence[float]) -> None: ...

    def train_iteration(self) -> Any: ...

    def evaluate(self, episodes: int | None = None, seed_key: int | None = None) -> Any: ...

    def get_member_state(self, i: int) -> dict[str, Any]: ...

    def set_member_state(self, i: int, state: dict[str, Any]) -> None: ...

    def copy_member(self, src: int, dst: int) -> None: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


@dataclass
class ExecutorSpec:
    """Where a run trains (``assistrl train --backend ... --shards ... --actors ... --cpus-per-actor ...``).

    :param backend: ``"local"`` or ``"ray"``
    :param shards: local only: processes on this machine, each holding a contiguous shard of the members
        and running their environments, inference and updates (default: one per core when ``num_workers``
        is unset and there are 2 members per core, else 1, the whole population in this process with its
        environments on worker processes; :func:`~assistrl.executors.local.auto_shards`); the numbers do not
        depend on it
    :param actors: Ray actors, each holding a contiguous shard of the members (default 1); ray only
    :param cpus_per_actor: CPUs each actor reserves (default: the cluster's CPUs shared evenly); ray only
    :param address: a Ray cluster to join (``HOST:PORT`` or ``auto``; default: the one the ``RAY_ADDRESS``
        environment variable names, else a new Ray on this machine, never a cluster nobody named); ray only
    """

    backend: str = "local"
    shards: int | None = None
    actors: int | None = None
    cpus_per_actor: float | None = None
    address: str | None = None

    def validate(self, population: int | None = None) -> None:
        """Refuse bad options with one line naming the value (before any run folder is made); the counts
        are checked against ``population`` when it is given."""
        if self.backend not in EXECUTORS:
            raise ValueError(f"backend = {self.backend!r} is not allowed: must be one of {', '.join(EXECUTORS)}")
        if self.backend != "ray":
            used = [f"--{k.replace('_', '-')}" for k, v in asdict(self).items()
                    if k not in ("backend", "shards") and v is not None]
            if used:
                raise ValueError(f"{', '.join(used)} need{'s' if len(used) == 1 else ''} --backend ray")
            if self.shards is not None:
                _check_count("--shards", self.shards, population, "shard")
            return
        if self.shards is not None:
            raise ValueError("--shards needs --backend local (with --backend ray, --actors shards the members)")
        if self.actors is not None:
            _check_count("--actors", self.actors, population, "actor")
        if self.cpus_per_actor is not None:
            check_real("--cpus-per-actor", self.cpus_per_actor, minimum=0, low_open=True)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}


def _check_count(flag: str, value: Any, population: int | None, what: str) -> None:
    """Refuse a shard count that is not an integer in [1, population]."""
    check_int(flag, value, minimum=1)
    if population is not None and int(value) > population:
        raise ValueError(f"{flag} {value} is not allowed: at most one {what} per member "
                         f"(this run has {population} members)")


def make_executor(cfg: ExperimentConfig, seed: int, spec: ExecutorSpec | None = None) -> Executor:
    """The executor ``spec`` names for the members of ``cfg`` (a population seeded ``seed``)."""
    spec = spec or ExecutorSpec()
    if spec.backend == "local":
        from .local import auto_shards, make_population

        shards = int(spec.shards) if spec.shards else auto_shards(cfg)
        if shards > 1:
            from .process import ProcessExecutor

            return ProcessExecutor(cfg, seed, shards=shards)

        return make_population(cfg, seed)
    from .ray import RayExecutor

    return RayExecutor(cfg, seed, actors=spec.actors or 1, cpus_per_actor=spec.cpus_per_actor, address=spec.address)


def load_executor_state(executor: Executor, state: dict[str, Any], refusal: str, hint: str = "") -> None:
    """Load a checkpoint's ``state`` into ``executor``. A state that does not fit it (another
    population size, algorithm or environment) is refused with one line: ``ValueError`` of
    ``f"{refusal}: <the first line of the cause>{hint}"``."""
    try:
        executor.load_state_dict(state)
    except (KeyError, RuntimeError, IndexError, TypeError) as exc:
        raise ValueError(f"{refusal}: {str(exc).splitlines()[0]}{hint}") from None
