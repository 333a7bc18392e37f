"""A base for an on-policy algorithm whose subclass writes only what is its own: the action and the update.

:class:`OnPolicyPopulation` runs the rollout of :meth:`Population._rollout_and_update`: it steps the
``P x N`` environments for ``config.steps_per_iteration // N`` vector steps, asking the subclass for
the members' actions (:meth:`OnPolicyPopulation.rollout_actions`), advances ``env_steps``, keeps
every step in a :class:`Rollout` and hands it to the subclass's :meth:`OnPolicyPopulation.update`,
whose returned diagnostics become the iteration's ``metrics``. A subclass writes ``rollout_actions``,
``update``, ``act`` (evaluation, with ``deterministic=True``) and ``_member_tensors``; the rest of the
population's contract (docs/extending.md) is the base's. PPO keeps its own rollout (it bootstraps
values at truncations and steps half of each member's environments while it acts for the other half,
``trainer/ppo.py``); this base is the short route for an algorithm of one's own.

A population whose algorithm does not see a jump-start guide's steps (``sees_guide_steps = False``, as
PPO) runs them hidden inside each reset however it is given its environment: an id, or an
:class:`~assistrl.trainer.vec_env.EnvSpec` (:func:`learner_spec`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .base import Population
from .vec_env import EnvSpec, EpisodeSummary

__all__ = ["OnPolicyPopulation", "Rollout", "learner_spec"]


def learner_spec(env: str | EnvSpec, sees_guide_steps: bool) -> str | EnvSpec:
    """``env`` as a learner runs it: an :class:`EnvSpec` given to a learner that does not see a jump-start
    guide's steps (``sees_guide_steps`` False) with ``hide_guide=True``, so that they run inside each reset
    as they do for an environment id (:class:`~assistrl.trainer.base.Population` builds its spec so);
    anything else as it is.

    >>> learner_spec(EnvSpec("FetchPush-v4", (("mode", "jumpstart"),)), sees_guide_steps=False).hide_guide
    True
    """
    if isinstance(env, EnvSpec) and not sees_guide_steps and not env.hide_guide:
        return replace(env, hide_guide=True)
    return env


@dataclass
class Rollout:
    """One iteration's steps of every member, ``T`` vector steps of ``N`` environments each.

    :param obs: ``(T, P, N, obs_dim)`` float32, the observation each action was chosen from
    :param actions: ``(T, P, N)`` ints or ``(T, P, N, act_dim)`` floats, the actions the learner chose
    :param rewards: ``(T, P, N)`` float64
    :param terminated: ``(T, P, N)`` bools: the episode ended in a terminal state at that step
    :param truncated: ``(T, P, N)`` bools: the episode was cut by its time limit at that step
    :param extras: whatever :meth:`OnPolicyPopulation.rollout_actions` returned beside each step's actions
        (log-probabilities, values), one entry per step
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    extras: list[Any]


class OnPolicyPopulation(Population):
    """``P`` members of an on-policy algorithm whose subclass writes the action and the update (see the
    module docstring). The subclass's options model must have ``steps_per_iteration`` (a multiple of
    ``num_envs``); the subclass sets ``self.config`` before or after calling ``__init__``."""

    config: Any

    def __init__(self, env: str | EnvSpec, *args: Any, **kwargs: Any):
        super().__init__(learner_spec(env, self.sees_guide_steps), *args, **kwargs)

    def rollout_actions(self, obs: np.ndarray) -> tuple[np.ndarray, Any]:
        """The members' training actions for ``obs`` (``(P, N, obs_dim)``): ``(actions, extras)``, the
        actions ``(P, N)`` or ``(P, N, act_dim)`` drawn from the members' own streams (``self.rng``) and
        anything the update will need of this step (kept in :attr:`Rollout.extras`)."""
        raise NotImplementedError

    def update(self, rollout: Rollout) -> dict[str, np.ndarray]:
        """Learn from ``rollout``; return the iteration's diagnostics, one array of ``P`` values per name of
        the algorithm's ``metrics``."""
        raise NotImplementedError

    def _rollout_and_update(self, obs: np.ndarray) -> list[EpisodeSummary]:
        P, N, D = self.P, self.N, self.obs_dim
        T = int(self.config.steps_per_iteration) // N
        bufs = self.venv.bufs
        obs_t = np.zeros((T, P, N, D), dtype=np.float32)
        rew = np.zeros((T, P, N), dtype=np.float64)
        term = np.zeros((T, P, N), dtype=bool)
        trunc = np.zeros((T, P, N), dtype=bool)
        actions: list[np.ndarray] = []
        extras: list[Any] = []
        episodes: list[EpisodeSummary] = []
        for t in range(T):
            obs_t[t] = np.asarray(obs).reshape(P, N, D)
            a, extra = self.rollout_actions(obs_t[t])
            a = np.asarray(a)
            actions.append(a.copy())
            extras.append(extra)
            episodes += self.venv.step(a.reshape(P * N, *a.shape[2:]))
            rew[t] = bufs["rew"].reshape(P, N)
            term[t] = bufs["term"].reshape(P, N)
            trunc[t] = bufs["trunc"].reshape(P, N)
            self.env_steps += N
        self.metrics = dict(self.update(Rollout(obs_t, np.stack(actions), rew, term, trunc, extras)))
        return episodes
