"""The environments of a population, one shard at a time: what a worker process runs.

:class:`~assistrl.trainer.population_env.PopulationVecEnv` spreads a population's ``P * N`` environments
over worker processes; each worker (:func:`_worker`) builds its shard of environments from their
:class:`EnvSpec` and steps them (``_WorkerEnvs``), writing observations, rewards and flags into shared
memory and replying with the :class:`EpisodeSummary` of each episode that ended. With
``num_workers = 0`` the same ``_WorkerEnvs`` steps every environment in the parent process. A worker
ignores the run's signals and ends with its parent (:func:`_die_with_parent`).

This module must not import torch: spawned workers import it, and they only need the environments.

Observations are flattened to ``float32`` vectors (:func:`flatten_obs`). Goal-based environments (Dict
observations with ``observation`` and ``desired_goal``) are flattened as ``concat(observation,
desired_goal)``, and their ``achieved_goal`` is kept in buffers of its own (``ag``, ``final_ag``) for
hindsight relabelling.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import traceback
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["EnvSpec", "EpisodeSummary", "flatten_obs", "obs_dim_of"]


@dataclass(frozen=True)
class EnvSpec:
    """How to build one environment: ``assistrl.make(env_id, alpha=0, **kwargs)`` (picklable)."""

    env_id: str
    kwargs: tuple[tuple[str, Any], ...] = ()
    #: modules to import in each worker before building (e.g. one that registers a user assist)
    imports: tuple[str, ...] = ()
    #: a learner that must not see a guide's steps (PPO): under ``mode="jumpstart"`` they run inside each
    #: reset (``AssistWrapper.hide_guide``)
    hide_guide: bool = False

    def build(self) -> gym.Env:
        import importlib

        for name in self.imports:
            importlib.import_module(name)
        from ..assist import make

        env = make(self.env_id, alpha=0.0, **dict(self.kwargs))
        if self.hide_guide:
            env.hide_guide = True
        return env


@dataclass
class EpisodeSummary:
    env_index: int
    ret: float
    length: int
    success: float  # NaN where the environment reports no success
    #: the assist's stage at the episode's end (``info["stage"]``, FetchPush); NaN where it reports none
    stage: float = float("nan")
    #: a goal environment's distance between achieved and desired goal at the episode's end (the norm
    #: gymnasium-robotics compares with its threshold); NaN for another environment
    distance: float = float("nan")
    #: under a jump-start guide: whether the task was already solved when the guide handed over
    #: (``info["handover_solved"]``; 0 without a guide)
    handover_solved: float = 0.0
    #: the steps of the episode the guide took, seen by the learner or hidden in its reset
    guide_steps: int = 0
    #: the guide's steps and rewards of the episode that :attr:`ret` and :attr:`length` leave out (a hidden
    #: jump-start's, run inside the reset)
    hidden_steps: int = 0
    hidden_return: float = 0.0
    #: whether the learner took any step of the episode (False: the guide ran it to its end)
    learner: bool = True


def obs_dim_of(space: gym.Space) -> int:
    """Length of the flattened observation."""
    s: Any = space  # gymnasium types a space's shape as optional
    if isinstance(space, gym.spaces.Dict):
        return int(np.prod(s["observation"].shape) + np.prod(s["desired_goal"].shape))
    return int(np.prod(s.shape))


def flatten_obs(obs: Any) -> np.ndarray:
    """A float32 vector; Dict goal observations become ``concat(observation, desired_goal)``."""
    if isinstance(obs, dict):
        return np.concatenate([np.ravel(obs["observation"]), np.ravel(obs["desired_goal"])]).astype(np.float32)
    return np.asarray(obs, dtype=np.float32).ravel()


def _success(info: dict) -> float:
    s = info.get("is_success")
    return float(s) if s is not None else float("nan")


def _stage(info: dict) -> float:
    s = info.get("stage")
    return float(s) if s is not None else float("nan")


def goal_distance(obs: Any) -> float:
    """``||achieved_goal - desired_goal||`` of a goal observation; NaN for any other observation."""
    if not isinstance(obs, dict) or "achieved_goal" not in obs or "desired_goal" not in obs:
        return float("nan")
    diff = np.asarray(obs["achieved_goal"], dtype=np.float64) - np.asarray(obs["desired_goal"], dtype=np.float64)
    return float(np.linalg.norm(diff))


def episode_seed(base: int, n: int) -> int:
    """Seed of the ``n``-th episode after the one reset with ``base`` (``n = 0``: ``base`` itself)."""
    if n == 0:
        return int(base)
    return int(np.random.SeedSequence([int(base), int(n)]).generate_state(1, dtype=np.uint32)[0] % (2**31 - 1))


class _WorkerEnvs:
    """The environments of one worker (or of the in-process mode) and the logic to step them."""

    def __init__(self, spec: EnvSpec, indices: range, bufs: dict[str, np.ndarray], record: bool = False):
        #: the environments (AssistWrapper: ``alpha`` is an attribute of each)
        self.envs: list[Any] = [spec.build() for _ in indices]
        #: keep each running episode's recipe (seed, actions, alphas) so that it can be saved
        self.record = record
        n = len(indices)
        self.base_seed = np.zeros(n, dtype=np.int64)
        self.episode_no = np.zeros(n, dtype=np.int64)
        self.log_actions: list[list] = [[] for _ in range(n)]
        self.log_alphas: list[list[float]] = [[] for _ in range(n)]
        # the alpha in force at each running episode's reset (a hidden jump-start guide acts inside it)
        self.log_reset_alpha: list[float] = [0.0] * n
        self.executed = "executed" in bufs
        self.goal_based = "ag" in bufs
        self.indices = indices
        self.bufs = bufs
        # each environment's running return and length, and whether it has ended (evaluation), as Python lists:
        # :meth:`step` reads and writes them once per environment step
        self.ret: list[float] = [0.0] * n
        self.len: list[int] = [0] * n
        self.done: list[bool] = [False] * n
        # each running episode's guide: its steps the learner saw, and the part a hidden jump-start ran inside
        # the reset, ``(steps, return)``; the episodes a hidden guide ended before its hand-over, reported
        # with the next step's finished episodes
        self.seen_guide: list[int] = [0] * n
        self.hidden: list[tuple[int, float]] = [(0, 0.0)] * n
        self.guide_ended: list[EpisodeSummary] = []
        self.discrete = isinstance(self.envs[0].action_space, gym.spaces.Discrete)
        space = self.envs[0].action_space
        self.low: Any = None if self.discrete else space.low.astype(np.float64)
        self.high: Any = None if self.discrete else space.high.astype(np.float64)
        self.act_dtype = space.dtype

    def set_alpha(self, alphas: Sequence[float]) -> None:
        for env, a in zip(self.envs, alphas):
            env.alpha = a

    def _note_reset(self, j: int, info: dict, report: bool = True) -> None:
        """Keep what environment ``j``'s reset ran of its guide (``info`` of :meth:`AssistWrapper.reset`); the
        episodes its guide ended are reported unless ``report`` is False (a replay of a saved episode)."""
        self.seen_guide[j] = 0
        self.hidden[j] = (int(info.get("hidden_steps", 0)), float(info.get("hidden_return", 0.0)))
        if report:
            for ret, length, success in info.get("guide_episodes", ()):
                self.guide_ended.append(EpisodeSummary(self.indices[j], 0.0, 0, success, handover_solved=success,
                                                       guide_steps=length, hidden_steps=length, hidden_return=ret,
                                                       learner=False))

    def _summary(self, j: int, k: int, info: dict, obs: Any) -> EpisodeSummary:
        """The episode environment ``j`` (buffer row ``k``) has just ended."""
        hidden_steps, hidden_return = self.hidden[j]
        guide = self.seen_guide[j] + hidden_steps
        return EpisodeSummary(k, float(self.ret[j]), int(self.len[j]), _success(info), _stage(info), goal_distance(obs),
                              float(bool(info.get("handover_solved", False))), guide, hidden_steps, hidden_return,
                              self.len[j] > self.seen_guide[j])

    def reset(self, seeds: Sequence[int]) -> None:
        obs_buf = self.bufs["obs"]
        for j, (env, seed) in enumerate(zip(self.envs, seeds)):
            self.log_reset_alpha[j] = float(env.alpha)
            obs, info = env.reset(seed=int(seed))
            self._note_reset(j, info)
            obs_buf[self.indices[j]] = flatten_obs(obs)
            if self.goal_based:
                self.bufs["ag"][self.indices[j]] = obs["achieved_goal"]
            self.base_seed[j] = int(seed)
            self.episode_no[j] = 0
            self.log_actions[j] = []
            self.log_alphas[j] = []
        self.ret = [0.0] * len(self.envs)
        self.len = [0] * len(self.envs)
        self.done = [False] * len(self.envs)

    def get_state(self) -> list[dict]:
        """Each environment's recipe: ``base_seed``, ``episode_no``, ``actions``, ``alphas``, ``ret``, ``len``."""
        if not self.record:
            raise RuntimeError("these environments do not record their episodes (record=False)")
        out = []
        for j in range(len(self.envs)):
            acts = self.log_actions[j]
            actions: np.ndarray
            if self.discrete:
                actions = np.asarray(acts, dtype=np.int64).reshape(len(acts))
            else:  # (steps, act_dim), also for an episode that has just been reset (0 steps)
                actions = np.asarray(acts, dtype=np.float64).reshape(len(acts), len(self.low))
            out.append({"base_seed": int(self.base_seed[j]), "episode_no": int(self.episode_no[j]),
                        "actions": actions, "alphas": np.asarray(self.log_alphas[j], dtype=np.float64),
                        "ret": float(self.ret[j]), "len": int(self.len[j]),
                        "reset_alpha": float(self.log_reset_alpha[j])})
        return out

    def set_state(self, states: Sequence[dict]) -> None:
        """Rebuild each environment from its recipe (:meth:`get_state`) by resetting and replaying."""
        for j, (env, st) in enumerate(zip(self.envs, states)):
            base, n = int(st["base_seed"]), int(st["episode_no"])
            alpha_now = env.alpha
            # the episode's reset under the alpha it had (a state saved before this was kept: the current one)
            env.alpha = float(st.get("reset_alpha", alpha_now))
            self.log_reset_alpha[j] = float(env.alpha)
            obs, info = env.reset(seed=episode_seed(base, n))
            self._note_reset(j, info, report=False)  # its guide's ended episodes were reported before the save
            actions = np.asarray(st["actions"])
            alphas = np.asarray(st["alphas"], dtype=np.float64)
            for a, al in zip(actions, alphas):
                env.alpha = float(al)
                action = int(a) if self.discrete else np.asarray(a).astype(self.act_dtype)
                obs, _, term, trunc, info = env.step(action)
                self.seen_guide[j] += bool(info.get("guided", False))
                if term or trunc:
                    raise RuntimeError(f"environment {self.indices[j]}: the saved episode ended during its replay "
                                       "(the environment is not deterministic)")
            env.alpha = alpha_now
            self.base_seed[j], self.episode_no[j] = base, n
            self.log_actions[j] = list(actions)
            self.log_alphas[j] = [float(x) for x in alphas]
            self.ret[j] = float(st["ret"])
            self.len[j] = int(st["len"])
            self.done[j] = False
            self.bufs["obs"][self.indices[j]] = flatten_obs(obs)
            if self.goal_based:
                self.bufs["ag"][self.indices[j]] = obs["achieved_goal"]

    def step(self, autoreset: bool, group: Sequence[int] | None = None) -> list[EpisodeSummary]:
        """Step this shard's environments, or only those at local positions ``group``.

        The loop runs once per environment step, so it keeps to Python objects: the running returns and
        lengths are Python lists, the actions of a discrete space are read as one list, and the rewards
        and episode ends are written to the shared buffers once per call rather than once per environment
        (the values are the same either way: a Python float is an IEEE double, as the buffer is).
        """
        b = self.bufs
        finished: list[EpisodeSummary] = self.guide_ended
        self.guide_ended = []
        seen_guide = self.seen_guide
        envs, indices, done, ret, length = self.envs, self.indices, self.done, self.ret, self.len
        record, goal_based = self.record, self.goal_based
        obs_buf = b["obs"]
        positions = range(len(envs)) if group is None else group
        rows = [indices[j] for j in positions]
        if self.discrete:
            chosen = b["actions"][rows, 0].tolist()
        else:
            chosen = np.clip(b["actions"][rows], self.low, self.high).astype(self.act_dtype)
        rews = [0.0] * len(rows)
        terms = [False] * len(rows)
        truncs = [False] * len(rows)
        for i, j in enumerate(positions):
            if done[j]:
                continue
            env = envs[j]
            k = rows[i]
            action = chosen[i]
            if record:
                self.log_actions[j].append(action)
                self.log_alphas[j].append(env.alpha)
            obs, r, term, trunc, info = env.step(action)
            if self.executed:  # what the environment acted on: the assist's report, else the action itself (clipped)
                b["executed"][k] = info.get("executed_action", action)
            ret[j] += r
            length[j] += 1
            if info.get("guided"):
                seen_guide[j] += 1
            rews[i], terms[i], truncs[i] = r, bool(term), bool(trunc)
            flat = flatten_obs(obs)
            if term or trunc:
                finished.append(self._summary(j, k, info, obs))
                ret[j] = 0.0
                length[j] = 0
                b["final_obs"][k] = flat
                if goal_based:
                    b["final_ag"][k] = obs["achieved_goal"]
                if autoreset:
                    self.episode_no[j] += 1
                    self.log_reset_alpha[j] = float(env.alpha)
                    obs, reset_info = env.reset(seed=episode_seed(int(self.base_seed[j]), int(self.episode_no[j])))
                    self._note_reset(j, reset_info)
                    flat = flatten_obs(obs)
                    if record:
                        self.log_actions[j] = []
                        self.log_alphas[j] = []
                else:
                    done[j] = True
            obs_buf[k] = flat
            if goal_based:
                b["ag"][k] = obs["achieved_goal"]
        b["rew"][rows] = rews
        b["term"][rows] = terms
        b["trunc"][rows] = truncs
        return finished

    def close(self) -> None:
        for env in self.envs:
            env.close()


