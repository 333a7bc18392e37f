"""Replay storage for a population: one stacked buffer, a slice per member, sampled per member.

Layout: every field is a tensor ``(P, N, C, ...)``: member, environment stream, position. All members
step in lockstep, so one write pointer serves them all, and each environment's transitions form a
contiguous (circular) stream, so an episode is a contiguous run of positions.

Sampling draws, for every member independently, ``batch`` (stream, position) pairs uniformly over the
filled part of *that member's* slice, so a member only ever learns from its own experience (or from
the experience it inherited with a cloned buffer, see ``exploit_copies_buffer``).

Hindsight relabelling ("future" strategy, as in Andrychowicz et al. 2017 and SB3's
``HerReplayBuffer``). A transition at step ``t`` of an episode gets as its new goal the *next achieved
goal* (the achieved goal after the step, field ``next_ag``) of a step ``t'`` drawn uniformly from
``t <= t' <= end``, where ``end`` is the last step of the episode that is stored. ``t' = t`` is
included: the transition's own next achieved goal, which makes it a success, is one of the
``end - t + 1`` equally likely choices (and the only one for the last stored step).

What "the stored episode" is, is the buffer's bookkeeping (fields ``ep_t`` and ``ep_len`` and, per
stream, ``run_len``):

* a stream's *running* episode is its last ``run_len`` writes (all ``C`` positions if it is longer
  than the stream: it has overwritten its own oldest steps); its end is the newest write, read at
  sampling time, so a running episode offers every step stored so far;
* an episode is *closed* when ``done`` marks its last step (termination or truncation), or when it is
  *cut*: the next step's ``obs`` is not the stored ``next_obs`` of the previous step of that stream
  (its environment was reset between the two without an episode end, e.g. by a trainer that resets
  its environments between iterations; the trainers here let episodes run on, and such an episode
  stays whole), a member's slice is replaced by another member's (PBT's exploit: the clone's
  environments do not continue the parent's episodes), or :meth:`ReplayBuffer.end_episodes` is
  called. A cut episode ends at its last stored step. Closing writes the episode's length into
  ``ep_len`` of each of its stored steps (``ep_t`` is the step's index in the episode, counted from
  the episode's first stored step);
* when the ring overwrites the oldest steps of an episode, its remaining steps keep valid
  bookkeeping: positions are overwritten in the order they were written, so every step after a
  stored one is still stored and still of the same episode. A future goal therefore never comes from
  another episode, and partly overwritten episodes need no invalidation (SB3 drops the rest of such
  an episode instead; here it stays usable).

Memory: with HER ``4 * (2 * obs_dim + act_dim + 2 + goal_dim) + 16`` bytes per transition (without,
``goal_dim = 0`` and no 16); for the default 16 members x 10^6 transitions on FetchReach (obs 13,
act 4, goal 3) that is 16 * 10^6 * 156 B = 2.5 GB if completely filled. The tensors are allocated
with ``torch.zeros``, whose pages the operating system only backs once written, so a run uses what
it fills (60 iterations x 1,000 steps is 6% of it). On a GPU (``device``) the whole buffer is allocated
in the GPU's memory at once.

Devices: the buffer lives on ``device``, with everything it computes; the indices it samples come from
the members' streams (drawn on CPU, ``rng.py``), ``compute_reward`` gets numpy arrays, and
:meth:`ReplayBuffer.state_dict` and :meth:`ReplayBuffer.member_state` return CPU copies.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from .device import cpu_copy, to_numpy
from .rng import MemberRNG

__all__ = ["ReplayBuffer"]


class ReplayBuffer:
    """Stacked replay storage ``(P, N, C)`` with optional hindsight-relabelling bookkeeping.

    :param population: members ``P``
    :param num_envs: environment streams per member ``N``
    :param capacity: transitions per member (split evenly over the streams)
    :param obs_dim: flattened observation length (for goal envs, ``concat(observation, goal)``)
    :param act_dim: action length
    :param goal_dim: goal length for goal-based environments (0: no hindsight bookkeeping)
    :param device: where the stored fields live (default CPU)
    """

    def __init__(self, population: int, num_envs: int, capacity: int, obs_dim: int, act_dim: int, goal_dim: int = 0,
                 device: str | torch.device = "cpu"):
        self.P, self.N = population, num_envs
        self.C = max(1, capacity // num_envs)
        self.device = dev = torch.device(device)
        shape = (population, num_envs, self.C)
        self.fields: dict[str, torch.Tensor] = {
            "obs": torch.zeros(*shape, obs_dim, device=dev),
            "next_obs": torch.zeros(*shape, obs_dim, device=dev),
            "action": torch.zeros(*shape, act_dim, device=dev),
            "reward": torch.zeros(shape, device=dev),
            "terminated": torch.zeros(shape, device=dev),
        }
        self.goal_dim = goal_dim
        if goal_dim:
            self.fields["next_ag"] = torch.zeros(*shape, goal_dim, device=dev)
            # index of this step in its episode (from the episode's first stored step)
            self.fields["ep_t"] = torch.zeros(shape, dtype=torch.long, device=dev)
            # steps of this step's episode once it is closed; 0 while it is running
            self.fields["ep_len"] = torch.zeros(shape, dtype=torch.long, device=dev)
            #: steps of each stream's running episode written so far (0: none running)
            self.run_len = torch.zeros(population, num_envs, dtype=torch.long, device=dev)
        self.ptr = 0
        self.size = 0

    # -- storing -----------------------------------------------------------------------------------
    def add(self, obs, next_obs, action, reward, terminated, done, next_ag=None) -> None:
        """Store one vector step: every argument is ``(P, N, ...)``; ``done`` marks episode ends.

        With hindsight bookkeeping, a stream whose ``obs`` differs from the ``next_obs`` stored for its
        previous step has had its running episode cut (see the module docstring): that episode is
        closed at its last stored step before this step starts a new one.
        """
        p = self.ptr
        f = self.fields
        f["obs"][:, :, p] = obs
        if self.goal_dim and self.size:
            # compare stored values (the dtype the buffer holds), before next_obs[p] is written
            prev = (p - 1) % self.C
            cut = (self.run_len > 0) & (f["obs"][:, :, p] != f["next_obs"][:, :, prev]).any(-1)
            self._close(cut)
        f["next_obs"][:, :, p] = next_obs
        f["action"][:, :, p] = action
        f["reward"][:, :, p] = reward
        f["terminated"][:, :, p] = terminated
        if self.goal_dim:
            f["next_ag"][:, :, p] = next_ag
            f["ep_t"][:, :, p] = self.run_len
            f["ep_len"][:, :, p] = 0
            self.run_len += 1
        self.ptr = (p + 1) % self.C
        self.size = min(self.size + 1, self.C)
        if self.goal_dim:
            self._close(torch.as_tensor(done, dtype=torch.bool, device=self.device))

    def end_episodes(self) -> None:
        """Close every running episode at its last stored step (its environments will not continue it)."""
        if self.goal_dim:
            self._close(self.run_len > 0)

    def _close(self, mask: torch.Tensor) -> None:
        """Close the running episodes of the streams in ``mask`` ``(P, N)``; each ends at the newest write.

        The episode of stream ``(m, j)`` is its last ``min(run_len, C)`` writes; all of them get
        ``ep_len = run_len``, in one vectorised write over every closed stream.
        """
        mask = mask & (self.run_len > 0)
        if not mask.any():
            return
        m, j = torch.nonzero(mask, as_tuple=True)
        n = self.run_len[m, j]
        stored = n.clamp(max=self.C)
        back = torch.arange(int(stored.max()), device=self.device)
        r, c = torch.nonzero(back.unsqueeze(0) < stored.unsqueeze(1), as_tuple=True)  # stream r, c steps back
        self.fields["ep_len"][m[r], j[r], (self.ptr - 1 - c) % self.C] = n[r]
        self.run_len[mask] = 0

    # -- sampling ----------------------------------------------------------------------------------
    def nbytes(self) -> int:
        """Bytes of all stored fields once completely filled (pages are backed as they fill)."""
        return sum(t.numel() * t.element_size() for t in self.fields.values())

    def sample(self, batch: int, rng: MemberRNG) -> tuple[torch.Tensor, torch.Tensor]:
        """``batch`` uniformly drawn (stream, position) indices per member, each ``(P, batch)``; member
        ``i``'s from its own stream of ``rng``."""
        env = rng.integers(self.N, batch)
        pos = rng.integers(self.size, batch)
        return env, pos

    def gather(self, name: str, env: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Field ``name`` at per-member indices ``(P, B)`` -> ``(P, B, ...)``."""
        t = self.fields[name]
        m = torch.arange(self.P, device=self.device).unsqueeze(1).expand_as(env)
        return t[m, env, pos]

    def future_steps(self, env: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Stored steps of the same episode after each indexed step ``(P, B)`` (0: the last stored one).

        For a step of a running episode that is the number of writes to its stream since (read now);
        for a closed one, ``ep_len - 1 - ep_t``.
        """
        m = torch.arange(self.P, device=self.device).unsqueeze(1).expand_as(env)
        after = (self.ptr - 1 - pos) % self.C  # writes to this stream after position pos
        running = after < self.run_len[m, env]
        closed = self.fields["ep_len"][m, env, pos] - 1 - self.fields["ep_t"][m, env, pos]
        return torch.where(running, after, closed)

    def her_batch(self, env: torch.Tensor, pos: torch.Tensor, relabel: torch.Tensor, rng: MemberRNG,
                  compute_reward: Callable[[np.ndarray, np.ndarray, Any], np.ndarray]) -> dict[str, torch.Tensor]:
        """A batch in which the ``relabel`` entries get a "future" goal of the same episode.

        The new goal is the next achieved goal of a step drawn uniformly from this step to the last
        stored step of its episode (module docstring); the reward is recomputed with the
        environment's ``compute_reward``.
        """
        obs = self.gather("obs", env, pos).clone()
        next_obs = self.gather("next_obs", env, pos).clone()
        reward = self.gather("reward", env, pos).clone()
        # drawn whether or not any entry is relabelled: a member's stream must not depend on the others
        u = rng.uniform(*env.shape[1:])
        if relabel.any():
            k = self.future_steps(env, pos)
            # 0 <= offset <= k, uniformly (u < 1; the minimum guards float rounding)
            offset = torch.minimum((u * (k + 1).float()).long(), k)
            goal = self.gather("next_ag", env, (pos + offset) % self.C)
            g = self.goal_dim
            obs[..., -g:] = torch.where(relabel.unsqueeze(-1), goal, obs[..., -g:])
            next_obs[..., -g:] = torch.where(relabel.unsqueeze(-1), goal, next_obs[..., -g:])
            next_ag = self.gather("next_ag", env, pos)
            new_r = torch.as_tensor(
                np.asarray(compute_reward(to_numpy(next_ag[relabel]), to_numpy(goal[relabel]), None), dtype=np.float32),
                device=self.device)
            reward[relabel] = new_r
        return {"obs": obs, "next_obs": next_obs, "reward": reward,
                "action": self.gather("action", env, pos), "terminated": self.gather("terminated", env, pos)}

    # -- member state ------------------------------------------------------------------------------
    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        """A CPU copy of member ``i``'s slice (and, with hindsight bookkeeping, its running-episode lengths)."""
        out = {k: cpu_copy(t[i, :, : self.size]) for k, t in self.fields.items()}
        if self.goal_dim:
            out["run_len"] = cpu_copy(self.run_len[i])
        return out

    def load_member_state(self, i: int, state: dict[str, torch.Tensor]) -> None:
        """Replace member ``i``'s slice with ``state`` (from :meth:`member_state`).

        The running episodes that come with it are closed: member ``i``'s environments do not continue
        them.
        """
        for k, t in self.fields.items():
            t[i, :, : self.size] = state[k][:, : self.size]
        if self.goal_dim:
            self.run_len[i] = state["run_len"]
            member = torch.zeros(self.P, self.N, dtype=torch.bool, device=self.device)
            member[i] = True
            self._close(member)

    def state_dict(self) -> dict:
        """CPU copies of the filled part of every field, and the write position."""
        out: dict[str, Any] = {k: cpu_copy(t[:, :, : self.size]) for k, t in self.fields.items()}
        out["ptr"], out["size"] = self.ptr, self.size
        if self.goal_dim:
            out["run_len"] = cpu_copy(self.run_len)
        return out

    def load_state_dict(self, state: dict) -> None:
        """The buffer of ``state`` (from :meth:`state_dict`, its tensors on any device), copied in."""
        self.ptr, self.size = int(state["ptr"]), int(state["size"])
        for k, t in self.fields.items():
            t[:, :, : self.size] = state[k]
        if self.goal_dim:
            # checkpoints written before run_len kept the same count as cur_t
            self.run_len.copy_(state["run_len"] if "run_len" in state else state["cur_t"])
