"""What every sharded executor shares: members cut into contiguous shards, calls fanned out to them.

A sharded executor holds ``K`` stacked populations, shard ``k`` holding members
``bounds[k] .. bounds[k+1] - 1``. The executor interface (``assistrl.executors.Executor``) is written once
here on top of one primitive, :meth:`ShardedExecutor._gather`: run ``(shard, method, args)`` calls on
the shards side by side and return their results in order. Subclasses provide the transport: Ray actors
(:mod:`assistrl.executors.ray`) or processes on this machine (:mod:`assistrl.executors.process`).

A member's randomness is keyed by its id (``trainer/rng.py``), so the numbers do not depend on ``K``;
``state_dict`` merges the shards' states into the one checkpoint a single population writes
(:func:`assistrl.trainer.shards.merge_states`), so a checkpoint resumes on any executor.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

#: one call of a shard's population: (shard, method, args, whether it changes the shard's state)
Call = tuple[int, str, tuple[Any, ...], bool]

__all__ = ["ShardedExecutor", "shard_bounds", "shard_sizes"]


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


def shard_bounds(population: int, shards: int) -> list[list[int]]:
    """The member ids of each shard.

    >>> shard_bounds(5, 2)
    [[0, 1, 2], [3, 4]]
    """
    out, start = [], 0
    for size in shard_sizes(population, shards):
        out.append(list(range(start, start + size)))
        start += size
    return out


class ShardedExecutor:
    """The executor interface over ``K`` shards; subclasses implement :meth:`_gather`.

    :param population: the number of members ``P``
    :param shards: the number of shards ``K`` (1 to ``P``)
    :param num_envs: training environments per member (to merge and split checkpoints)
    """

    def __init__(self, population: int, shards: int, num_envs: int):
        self.P = int(population)
        self.iteration = 0
        self.K = int(shards)
        self.sizes = shard_sizes(self.P, self.K)
        self._members = shard_bounds(self.P, self.K)
        self._num_envs = int(num_envs)

    def _gather(self, calls: Sequence[Call]) -> list[Any]:
        """Run ``(shard, method, args, logged)`` calls side by side; their results in order. ``logged``
        marks the calls that change a shard's state (a transport that replays calls after a fault uses it)."""
        raise NotImplementedError

    def _locate(self, i: int) -> tuple[int, int]:
        """(shard, index within the shard) of member ``i``."""
        if not 0 <= int(i) < self.P:
            raise IndexError(f"member index must be in [0, {self.P}), got {i}")
        for k, members in enumerate(self._members):
            if members[0] <= i <= members[-1]:
                return k, int(i) - members[0]
        raise AssertionError("unreachable")

    # -- the executor interface --------------------------------------------------------------------
    def set_alphas(self, alphas: Sequence[float]) -> None:
        alphas = [float(a) for a in alphas]
        if len(alphas) != self.P:
            raise ValueError(f"need one alpha per member ({self.P}), got {len(alphas)}")
        self._gather([(k, "set_alphas", ([alphas[i] for i in m],), True) for k, m in enumerate(self._members)])

    def train_iteration(self) -> Any:
        from ..trainer.shards import merge_iteration_stats

        parts = self._gather([(k, "train_iteration", (), True) for k in range(self.K)])
        self.iteration += 1
        return merge_iteration_stats(parts)

    def evaluate(self, episodes: int | None = None, seed_key: int | None = None) -> Any:
        from ..trainer.shards import merge_eval_results

        key = self.iteration if seed_key is None else seed_key
        return merge_eval_results(self._gather([(k, "evaluate", (episodes, key), True) for k in range(self.K)]))

    def get_member_state(self, i: int) -> dict[str, Any]:
        k, j = self._locate(i)
        state: dict[str, Any] = self._gather([(k, "get_member_state", (j,), False)])[0]
        return state

    def set_member_state(self, i: int, state: dict[str, Any]) -> None:
        k, j = self._locate(i)
        self._gather([(k, "set_member_state", (j, state), True)])

    def copy_member(self, src: int, dst: int) -> None:
        if src == dst:
            return
        ks, js = self._locate(src)
        kd, jd = self._locate(dst)
        if ks == kd:
            self._gather([(ks, "copy_member", (js, jd), True)])
        else:
            self.set_member_state(dst, self.get_member_state(src))

    def state_dict(self) -> dict[str, Any]:
        from ..trainer.shards import merge_states

        parts = self._gather([(k, "state_dict", (), False) for k in range(self.K)])
        self._saved(parts)
        merged: dict[str, Any] = merge_states(parts, self._num_envs)
        return merged

    def load_state_dict(self, state: dict[str, Any]) -> None:
        from ..trainer.shards import split_state

        parts = split_state(state, self.sizes, self._num_envs)
        # a state from another grouping of the members (one population, other K) holds every member's
        # own random streams under its id; each shard takes its members' part
        self._gather([(k, "load_state_dict", (parts[k],), False) for k in range(self.K)])
        self._saved(parts)
        self.iteration = int(state["iteration"])

    def _saved(self, parts: list[dict[str, Any]]) -> None:
        """Called with every shard's state after ``state_dict`` and ``load_state_dict``."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> ShardedExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
