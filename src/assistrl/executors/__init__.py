"""Executors: where a population's members train. One driver loop (``assistrl.experiment``) runs over any.

The driver makes every decision (the schedule's alphas, PBT's exploit and explore, the checkpoints); an
executor only does what it is told, for all members at once:

==========================  ==========================================================================
``P``, ``iteration``        the number of members; iterations trained so far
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
``ray``
    :class:`assistrl.executors.ray.RayExecutor`: ``K`` Ray actors, each holding a stacked population of
    a contiguous shard of the members, on this machine or on a Ray cluster.

A member's random numbers are its own (``trainer/rng.py``), so both give the same numbers: the same
spec writes the same ``results.csv`` (except ``wall_time_s``) with ``local`` and with ``ray`` at any
number of actors, and a checkpoint of one resumes on the other.
"""

from __future__ import annotations

from typing import Any, Protocol

__all__ = ["EXECUTORS", "Executor", "shard_sizes"]

#: the executors ``assistrl train --backend`` accepts
EXECUTORS = ("local", "ray")


class Executor(Protocol):
    """What the driver loop needs of an executor (see the module docstring)."""

    P: int
    iteration: int

    def set_alphas(self, alphas) -> None: ...

    def train_iteration(self) -> Any: ...

    def evaluate(self, episodes: int | None = None, seed_key: int | None = None) -> Any: ...

    def get_member_state(self, i: int) -> dict: ...

    def set_member_state(self, i: int, state: dict) -> None: ...

    def copy_member(self, src: int, dst: int) -> None: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...

    def close(self) -> None: ...


def shard_sizes(population: int, shards: int) -> list[int]:
    """Members per shard when ``population`` members are cut into ``shards`` contiguous parts whose
    sizes differ by at most one (the first ones larger).

    >>> shard_sizes(16, 3)
    [6, 5, 5]
    """
    if not 1 <= shards <= population:
        raise ValueError(f"cannot cut {population} members into {shards} shards")
    base, extra = divmod(population, shards)
    return [base + (k < extra) for k in range(shards)]
