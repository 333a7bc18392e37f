"""What every population trainer shares: environments, alphas, evaluation, member state.

A *population* is ``P`` members trained side by side in one process. Each member has ``N``
training environments of its own with its own ``alpha``, and its own network weights, optimiser
state and observation statistics, all stored as stacked tensors (see ``nets.py``). An algorithm
(``PPOPopulation``, ``OffPolicyPopulation``) subclasses :class:`Population` and implements
``_rollout_and_update``, ``act`` and the lists of per-member tensors that make up a member's state.

One *iteration* is ``steps_per_iteration`` environment steps per member plus the updates they feed.
The training environments run on across iterations, as in SB3 and CleanRL: an episode still running
when an iteration ends continues in the next one (with the alpha that the next iteration sets), the
rollout boundary is bootstrapped by the value function, and the episode's return is counted once,
whole, in the iteration where it ends. (Resetting the environments at every iteration instead would cut
episodes at the boundary, and ``train_return``, the mean over episodes that finished inside an iteration,
would lean toward short episodes.) The environments are saved in every
checkpoint as the seed and actions that rebuild them (``vec_env.py``), so a run resumed from a
checkpoint repeats, bit for bit, what the uninterrupted run would have done.

Devices: a population's tensors live on its ``device`` (``"cpu"`` by default, ``"cuda"``, ``"cuda:N"``
or ``"auto"``; ``device.py``). Observations come from the environments as numpy arrays and go onto the
device (a view, not a copy, on CPU), actions come back to numpy, random numbers are drawn on CPU and
moved (``rng.py``), and :meth:`Population.state_dict` and :meth:`Population.get_member_state` return CPU
tensors, so a checkpoint or a member's state opens on any device, and a run started on a GPU resumes on
a CPU (with that device's rounding from then on) or the other way round.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..assist.core import guide_mode_of, stages_of
from ..validation import check_alpha, check_int
from .device import cpu_copy, from_numpy, resolve_device, to_numpy
from .population_env import PopulationVecEnv
from .rng import MemberRNG
from .vec_env import EnvSpec, EpisodeSummary

__all__ = ["EvalResult", "IterationStats", "Population"]


@dataclass
class IterationStats:
    """Per-member results of one training iteration (arrays of length ``P``)."""

    train_return: np.ndarray  # mean return of training episodes finished this iteration (NaN if none)
    train_success: np.ndarray  # their success rate (NaN where the env reports none)
    episodes: np.ndarray  # how many training episodes finished
    env_steps: np.ndarray  # training steps so far, per member
    episode_length: np.ndarray | None = None  # mean length of those episodes (NaN if none)
    #: the algorithm's diagnostics of this iteration per member (``PPO_METRICS``, ``OFFPOLICY_METRICS``)
    #: and ``steps_per_s``, the population's training steps per second of the iteration's wall time
    metrics: dict[str, np.ndarray] | None = None
    #: which members have failed (non-finite weights, optimiser state or training returns; see
    #: ``Population._mark_failed``), after this iteration's update
    failed: np.ndarray | None = None
    #: per member, why it failed when it did (which tensor, which value; or the training return), ""
    #: for a healthy member
    failed_why: list[str] | None = None
    #: the learner's credit under a jump-start guide (:meth:`Population._summarise`): the share of the
    #: iteration's training episodes already solved when the guide handed over, and the success of the
    #: learner over the others it took a step in (NaN if none); without a guide, 0 and ``train_success``
    handover_solved: np.ndarray | None = None
    learner_success: np.ndarray | None = None
    #: the whole episodes, the guide's steps included whether the learner saw them or not (a hidden
    #: jump-start's run inside the reset): their mean return and length, and every environment step so far
    episode_return: np.ndarray | None = None
    episode_steps: np.ndarray | None = None
    all_env_steps: np.ndarray | None = None


@dataclass
class EvalResult:
    """Per-member evaluation without assist (arrays of length ``P``)."""

    mean_return: np.ndarray
    success: np.ndarray  # NaN where the env reports no success
    returns: np.ndarray  # (P, episodes)
    env_steps: int  # environment steps the evaluation took, all members
    #: (P, episodes): each episode's success (1/0; NaN where the env reports none)
    episode_success: np.ndarray | None = None
    #: (P, episodes): a goal environment's final achieved-to-desired distance (NaN for other envs)
    distance: np.ndarray | None = None


@contextlib.contextmanager
def torch_threads(n: int | None):
    """Run the block with ``n`` torch threads (None: leave as is), then restore.

    While worker processes step environments, the main process's idle OpenMP threads spin-wait and
    steal the workers' cores: measured here, 64 LunarLander environments on 2 workers step at 14,400
    steps/s next to 2-thread torch inference and at 26,500 steps/s next to 1-thread inference.
    Rollouts, updates and evaluation therefore run torch single-threaded (the batches are tiny anyway).
    There is a second reason: torch splits a reduction differently over 2 threads than over 1, so the
    same member would round differently in a 2-CPU process than in a 1-CPU Ray actor; with one thread
    everywhere, the numbers do not depend on where a member runs (``tests/test_ray_executor.py``).
    """
    if n is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _halves(n: int) -> list[slice]:
    """``[0, ceil(n/2))`` and ``[ceil(n/2), n)``; one slice when ``n == 1``."""
    h = (n + 1) // 2
    return [slice(0, h), slice(h, n)] if n > 1 else [slice(0, n)]


def _group_of(population: int, n: int) -> list[int]:
    """Group id of every environment (member-major): its half of its member's ``n`` environments."""
    return [0 if (k % n) < (n + 1) // 2 else 1 for k in range(population * n)] if n > 1 else [0] * (population * n)


def seeds_for(seed: int, *keys: int, n: int) -> list[int]:
    """``n`` reproducible 31-bit seeds derived from ``seed`` and ``keys``."""
    ss = np.random.SeedSequence([int(seed), *[int(k) for k in keys]])
    return [int(s) for s in ss.generate_state(n, dtype=np.uint32) % (2**31 - 1)]


class Population:
    """Base class: ``P`` members, ``N`` assisted environments each, batched evaluation.

    :param env: an id that has an assist (``assistrl.assisted_env_ids()``) or an :class:`EnvSpec`
    :param population: number of members ``P``
    :param num_envs: training environments per member ``N``
    :param seed: run seed (weights, sampling, environment seeds)
    :param num_workers: environment worker processes (0: step in this process)
    :param eval_episodes: default number of evaluation episodes per member
    :param deterministic_eval: evaluate with the mode of the policy instead of sampling
    :param members: the members' ids in the whole population (default ``range(population)``). Every
        random number a member uses (initial weights, actions, minibatch orders, replay samples,
        exploration noise, its training environments' seeds) comes from streams seeded by ``seed`` and
        its id (:class:`~assistrl.trainer.rng.MemberRNG`), so a shard holding members 4-7 of a run
        trains them exactly as the whole population in one process would.
    :param device: where every tensor lives: ``"cpu"`` (default), ``"cuda"``, ``"cuda:N"``, ``"auto"``
        (cuda when ``torch.cuda.is_available()``, else cpu) or a ``torch.device``; a GPU this machine
        does not have is refused (ValueError, one line)

    Two class attributes say what a learner sees of an assist's guide (``mode="jumpstart"`` or
    ``"blend"``, docs/assist.md): :attr:`sees_guide_steps` (False: a jump-start guide's steps run inside
    each reset, so the learner's episode starts at the handover, as PPO's must) and
    :attr:`records_executed` (True: the training environments keep each step's executed action in
    ``venv.bufs["executed"]``, for a learner that stores what ran, as DDPG and TD3 do with
    ``replay_action = "executed"``); a subclass may set either before calling ``__init__``.
    """

    #: whether the learner sees a jump-start guide's steps as steps of its own (see the class docstring)
    sees_guide_steps: bool = True
    #: whether the training environments keep each step's executed action (see the class docstring)
    records_executed: bool = False

    def __init__(self, env: str | EnvSpec, population: int, num_envs: int, seed: int = 0, num_workers: int = 0,
                 eval_episodes: int = 10, deterministic_eval: bool = True, env_kwargs: dict | None = None,
                 members: Sequence[int] | None = None, device: str | torch.device = "cpu"):
        if isinstance(env, str):
            env = EnvSpec(env, tuple(sorted((env_kwargs or {}).items())), hide_guide=not self.sees_guide_steps)
        population = check_int("population", population, minimum=1)
        num_envs = check_int("num_envs", num_envs, minimum=1)
        eval_episodes = check_int("eval_episodes", eval_episodes, minimum=1)
        num_workers = check_int("num_workers", num_workers, minimum=0)
        seed = check_int("seed", seed, minimum=0)
        members = list(range(population)) if members is None else [int(m) for m in members]
        if len(members) != population or len(set(members)) != population or min(members) < 0:
            raise ValueError(f"members must be {population} distinct ids >= 0, got {members!r}")
        #: where the population's tensors live (``device.py``)
        self.device = resolve_device(device)
        self.spec = env
        self.P = population
        #: the members' ids in the whole population (their random streams are keyed by them)
        self.members = members
        self.N = num_envs
        self.seed = int(seed)
        self.num_workers = num_workers
        self.eval_episodes = eval_episodes
        self.deterministic_eval = deterministic_eval
        self.venv = PopulationVecEnv(env, population * num_envs, num_workers=num_workers, autoreset=True,
                                     record=True, executed=self.records_executed)
        #: whether the training environments hold running episodes (False until the first iteration)
        self._envs_started = False
        #: the halves of each member's environments, stepped in turn (see PopulationVecEnv.set_groups)
        self._env_groups = _halves(num_envs)
        self.venv.set_groups(_group_of(population, num_envs))
        self.obs_dim = self.venv.obs_dim
        self.act_dim = self.venv.act_dim
        self.discrete = self.venv.discrete
        self.action_space = self.venv.action_space
        self._eval_venv: PopulationVecEnv | None = None
        self.alphas = np.zeros(population)
        self.iteration = 0
        self.env_steps = np.zeros(population, dtype=np.int64)
        #: the environment steps so far that a hidden jump-start guide took inside the resets (not in ``env_steps``)
        self.hidden_env_steps = np.zeros(population, dtype=np.int64)
        #: members whose weights, optimiser state or experience became non-finite (see :meth:`_mark_failed`)
        self.failed = np.zeros(population, dtype=bool)
        #: per member, why it failed (:meth:`_mark_failed`), "" while it has not
        self.failed_why: list[str] = [""] * population
        #: every member's own random streams (``rng.py``)
        self.rng = MemberRNG(self.seed, members, device=self.device)
        #: the algorithm's diagnostics of the last iteration, per member (set by ``_rollout_and_update``)
        self.metrics: dict[str, np.ndarray] = {}
        #: seconds spent per phase (env stepping, policy inference, update, evaluation), for profiling
        self.timings: dict[str, float] = {"train_env": 0.0, "train_policy": 0.0, "update": 0.0, "eval_env": 0.0,
                                          "eval_policy": 0.0}

    # -- alpha -------------------------------------------------------------------------------------
    def set_alphas(self, alphas: Sequence[float]) -> None:
        """Each member's alpha for the next training iteration (validated: finite, >= 0)."""
        alphas = [check_alpha(a, name=f"alpha of member {i}") for i, a in enumerate(alphas)]
        if len(alphas) != self.P:
            raise ValueError(f"need one alpha per member ({self.P}), got {len(alphas)}")
        self.alphas = np.asarray(alphas, dtype=np.float64)
        self.venv.set_alphas(np.repeat(self.alphas, self.N))

    # -- training ----------------------------------------------------------------------------------
    def train_iteration(self) -> IterationStats:
        """One iteration: a rollout of ``steps_per_iteration`` steps per member and its updates."""
        if not self._envs_started:
            self.venv.reset([s for m in self.members for s in seeds_for(self.seed, self.iteration, 0, m, n=self.N)])
            self._envs_started = True
        obs = self.venv.bufs["obs"]
        t0, steps0 = time.perf_counter(), int(self.env_steps.sum())
        self.metrics = {}
        with torch_threads(1):  # see torch_threads: speed, and numbers independent of the thread count
            episodes = self._rollout_and_update(obs)
        self.iteration += 1
        self._mark_failed(episodes)
        stats = self._summarise(episodes)
        stats.train_return[self.failed] = np.nan
        stats.failed = self.failed.copy()
        stats.failed_why = [w if f else "" for w, f in zip(self.failed_why, self.failed)]
        elapsed = time.perf_counter() - t0
        stats.metrics = {**self.metrics, **self._stage_metric(episodes),
                         "steps_per_s": np.full(self.P, (int(self.env_steps.sum()) - steps0) / max(elapsed, 1e-9))}
        return stats

    def _summarise(self, episodes: list[EpisodeSummary]) -> IterationStats:
        """The iteration's training episodes per member. ``train_return``, ``train_success``, ``episodes`` and
        ``episode_length`` are over the episodes the learner's trainer saw (all but those a hidden guide ran
        to their end inside a reset), each over the steps it saw. The learner's credit: ``handover_solved``
        over every episode, ``learner_success`` over the episodes the learner took a step in and found
        unsolved at the hand-over. ``episode_return`` and ``episode_steps`` are over every whole episode,
        the guide's hidden steps included, and ``all_env_steps`` counts every environment step so far (a
        hidden guide's when its episode ends)."""
        P = self.P
        rets: list[list[float]] = [[] for _ in range(P)]
        succ: list[list[float]] = [[] for _ in range(P)]
        lens: list[list[int]] = [[] for _ in range(P)]
        solved: list[list[float]] = [[] for _ in range(P)]
        learner: list[list[float]] = [[] for _ in range(P)]
        whole: list[list[float]] = [[] for _ in range(P)]
        steps: list[list[int]] = [[] for _ in range(P)]
        for ep in episodes:
            m = ep.env_index // self.N
            if ep.length > 0:
                rets[m].append(ep.ret)
                succ[m].append(ep.success)
                lens[m].append(ep.length)
            solved[m].append(ep.handover_solved)
            if ep.learner and ep.handover_solved != 1.0:
                learner[m].append(ep.success)
            whole[m].append(ep.ret + ep.hidden_return)
            steps[m].append(ep.length + ep.hidden_steps)
            self.hidden_env_steps[m] += ep.hidden_steps
        mean = lambda xs: float(np.mean(xs)) if xs and not all(math.isnan(x) for x in xs) else float("nan")  # noqa: E731
        return IterationStats(
            train_return=np.array([mean(r) for r in rets]),
            train_success=np.array([mean(s) for s in succ]),
            episodes=np.array([len(r) for r in rets]),
            env_steps=self.env_steps.copy(),
            episode_length=np.array([float(np.mean(x)) if x else float("nan") for x in lens]),
            handover_solved=np.array([mean(s) for s in solved]),
            learner_success=np.array([mean(s) for s in learner]),
            episode_return=np.array([mean(r) for r in whole]),
            episode_steps=np.array([float(np.mean(x)) if x else float("nan") for x in steps]),
            all_env_steps=self.env_steps + self.hidden_env_steps,
        )

    def _stage_metric(self, episodes: list[EpisodeSummary]) -> dict[str, np.ndarray]:
        """``assist_stage``, each member's mean assist stage at the end of its episodes, for an assist
        reading with stages (``Assist.stages_for``); nothing for the others."""
        if not stages_of(self.spec.env_id, dict(self.spec.kwargs)):
            return {}
        stages: list[list[float]] = [[] for _ in range(self.P)]
        for ep in episodes:
            if math.isfinite(ep.stage):
                stages[ep.env_index // self.N].append(ep.stage)
        return {"assist_stage": np.array([float(np.mean(s)) if s else float("nan") for s in stages])}

    def _rollout_and_update(self, obs: np.ndarray) -> list[EpisodeSummary]:
        raise NotImplementedError

    # -- numpy <-> the device -----------------------------------------------------------------------
    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        """An environment array on the population's device: a view of ``x`` on CPU, a copy elsewhere."""
        return from_numpy(x, self.device)

    @staticmethod
    def _numpy(t: torch.Tensor) -> np.ndarray:
        """A tensor of the population's device as a numpy array (a view on CPU)."""
        return to_numpy(t)

    # -- acting ------------------------------------------------------------------------------------
    def act(self, obs: np.ndarray, deterministic: bool = False, rng: MemberRNG | None = None) -> np.ndarray:
        """Actions for ``obs`` of shape ``(P, B, obs_dim)``: ``(P, B)`` ints or ``(P, B, act_dim)``.

        Sampled actions draw from ``rng`` (default: the members' own training streams)."""
        raise NotImplementedError

    # -- evaluation --------------------------------------------------------------------------------
    def evaluate(self, episodes: int | None = None, seed_key: int | None = None) -> EvalResult:
        """Evaluate every member with ``alpha = 0`` over ``episodes`` episodes, all members batched.

        Each member runs its episodes in parallel environments (one episode each) from the same
        seeds, so members are compared on the same starting states.
        """
        E = episodes or self.eval_episodes
        if self._eval_venv is None or self._eval_venv.num_envs != self.P * E:
            if self._eval_venv is not None:
                self._eval_venv.close()
            self._eval_venv = PopulationVecEnv(self.spec, self.P * E, num_workers=self.num_workers, autoreset=False)
            self._eval_venv.set_groups(_group_of(self.P, E))
        venv = self._eval_venv
        key = self.iteration if seed_key is None else seed_key
        member_seeds = seeds_for(self.seed, key, 1, n=E)
        obs = venv.reset(member_seeds * self.P)
        returns = np.full((self.P, E), np.nan)
        success = np.full((self.P, E), np.nan)
        distance = np.full((self.P, E), np.nan)
        # sampled evaluation actions come from streams of their own, keyed by the evaluation: how long the
        # slowest member's episodes run must not shift what any member draws next (one stream per half of
        # the environments, since the halves stop independently)
        rng = None if self.deterministic_eval else [MemberRNG(s, self.members, device=self.device)
                                                    for s in seeds_for(self.seed, key, 3, n=2)]
        with torch_threads(1):
            steps = self._eval_loop(venv, obs, returns, success, E, rng, distance)
        with np.errstate(all="ignore"):
            succ = np.array([np.nan if np.isnan(s).all() else float(np.nanmean(s)) for s in success])
        # a failed member has no score: NaN (an empty cell in results.csv; PBT ranks it last), never the
        # return of whatever its non-finite weights happened to do
        returns[self.failed] = np.nan
        succ[self.failed] = np.nan
        success[self.failed] = np.nan
        distance[self.failed] = np.nan
        return EvalResult(returns.mean(1), succ, returns, steps, success, distance)

    def _eval_loop(self, venv, obs, returns, success, E, rng: list[MemberRNG] | None = None,
                   distance: np.ndarray | None = None) -> int:
        """Step until every evaluation environment has finished its episode; returns the steps.

        As in training, the two halves of each member's environments take turns, so that the
        policy's forward pass for one half overlaps the workers' stepping of the other.
        """
        clock = time.perf_counter
        P, D = self.P, self.obs_dim
        done = np.zeros(P * E, dtype=bool)
        halves = _halves(E)
        running = [True] * len(halves)
        steps = 0

        def start(g: int, sl: slice) -> None:
            nonlocal steps
            t0 = clock()
            actions = self.act(obs.reshape(P, E, D)[:, sl], deterministic=self.deterministic_eval,
                               rng=None if rng is None else rng[g])
            steps += int((~done.reshape(P, E)[:, sl]).sum())
            self.timings["eval_policy"] += clock() - t0
            venv.step_async(g, actions.reshape(-1, self.act_dim) if not self.discrete else actions.reshape(-1))

        for g, sl in enumerate(halves):
            start(g, sl)
        while any(running):
            for g, sl in enumerate(halves):
                if not running[g]:
                    continue
                t0 = clock()
                finished = venv.step_wait(g)
                self.timings["eval_env"] += clock() - t0
                for ep in finished:
                    returns[ep.env_index // E, ep.env_index % E] = ep.ret
                    success[ep.env_index // E, ep.env_index % E] = ep.success
                    if distance is not None:
                        distance[ep.env_index // E, ep.env_index % E] = ep.distance
                    done[ep.env_index] = True
                if done.reshape(P, E)[:, sl].all():
                    running[g] = False
                else:
                    start(g, sl)
        return steps

    # -- member state (what PBT's exploit needs) ---------------------------------------------------
    def _member_tensors(self) -> dict[str, torch.Tensor]:
        """Every stacked tensor whose slice ``i`` belongs to member ``i`` (weights, optimiser, stats)."""
        raise NotImplementedError

    def get_member_state(self, i: int) -> dict[str, torch.Tensor]:
        """A CPU copy of member ``i``'s complete state: weights, optimiser state, observation statistics."""
        self._check_member(i)
        return {k: cpu_copy(t[i]) for k, t in self._member_tensors().items()}

    @torch.no_grad()
    def _finite_members(self) -> np.ndarray:
        """Which members' tensors (weights, optimiser moments, statistics) are all finite, ``(P,)``."""
        ok = torch.ones(self.P, dtype=torch.bool, device=self.device)
        for t in self._member_tensors().values():
            if t.is_floating_point() and t.dim() >= 1:
                ok &= torch.isfinite(t.reshape(self.P, -1)).all(1)
        return to_numpy(ok)

    def _mark_failed(self, episodes: list[EpisodeSummary]) -> None:
        """Mark the members that failed this iteration: non-finite tensors after the update, or a training
        episode whose return is not a number (NaN or infinite rewards from the environment). A failed
        member stays failed until an exploit overwrites it with a healthy member's state; its numbers
        stay its own (members are independent in every stacked operation, so NaN does not spread), and
        its actions are made finite before they reach an environment."""
        bad = ~self._finite_members()
        why: dict[int, str] = {int(m): self._why_not_finite(int(m)) for m in np.flatnonzero(bad & ~self.failed)}
        for ep in episodes:
            m = int(ep.env_index // self.N)
            if not math.isfinite(ep.ret):
                bad[m] = True
                if not self.failed[m] and m not in why:
                    why[m] = f"a training episode's return is {ep.ret} (the environment's rewards are not finite)"
        for m, text in why.items():
            self.failed_why[m] = text
        self.failed |= bad

    @torch.no_grad()
    def _why_not_finite(self, m: int) -> str:
        """Which of member ``m``'s tensors (:meth:`_member_tensors`) holds a value that is not finite, and one
        such value."""
        for name, t in self._member_tensors().items():
            if t.is_floating_point() and t.dim() >= 1:
                part = t[m].reshape(-1)
                bad = ~torch.isfinite(part)
                if bool(bad.any()):
                    return (f"its tensor {name!r} holds {float(part[bad][0])} ({int(bad.sum())} of {part.numel()} "
                            "values not finite)")
        return "its tensors are not finite"

    def set_member_state(self, i: int, state: dict[str, torch.Tensor]) -> None:
        """Overwrite member ``i``'s complete state with ``state`` (from :meth:`get_member_state`; its
        tensors may be on any device: they are copied onto this population's)."""
        self._check_member(i)
        tensors = self._member_tensors()
        missing = set(tensors) - set(state)
        if missing:
            raise ValueError(f"member state is missing {sorted(missing)}")
        for k, t in tensors.items():
            t[i].copy_(state[k])
        self.failed[i] = not bool(self._finite_members()[i])
        self.failed_why[i] = self._why_not_finite(i) if self.failed[i] else ""

    def copy_member(self, src: int, dst: int) -> None:
        """Make member ``dst`` an exact copy of member ``src`` (PBT's exploit), in place."""
        if src != dst:
            self.set_member_state(dst, self.get_member_state(src))

    def _check_member(self, i: int) -> None:
        if not (0 <= int(i) < self.P):
            raise IndexError(f"member index must be in [0, {self.P}), got {i}")

    # -- checkpoints -------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue exactly: tensors, counters, RNG state (plain CPU tensors only,
        whatever the device, so that a checkpoint opens on any machine)."""
        cpu = torch.device("cpu")
        return {
            "tensors": {k: cpu_copy(t) for k, t in self._member_tensors().items()},
            "extra": self._extra_state(),
            "iteration": self.iteration,
            "seed": self.seed,
            "env_steps": torch.as_tensor(self.env_steps, device=cpu),
            "alphas": torch.as_tensor(self.alphas, device=cpu),
            "failed": torch.as_tensor(self.failed, device=cpu),
            "rng": self.rng.state_dict(),
            "envs": self._env_state(),
            # only a learner that hides a jump-start guide's steps has any to count (no other state gains a key)
            **({"hidden_env_steps": torch.as_tensor(self.hidden_env_steps, device=cpu)}
               if self.spec.hide_guide and guide_mode_of(self.spec.env_id, dict(self.spec.kwargs)) == "jumpstart"
               else {}),
        }

    def _env_state(self) -> dict | None:
        """The training environments as tensors: per environment the recipe that rebuilds it
        (``vec_env.py``) and the observation the replay must land on; None before the first iteration."""
        if not self._envs_started:
            return None
        recipes = self.venv.get_state()
        cpu = torch.device("cpu")
        return {
            "base_seed": torch.tensor([r["base_seed"] for r in recipes], dtype=torch.int64, device=cpu),
            "episode_no": torch.tensor([r["episode_no"] for r in recipes], dtype=torch.int64, device=cpu),
            "ret": torch.tensor([r["ret"] for r in recipes], dtype=torch.float64, device=cpu),
            "len": torch.tensor([r["len"] for r in recipes], dtype=torch.int64, device=cpu),
            "actions": [torch.from_numpy(r["actions"]) for r in recipes],
            "alphas": [torch.from_numpy(r["alphas"]) for r in recipes],
            "obs": torch.from_numpy(self.venv.bufs["obs"].copy()),
        }

    def _load_env_state(self, envs: dict | None) -> None:
        if envs is None:
            # before the first iteration, or a checkpoint from a version whose iterations started from
            # freshly reset environments: the next iteration resets them (as that version did)
            self._envs_started = False
            return
        recipes = [{"base_seed": int(envs["base_seed"][k]), "episode_no": int(envs["episode_no"][k]),
                    "ret": float(envs["ret"][k]), "len": int(envs["len"][k]),
                    "actions": to_numpy(envs["actions"][k]), "alphas": to_numpy(envs["alphas"][k])}
                   for k in range(len(envs["actions"]))]
        obs = self.venv.set_state(recipes)
        saved = to_numpy(envs["obs"])
        if not np.array_equal(obs, saved):
            bad = int(np.flatnonzero((obs != saved).any(1))[0])
            raise RuntimeError(f"training environment {bad} did not replay to its saved observation: the "
                               f"environment {self.spec.env_id} is not deterministic, so this checkpoint cannot be "
                               "resumed exactly")
        self._envs_started = True

    @torch.no_grad()
    def load_state_dict(self, state: dict) -> None:
        """Continue from ``state`` (from :meth:`state_dict`; its tensors may be on any device, e.g. a
        checkpoint read with ``map_location="cpu"``: they are copied onto this population's)."""
        if "rng" not in state:
            raise ValueError("this checkpoint was written by an assistrl version whose members shared one random "
                             "stream (before per-member random streams), so it cannot be continued exactly by this "
                             "version; finish it with the version that started it, or start the run over")
        for k, t in self._member_tensors().items():
            t.copy_(state["tensors"][k])
        self._load_extra_state(state["extra"])
        self.iteration = int(state["iteration"])
        self.seed = int(state["seed"])
        self.env_steps = to_numpy(state["env_steps"]).astype(np.int64).copy()
        self.hidden_env_steps = (to_numpy(state["hidden_env_steps"]).astype(np.int64).copy()
                                 if "hidden_env_steps" in state else np.zeros(self.P, dtype=np.int64))
        self.set_alphas(state["alphas"].tolist())
        self.failed = to_numpy(state["failed"]).astype(bool).copy() if "failed" in state else ~self._finite_members()
        self.failed_why = [self._why_not_finite(m) if f else "" for m, f in enumerate(self.failed)]
        self.rng.load_state_dict(state["rng"])
        self._load_env_state(state.get("envs"))

    def _extra_state(self) -> dict:
        return {}

    def _load_extra_state(self, state: dict) -> None:
        pass

    def close(self) -> None:
        self.venv.close()
        if self._eval_venv is not None:
            self._eval_venv.close()
            self._eval_venv = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
