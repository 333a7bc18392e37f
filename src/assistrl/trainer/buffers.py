"""Replay storage for a population: one stacked buffer, a slice per member, sampled per member.

Layout: every field is a tensor ``(P, N, C, ...)``: member, environment stream, position. All members
step in lockstep, so one write pointer serves them all, and each environment's transitions form a
contiguous (circular) stream, so an episode is a contiguous run of positions. That is what hindsight
relabelling needs: for a transition at position ``t`` of an episode, the "future" goals are the
achieved goals at positions ``t .. end`` of the same run.

Sampling draws, for every member independently, ``batch`` (stream, position) pairs uniformly over the
filled part of *that member's* slice, so a member only ever learns from its own experience (or from
the experience it inherited with a cloned buffer, see ``exploit_copies_buffer``).

Memory: ``P * buffer_size * (2 * obs_dim + act_dim + 2 + 3 * goal_dim + 3)`` values of 4 bytes; for the
default 16 members x 10^6 transitions on FetchReach (obs 13, act 4, goal 3) that is 16 * 10^6 * 48 *
4 B = 3.1 GB if completely filled. The tensors are allocated with ``torch.zeros``, whose pages the
operating system only backs once written, so a run uses what it fills (60 iterations x 1,000 steps
is 6% of it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

__all__ = ["ReplayBuffer"]


class ReplayBuffer:
    """Stacked replay storage ``(P, N, C)`` with optional hindsight-relabelling bookkeeping.

    :param population: members ``P``
    :param num_envs: environment streams per member ``N``
    :param capacity: transitions per member (split evenly over the streams)
    :param obs_dim: flattened observation length (for goal envs, ``concat(observation, goal)``)
    :param act_dim: action length
    :param goal_dim: goal length for goal-based environments (0: no hindsight bookkeeping)
    """

    def __init__(self, population: int, num_envs: int, capacity: int, obs_dim: int, act_dim: int, goal_dim: int = 0):
        self.P, self.N = population, num_envs
        self.C = max(1, capacity // num_envs)
        shape = (population, num_envs, self.C)
        self.fields: dict[str, torch.Tensor] = {
            "obs": torch.zeros(*shape, obs_dim),
            "next_obs": torch.zeros(*shape, obs_dim),
            "action": torch.zeros(*shape, act_dim),
            "reward": torch.zeros(shape),
            "terminated": torch.zeros(shape),
        }
        self.goal_dim = goal_dim
        if goal_dim:
            self.fields["next_ag"] = torch.zeros(*shape, goal_dim)
            self.fields["ep_start"] = torch.zeros(shape, dtype=torch.long)  # position of the episode's first step
            self.fields["ep_t"] = torch.zeros(shape, dtype=torch.long)  # index of this step in its episode
            self.fields["ep_len"] = torch.zeros(shape, dtype=torch.long)  # steps of the episode stored so far
            self._cur_start = torch.zeros(population, num_envs, dtype=torch.long)
            self._cur_t = torch.zeros(population, num_envs, dtype=torch.long)
        self.ptr = 0
        self.size = 0

    def start_episodes(self) -> None:
        """Every stream starts a new episode at the next write (environments were reset)."""
        if self.goal_dim:
            self._cur_start.fill_(self.ptr)
            self._cur_t.zero_()

    def add(self, obs, next_obs, action, reward, terminated, done, next_ag=None) -> None:
        """Store one vector step: every argument is ``(P, N, ...)``; ``done`` marks episode ends."""
        p = self.ptr
        f = self.fields
        f["obs"][:, :, p] = obs
        f["next_obs"][:, :, p] = next_obs
        f["action"][:, :, p] = action
        f["reward"][:, :, p] = reward
        f["terminated"][:, :, p] = terminated
        if self.goal_dim:
            f["next_ag"][:, :, p] = next_ag
            f["ep_start"][:, :, p] = self._cur_start
            f["ep_t"][:, :, p] = self._cur_t
            length = self._cur_t + 1
            # every stored step of a running episode knows how far the episode has got
            f["ep_len"][:, :, p] = length
            ended = torch.nonzero(done, as_tuple=False)
            for m, j in ended.tolist():
                start, n = int(self._cur_start[m, j]), int(length[m, j])
                idx = (start + torch.arange(n)) % self.C
                f["ep_len"][m, j, idx] = n
            self._cur_t += 1
            self._cur_t[done] = 0
            self._cur_start[done] = (p + 1) % self.C
        self.ptr = (p + 1) % self.C
        self.size = min(self.size + 1, self.C)

    def sample(self, batch: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """``batch`` uniformly drawn (stream, position) indices per member, each ``(P, batch)``."""
        env = torch.randint(0, self.N, (self.P, batch), generator=generator)
        pos = torch.randint(0, self.size, (self.P, batch), generator=generator)
        return env, pos

    def gather(self, name: str, env: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Field ``name`` at per-member indices ``(P, B)`` -> ``(P, B, ...)``."""
        t = self.fields[name]
        m = torch.arange(self.P).unsqueeze(1).expand_as(env)
        return t[m, env, pos]

    def her_batch(self, env: torch.Tensor, pos: torch.Tensor, relabel: torch.Tensor, generator: torch.Generator,
                  compute_reward: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> dict[str, torch.Tensor]:
        """A batch in which the ``relabel`` entries get a "future" goal of the same episode.

        The new goal is the achieved goal of a step drawn uniformly from this step to the last stored
        step of its episode; the reward is recomputed with the environment's ``compute_reward``.
        """
        obs = self.gather("obs", env, pos).clone()
        next_obs = self.gather("next_obs", env, pos).clone()
        reward = self.gather("reward", env, pos).clone()
        if relabel.any():
            start = self.gather("ep_start", env, pos)
            t = self.gather("ep_t", env, pos)
            length = self.gather("ep_len", env, pos)
            u = torch.rand(env.shape, generator=generator)
            # t <= future_t <= length - 1, uniformly (u < 1; the minimum guards float rounding)
            future_t = torch.minimum(t + (u * (length - t).float()).long(), length - 1)
            future_pos = (start + future_t) % self.C
            goal = self.gather("next_ag", env, future_pos)
            g = self.goal_dim
            obs[..., -g:] = torch.where(relabel.unsqueeze(-1), goal, obs[..., -g:])
            next_obs[..., -g:] = torch.where(relabel.unsqueeze(-1), goal, next_obs[..., -g:])
            next_ag = self.gather("next_ag", env, pos)
            new_r = torch.as_tensor(
                np.asarray(compute_reward(next_ag[relabel].numpy(), goal[relabel].numpy(), None), dtype=np.float32))
            reward[relabel] = new_r
        return {"obs": obs, "next_obs": next_obs, "reward": reward,
                "action": self.gather("action", env, pos), "terminated": self.gather("terminated", env, pos)}

    # -- member state ------------------------------------------------------------------------------
    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        return {k: t[i, :, : self.size].clone() for k, t in self.fields.items()}

    def load_member_state(self, i: int, state: dict[str, torch.Tensor]) -> None:
        for k, t in self.fields.items():
            t[i, :, : self.size] = state[k][:, : self.size]

    def state_dict(self) -> dict:
        out = {k: t[:, :, : self.size].clone() for k, t in self.fields.items()}
        out["ptr"], out["size"] = self.ptr, self.size
        if self.goal_dim:
            out["cur_start"], out["cur_t"] = self._cur_start.clone(), self._cur_t.clone()
        return out

    def load_state_dict(self, state: dict) -> None:
        self.ptr, self.size = int(state["ptr"]), int(state["size"])
        for k, t in self.fields.items():
            t[:, :, : self.size] = state[k]
        if self.goal_dim:
            self._cur_start.copy_(state["cur_start"])
            self._cur_t.copy_(state["cur_t"])