#: the signals that stop a run: the parent handles them, a worker ignores them (:func:`_die_with_parent`)
_RUN_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _block(signals: Sequence[int]) -> set | None:
    """Block ``signals`` in this thread; the previous mask (None where signal masks do not exist)."""
    return signal.pthread_sigmask(signal.SIG_BLOCK, signals) if hasattr(signal, "pthread_sigmask") else None


def _unblock(mask, only: bool = False) -> None:
    """Restore the mask :func:`_block` returned, or (``only``) unblock the signals ``mask`` lists."""
    if mask is not None and hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK if only else signal.SIG_SETMASK, mask)


#: this process's ends of every worker pipe (of every PopulationVecEnv): a forked worker closes them all
_PARENT_ENDS: weakref.WeakSet = weakref.WeakSet()


def _die_with_parent(parent_pid: int, inherited_fds: Sequence[int]) -> None:
    """Make this worker end when the process that started it ends, however that ends.

    On Linux the kernel sends SIGKILL when the parent dies (``prctl(PR_SET_PDEATHSIG)``); elsewhere the
    command loop polls the parent's pid. The worker also closes the parent's ends of the pipes that a
    fork copied into it, so a dead parent is end-of-file on its pipe rather than a silent hang.

    Signals meant for the run go to the parent alone: a worker ignores SIGINT (Ctrl-C) and SIGTERM
    (what ``timeout``, ``docker stop``, Slurm and ``kill -- -PGID`` send to the whole process group),
    so the parent handles them once, stops the workers and says how to resume, with no traceback per
    worker. A forked worker would otherwise run the parent's Python handlers.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # the parent blocks both while it starts a worker (see PopulationVecEnv), so that a signal arriving
    # between the fork and the two lines above waits, and is now discarded
    _unblock(_RUN_SIGNALS, only=True)
    for fd in inherited_fds:
        try:
            os.close(fd)
        except OSError:
            pass
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - exotic libc
            pass
    if os.getppid() != parent_pid:  # the parent died before the death signal was armed
        os._exit(0)


# C901: one flat loop with one branch per message kind, kept in one function so that the hot path (step a
# group, reply) is read top to bottom
def _worker(spec: EnvSpec, indices: range, shared: dict, conn, record: bool = False,  # noqa: C901
            parent_pid: int | None = None, inherited_fds: Sequence[int] = ()) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if parent_pid is not None:
        _die_with_parent(parent_pid, inherited_fds)
    poll_parent = parent_pid is not None and not sys.platform.startswith("linux")
    try:
        bufs = {name: np.frombuffer(raw, dtype=dtype).reshape(shape) for name, (raw, dtype, shape) in shared.items()}
        shard = _WorkerEnvs(spec, indices, bufs, record=record)
        conn.send(("ok", None))
    except Exception:  # pragma: no cover - reported to the parent
        conn.send(("error", traceback.format_exc()))
        return
    groups: list[list[int]] = []
    while True:
        try:
            if poll_parent:
                while not conn.poll(1.0):
                    if os.getppid() != parent_pid:
                        return
            msg = conn.recv_bytes()
        except (EOFError, OSError):
            break
        if len(msg) <= 2:  # the hot path: step group msg[1] (or all), autoreset msg[0]; no pickling
            try:
                done = shard.step(msg[0] == 1, groups[msg[1]] if len(msg) == 2 else None)
                conn.send_bytes(pickle.dumps(done, protocol=pickle.HIGHEST_PROTOCOL) if done else b"")
            except Exception:
                conn.send_bytes(b"E" + traceback.format_exc().encode())
            continue
        cmd, arg = pickle.loads(msg)
        try:
            if cmd == "groups":
                groups = arg
                conn.send(("ok", None))
            elif cmd == "step":
                conn.send(("ok", shard.step(*arg)))
            elif cmd == "reset":
                shard.reset(arg)
                conn.send(("ok", None))
            elif cmd == "alpha":
                shard.set_alpha(arg)
                conn.send(("ok", None))
            elif cmd == "get_state":
                conn.send(("ok", shard.get_state()))
            elif cmd == "set_state":
                shard.set_state(arg)
                conn.send(("ok", None))
            elif cmd == "close":
                shard.close()
                conn.send(("ok", None))
                break
        except Exception:
            conn.send(("error", traceback.format_exc()))
