"""A population's state cut into shards of consecutive members and put back together
(:func:`split_state`, :func:`merge_states`), and the shards' iteration statistics and evaluations merged
into the population's (:func:`merge_iteration_stats`, :func:`merge_eval_results`): what lets the
executors train one population as ``K`` shard processes or Ray actors and checkpoint it as one."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch

from .base import EvalResult, IterationStats

__all__ = ["merge_eval_results", "merge_iteration_stats", "merge_states", "split_state"]


def _shard_rule(value, P: int, N: int) -> str:
    if isinstance(value, dict):
        return "dict"
    if isinstance(value, torch.Tensor) and value.dim() >= 1:
        if value.shape[0] == P:
            return "member"
        if value.shape[0] == P * N:
            return "env"
        raise ValueError(f"a state tensor of shape {tuple(value.shape)} is neither per member ({P}) nor per "
                         f"environment ({P * N})")
    if isinstance(value, list):
        if len(value) == P * N:
            return "env"
        raise ValueError(f"a state list of length {len(value)} is not per environment ({P * N})")
    return "shared"


def split_state(state: dict, sizes: Sequence[int], num_envs: int) -> list[dict]:
    """Cut a :meth:`~assistrl.trainer.base.Population.state_dict` of ``sum(sizes)`` members into states of ``sizes``
    members each (contiguous, in member order). Every tensor whose first dimension is the member (or the
    member-major environment) is sliced; plain numbers (counters, the seed) are shared by all parts.

    >>> import torch
    >>> parts = split_state({"w": torch.arange(6).view(3, 2), "t": 7, "envs": {"obs": torch.zeros(6, 1)}}, [2, 1], 2)
    >>> [p["w"].tolist() for p in parts], [p["t"] for p in parts], [tuple(p["envs"]["obs"].shape) for p in parts]
    ([[[0, 1], [2, 3]], [[4, 5]]], [7, 7], [(4, 1), (2, 1)])
    """
    P = sum(sizes)
    bounds = np.cumsum([0, *sizes])

    def cut(value, k: int):
        rule = _shard_rule(value, P, num_envs)
        if rule == "dict":
            return {key: cut(v, k) for key, v in value.items()}
        if rule == "member":
            return value[bounds[k]:bounds[k + 1]].clone()
        if rule == "env":
            part = value[bounds[k] * num_envs:bounds[k + 1] * num_envs]
            return part.clone() if isinstance(part, torch.Tensor) else list(part)
        return value

    return [cut(state, k) for k in range(len(sizes))]


def merge_states(states: Sequence[dict], num_envs: int) -> dict:
    """The inverse of :func:`split_state`: one state from the states of consecutive shards. Shared
    entries must agree between the shards (they step in lockstep), else ValueError."""
    sizes = [len(s["env_steps"]) for s in states]
    P = sum(sizes)

    def join(values: list, path: str):
        first = values[0]
        rule = _shard_rule(first, sizes[0], num_envs)
        if rule == "dict":
            return {key: join([v[key] for v in values], f"{path}.{key}") for key in first}
        if rule in ("member", "env"):
            if isinstance(first, torch.Tensor):
                return torch.cat(values, 0)
            return [x for v in values for x in v]
        if first is None:
            if any(v is not None for v in values):
                raise ValueError(f"shards disagree on {path}: {values}")
            return None
        if any(not _equal(v, first) for v in values[1:]):
            raise ValueError(f"shards disagree on {path}: {values}")
        return first

    out = join(list(states), "state")
    if len(out["env_steps"]) != P:
        raise ValueError("merged state has the wrong number of members")
    return out


def _equal(a, b) -> bool:
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.shape == b.shape and torch.equal(a, b)
    return a == b


def merge_iteration_stats(parts: Sequence[IterationStats]) -> IterationStats:
    """One :class:`~assistrl.trainer.base.IterationStats` from those of consecutive shards (member order).
    ``steps_per_s`` becomes the shards' sum (they train side by side)."""
    def cat(xs: list[Any]) -> Any:
        return np.concatenate(xs) if xs[0] is not None else None

    metrics: dict[str, np.ndarray] | None = None
    if parts[0].metrics is not None:
        part_metrics = [cast(dict[str, np.ndarray], p.metrics) for p in parts]
        metrics = {k: np.concatenate([m[k] for m in part_metrics]) for k in parts[0].metrics}
        if "steps_per_s" in metrics:
            metrics["steps_per_s"] = np.full(len(metrics["steps_per_s"]),
                                             float(sum(m["steps_per_s"][0] for m in part_metrics)))
    return IterationStats(train_return=cat([p.train_return for p in parts]),
                          train_success=cat([p.train_success for p in parts]),
                          episodes=cat([p.episodes for p in parts]), env_steps=cat([p.env_steps for p in parts]),
                          episode_length=cat([p.episode_length for p in parts]), metrics=metrics,
                          handover_solved=cat([p.handover_solved for p in parts]),
                          learner_success=cat([p.learner_success for p in parts]),
                          episode_return=cat([p.episode_return for p in parts]),
                          episode_steps=cat([p.episode_steps for p in parts]),
                          all_env_steps=cat([p.all_env_steps for p in parts]),
                          failed=cat([p.failed for p in parts]),
                          failed_why=None if any(p.failed_why is None for p in parts)
                          else [w for p in parts for w in cast(list, p.failed_why)])


def merge_eval_results(parts: Sequence[EvalResult]) -> EvalResult:
    """One :class:`~assistrl.trainer.base.EvalResult` from those of consecutive shards (member order)."""
    def cat(arrays: list[np.ndarray | None]) -> np.ndarray | None:
        return None if any(a is None for a in arrays) else np.concatenate(arrays)  # type: ignore[arg-type]

    return EvalResult(np.concatenate([p.mean_return for p in parts]), np.concatenate([p.success for p in parts]),
                      np.concatenate([p.returns for p in parts]), int(sum(p.env_steps for p in parts)),
                      cat([p.episode_success for p in parts]), cat([p.distance for p in parts]))
