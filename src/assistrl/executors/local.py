"""The local executor: the population itself, every member stacked in this process.

:func:`make_population` builds it (a :class:`~assistrl.trainer.ppo.PPOPopulation`, or an
:class:`~assistrl.trainer.offpolicy.OffPolicyPopulation` for ddpg/td3), with its environments stepped on
worker processes when the machine has the cores for them. The Ray executor builds one of these, for a
shard of the members, inside each of its actors.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..spec.config import ExperimentConfig
from ..system import cores_available

if TYPE_CHECKING:
    from ..trainer.base import Population

__all__ = ["auto_shards", "auto_workers", "make_population"]


def auto_workers(cfg: ExperimentConfig, num_envs: int) -> int:
    """Environment worker processes for a population of ``cfg`` with ``num_envs`` environments per
    member: ``cfg.num_workers`` when set, else one per core when the population has at least 8
    environments in all and the machine more than one core (0: step them in this process)."""
    if cfg.num_workers is not None:
        return cfg.num_workers
    cores = cores_available()
    return cores if cores > 1 and cfg.population * num_envs >= 8 else 0


def auto_shards(cfg: ExperimentConfig) -> int:
    """Shard processes of a local run that names none (``--shards``): one per core when the environment
    workers are left to choose (``num_workers`` unset) and every shard keeps at least 2 members, else 1
    (a machine with one core, or a population too small to split, runs in one process). The same rule
    for every algorithm: a member's numbers do not depend on the shards, and the main process of an
    unsharded run is its serial part (stacked inference and the update, while the environment workers
    wait), so one process per core keeps every core busy: measured on 2 cores, the default PPO run used
    70-76% of them in one process and 92% with two shards, and two shards ran Figure 6's DDPG 1.94x and
    TD3 1.80x faster (docs/performance.md)."""
    if cfg.num_workers is not None:
        return 1
    cores = cores_available()
    return cores if cores > 1 and cfg.population >= 2 * cores else 1


def make_population(cfg: ExperimentConfig, seed: int, members: list[int] | None = None,
                    num_workers: int | None = None, device: str | None = None) -> Population:
    """A new population of ``cfg`` (its algorithm's population class: PPOPopulation, OffPolicyPopulation
    for ddpg/td3, ...; :mod:`assistrl.algorithms`) seeded with ``seed`` (a run uses
    :func:`~assistrl.run.folder.population_seed`).

    :param members: the ids of the members it holds (default: all of ``cfg.population``); a shard of
        the Ray executor holds a contiguous part
    :param num_workers: environment worker processes (default: ``cfg.num_workers``, whose None picks
        one per core when the population has enough environments)
    :param device: where its tensors live (default: ``cfg.device``, resolved on this machine; a GPU it
        does not have is a one-line ValueError)
    """
    acfg = cfg.algo_config()
    members = list(range(cfg.population)) if members is None else list(members)
    workers = auto_workers(cfg, acfg.num_envs) if num_workers is None else num_workers
    common: dict[str, Any] = dict(seed=seed, num_workers=workers, members=members, eval_episodes=cfg.eval_episodes,
                                  deterministic_eval=cfg.eval_deterministic, env_kwargs=cfg.env_kwargs,
                                  device=cfg.device if device is None else device)
    population: Population = cfg.algorithm.population_class()(cfg.env, len(members), acfg, **common)
    return population
