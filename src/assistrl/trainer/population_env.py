"""Environment stepping for a whole population, spread over the machine's cores.

``PopulationVecEnv`` holds ``P * N`` assisted environments (``N`` per member, member-major order:
environment ``k`` belongs to member ``k // N``) and steps them all at once. With ``num_workers > 0``
worker processes each own a contiguous shard of environments; actions and results travel through
shared memory (one ``multiprocessing`` shared buffer per array, written in place), and the pipes carry
only a one-word command and the few episode summaries that finished. ``num_workers = 0`` steps
everything in this process, for debugging and tests; both modes give identical results.

Why not Gymnasium's ``AsyncVectorEnv``: it runs one process per environment, and a population needs
64-256 environments on 2 cores; a shard per core keeps the process count at the core count.

The workers' side, and what an environment and an ended episode are, is :mod:`assistrl.trainer.vec_env`'s;
this module imports no torch either.

Episodes: with ``autoreset=True`` (training) an environment that ends is reset at once; the step's
``final_obs`` row holds the last observation of the ended episode (needed to bootstrap a
truncation), and the step returns the finished episodes' summaries. With ``autoreset=False``
(evaluation) ended environments stay ended and are no longer stepped.

Saving a running environment (``record=True``, the training environments). Box2D and MuJoCo state
cannot be pickled, but both simulators are deterministic, so an environment is saved as the recipe
that rebuilds it: the seed its current episode was reset with and the actions (and the alpha in force
at each) taken since. Every episode is reset with an explicit seed (the first with the seed given to
:meth:`PopulationVecEnv.reset`, the ``n``-th after it with one derived from that seed and ``n``), so
the recipe is complete. :meth:`PopulationVecEnv.get_state` returns the recipes and
:meth:`PopulationVecEnv.set_state` replays them, checking that the replay lands on the saved
observation. An episode then runs on across training iterations as in SB3, and a run resumed from a
checkpoint continues every episode exactly where it stood.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from .vec_env import (
    _PARENT_ENDS,
    _RUN_SIGNALS,
    EnvSpec,
    EpisodeSummary,
    _block,
    _unblock,
    _worker,
    _WorkerEnvs,
    obs_dim_of,
)

__all__ = ["PopulationVecEnv"]


class PopulationVecEnv:
    """``num_envs`` assisted environments stepped together, sharded over worker processes.

    :param spec: how to build one environment
    :param num_envs: total number of environments (members x environments per member)
    :param num_workers: worker processes (0: step in this process); at most ``num_envs``
    :param autoreset: reset ended environments at once (training) or leave them ended (evaluation)
    :param start_method: multiprocessing start method for the workers (default: fork where available)
    :param record: keep each running episode's recipe so that :meth:`get_state` can save it
    :param executed: keep each step's executed action in ``bufs["executed"]`` (continuous actions only):
        ``info["executed_action"]`` of an assist that acts through the action (after the assist and the
        clip to the action space), else the action itself, clipped
    """

    def __init__(self, spec: EnvSpec, num_envs: int, num_workers: int = 0, autoreset: bool = True,
                 start_method: str | None = None, record: bool = False, executed: bool = False):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.spec = spec
        self.num_envs = num_envs
        self.autoreset = autoreset
        self.record = record
        probe = spec.build()
        obs_space: Any = probe.observation_space  # gymnasium types a space's shape as optional
        act_space: Any = probe.action_space
        self.observation_space = obs_space
        self.action_space = act_space
        self.goal_based = isinstance(probe.observation_space, gym.spaces.Dict)
        self._compute_reward = getattr(probe.unwrapped, "compute_reward", None)
        probe.close()
        self.obs_dim = obs_dim_of(self.observation_space)
        self.discrete = isinstance(self.action_space, gym.spaces.Discrete)
        self.act_dim = 1 if self.discrete else int(np.prod(act_space.shape))
        layout = {
            "obs": (np.float32, (num_envs, self.obs_dim)),
            "final_obs": (np.float32, (num_envs, self.obs_dim)),
            "actions": (np.int64 if self.discrete else np.float64, (num_envs, self.act_dim)),
            "rew": (np.float64, (num_envs,)),
            "term": (np.bool_, (num_envs,)),
            "trunc": (np.bool_, (num_envs,)),
        }
        if executed and not self.discrete:  # each step's executed action (info["executed_action"])
            layout["executed"] = (np.float64, (num_envs, self.act_dim))
        if self.goal_based:
            self.goal_dim = int(np.prod(obs_space["desired_goal"].shape))
            layout["ag"] = (np.float32, (num_envs, self.goal_dim))
            layout["final_ag"] = (np.float32, (num_envs, self.goal_dim))
        else:
            self.goal_dim = 0
        self.num_workers = max(0, min(int(num_workers), num_envs))
        self._procs: list = []
        self._conns: list = []
        if self.num_workers == 0:
            self.bufs = {k: np.zeros(shape, dtype=dt) for k, (dt, shape) in layout.items()}
            self._shards = [_WorkerEnvs(spec, range(num_envs), self.bufs, record=record)]
        else:
            # fork (Linux) starts workers in milliseconds and needs no __main__ guard in user scripts;
            # the workers never use torch, so forking after torch has started threads is safe here.
            if start_method is None:
                start_method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            ctx: Any = mp.get_context(start_method)
            shared = {}
            self.bufs = {}
            for k, (dt, shape) in layout.items():
                raw = ctx.RawArray("b", int(np.prod(shape)) * np.dtype(dt).itemsize)
                shared[k] = (raw, dt, shape)
                self.bufs[k] = np.frombuffer(raw, dtype=dt).reshape(shape)
            bounds = np.linspace(0, num_envs, self.num_workers + 1).astype(int)
            self._ranges = [range(bounds[w], bounds[w + 1]) for w in range(self.num_workers)]
            for r in self._ranges:
                parent, child = ctx.Pipe()
                # a forked child inherits every pipe end this process holds: it closes the parent's
                # ends (this worker's, the earlier workers', other vector envs'), so none outlives this process
                _PARENT_ENDS.add(parent)
                inherited = [c.fileno() for c in list(_PARENT_ENDS) if not c.closed] if start_method == "fork" else []
                p = ctx.Process(target=_worker, args=(spec, r, shared, child, record, os.getpid(), inherited),
                                daemon=True)
                # SIGINT and SIGTERM wait while the worker starts: it must not run this process's handlers
                blocked = _block(_RUN_SIGNALS)
                try:
                    p.start()
                finally:
                    _unblock(blocked)
                child.close()
                self._procs.append(p)
                self._conns.append(parent)
            for c in self._conns:
                try:
                    self._check(c.recv())
                except EOFError:
                    self.close()
                    raise RuntimeError("an environment worker exited during start-up "
                                       "(see its traceback above)") from None
            self._shards = []

    # -- plumbing ----------------------------------------------------------------------------------
    @staticmethod
    def _check(reply):
        status, payload = reply
        if status != "ok":
            raise RuntimeError(f"environment worker failed:\n{payload}")
        return payload

    def _broadcast(self, cmd: str, per_worker_args: list) -> list:
        try:
            for c, a in zip(self._conns, per_worker_args):
                c.send_bytes(pickle.dumps((cmd, a), protocol=pickle.HIGHEST_PROTOCOL))
            return [self._check(c.recv()) for c in self._conns]
        except (EOFError, BrokenPipeError, ConnectionResetError):
            raise RuntimeError(f"an environment worker died while running {cmd!r}") from None

    # -- API ---------------------------------------------------------------------------------------
    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        """Reset every environment with its own seed; returns the observations ``(num_envs, obs_dim)``."""
        seeds = [int(s) for s in seeds]
        if len(seeds) != self.num_envs:
            raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
        if self.num_workers == 0:
            self._shards[0].reset(seeds)
        else:
            self._broadcast("reset", [seeds[r.start:r.stop] for r in self._ranges])
        return self.bufs["obs"]

    def get_state(self) -> list[dict]:
        """Every environment's recipe (seed, actions and alphas since its episode's reset, return and
        length so far), in environment order; needs ``record=True``. See the module docstring."""
        if self.num_workers == 0:
            return self._shards[0].get_state()
        out: list[dict] = []
        for part in self._broadcast("get_state", [None] * self.num_workers):
            out.extend(part)
        return out

    def set_state(self, states: Sequence[dict]) -> np.ndarray:
        """Rebuild every environment from :meth:`get_state`'s recipes; returns the observations."""
        if len(states) != self.num_envs:
            raise ValueError(f"need {self.num_envs} environment states, got {len(states)}")
        if self.num_workers == 0:
            self._shards[0].set_state(states)
        else:
            self._broadcast("set_state", [list(states[r.start:r.stop]) for r in self._ranges])
        return self.bufs["obs"]

    def set_alphas(self, alphas: Sequence[float] | np.ndarray) -> None:
        """Set each environment's alpha (validated by the assist wrapper)."""
        alphas = [float(a) for a in alphas]
        if len(alphas) != self.num_envs:
            raise ValueError(f"need {self.num_envs} alphas, got {len(alphas)}")
        if self.num_workers == 0:
            self._shards[0].set_alpha(alphas)
        else:
            self._broadcast("alpha", [alphas[r.start:r.stop] for r in self._ranges])

    def step(self, actions: np.ndarray) -> list[EpisodeSummary]:
        """Step every environment with ``actions`` (``(num_envs,)`` ints or ``(num_envs, act_dim)``).

        Results are in :attr:`bufs`: ``obs`` (after autoreset), ``rew``, ``term``, ``trunc`` and
        ``final_obs`` (valid where ``term | trunc``). Returns the episodes that finished.
        """
        self.bufs["actions"][:] = np.asarray(actions).reshape(self.num_envs, self.act_dim)
        if self.num_workers == 0:
            return self._shards[0].step(self.autoreset)
        try:
            for c in self._conns:
                c.send_bytes(bytes([int(self.autoreset)]))
            out: list[EpisodeSummary] = []
            for c in self._conns:
                out.extend(self._episodes(c.recv_bytes()))
        except (EOFError, BrokenPipeError, ConnectionResetError):
            raise RuntimeError("an environment worker died while running 'step'") from None
        return out

    @staticmethod
    def _episodes(reply: bytes) -> list[EpisodeSummary]:
        """A worker's reply to a step: empty (no episode ended), the pickled episodes, or an error."""
        if not reply:
            return []
        if reply[:1] == b"E":
            raise RuntimeError(f"environment worker failed:\n{reply[1:].decode()}")
        return pickle.loads(reply)

    # -- split stepping: overlap the policy's work with the workers' ---------------------------------
    def set_groups(self, group_of: Sequence[int]) -> None:
        """Partition the environments into groups that can be stepped one after the other.

        With two groups, the caller computes group B's actions while the workers step group A
        (:meth:`step_async` / :meth:`step_wait`), so neither the cores nor the policy wait. Each group
        should have environments on every worker (e.g. half of each member's environments).
        """
        groups = np.asarray(group_of, dtype=np.int64)
        if groups.shape != (self.num_envs,):
            raise ValueError(f"need a group for each of the {self.num_envs} environments")
        self.groups = [np.flatnonzero(groups == g) for g in range(int(groups.max()) + 1)]
        ranges = self._ranges if self.num_workers else [range(self.num_envs)]
        self._local: list[list[list[Any]]] = [[[k - r.start for k in idx if r.start <= k < r.stop] for r in ranges]
                                              for idx in self.groups]
        self._pending: list[int] = []
        self._inproc_pending: list[int] = []
        if self.num_workers:  # each worker keeps its part of every group: a step then names the group only
            self._broadcast("groups", [[self._local[g][w] for g in range(len(self.groups))]
                                       for w in range(self.num_workers)])

    def step_async(self, group: int, actions: np.ndarray) -> None:
        """Start stepping the environments of ``group`` with ``actions`` (one row per env of the group)."""
        idx = self.groups[group]
        self.bufs["actions"][idx] = np.asarray(actions).reshape(len(idx), self.act_dim)
        if self.num_workers == 0:  # stepped in step_wait, so that the caller's clock counts it as stepping
            self._inproc_pending.append(group)
            return
        msg = bytes([int(self.autoreset), group])
        try:
            for c in self._conns:
                c.send_bytes(msg)
        except (BrokenPipeError, ConnectionResetError):
            raise RuntimeError("an environment worker died while running 'step'") from None
        self._pending.append(group)

    def step_wait(self, group: int) -> list[EpisodeSummary]:
        """Wait for the step of ``group`` started by :meth:`step_async`; returns its finished episodes.

        Groups must be waited for in the order they were started.
        """
        if self.num_workers == 0:
            if not self._inproc_pending or self._inproc_pending[0] != group:
                raise RuntimeError(f"step_wait({group}) out of order: pending groups {self._inproc_pending}")
            self._inproc_pending.pop(0)
            return self._shards[0].step(self.autoreset, self._local[group][0])
        if not self._pending or self._pending[0] != group:
            raise RuntimeError(f"step_wait({group}) out of order: pending groups {self._pending}")
        self._pending.pop(0)
        out: list[EpisodeSummary] = []
        try:
            for c in self._conns:
                out.extend(self._episodes(c.recv_bytes()))
        except (EOFError, ConnectionResetError):
            raise RuntimeError("an environment worker died while running 'step'") from None
        return out

    def close(self) -> None:
        if self.num_workers == 0:
            for s in self._shards:
                s.close()
            self._shards = []
            return
        for c in self._conns:
            try:
                c.send_bytes(pickle.dumps(("close", None)))
                c.recv()
            except (BrokenPipeError, EOFError, OSError):
                pass
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()  # a worker ignores SIGTERM (see _die_with_parent)
                p.join(timeout=5)
        for c in self._conns:
            c.close()
        self._procs, self._conns = [], []

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
