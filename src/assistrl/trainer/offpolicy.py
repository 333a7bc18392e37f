"""DDPG and TD3 for a whole population at once, with replay per member and optional HER.

Read top to bottom, one iteration (``steps_per_iteration`` environment steps per member) is a loop
over vector steps; at each one:

1. **act**: before ``learning_starts`` transitions per member, uniform random actions; after, the
   actor's action plus exploration noise (Gaussian by default, Ornstein-Uhlenbeck as an option),
   clipped to the action bounds;
2. **store** the transition in the member's slice of the stacked replay buffer (``buffers.py``). A
   time-limit truncation stores the episode's real last observation as ``next_obs`` and is
   bootstrapped; a termination is not;
3. **learn**: every ``train_freq`` vector steps, ``gradient_steps`` updates, each on a batch sampled
   from every member's own slice (with ``her=True``, a fraction ``n_sampled_goal / (n_sampled_goal +
   1)`` of it relabelled with "future" goals and rewards recomputed by the environment's
   ``compute_reward``). The critic regresses on ``r + gamma * (1 - terminated) * Q'(s', mu'(s'))``;
   the actor ascends ``Q(s, mu(s))``; target networks follow by Polyak averaging with ``tau``.

TD3 (Fujimoto et al., 2018) adds twin critics (the target uses their minimum), target policy
smoothing (clipped Gaussian noise on the target action) and delayed actor and target updates
(every ``policy_delay`` critic updates).

Every member's loss is a mean over its own batch and the summed loss gives each member exactly its
own gradient (stacked networks, ``nets.py``), as in PPO. TD3's two critics are one stacked network of
``2P`` rows (``StackedMLP.concat``: critic ``k`` of member ``i`` is row ``k * P + i``), so each layer of
both is one batched product, forward and backward, with the same numbers as two networks; checkpoints
and member states still name each critic's tensors apart (``critic0.*``, ``critic1.*``).

Defaults follow Stable-Baselines3's DDPG/TD3 (networks 400-300 with ReLU, Adam 1e-3, batch 256,
tau 0.005, gamma 0.99, one gradient step per vector step), except: the exploration noise is Gaussian
with sigma 0.1 of half the action range, where SB3's default is no action noise (``action_noise=None``;
0.1 is the usual explicit choice, and ``benchmarks/ddpg_parity.py`` passes it to SB3); weights are
initialised orthogonally (gain sqrt(2) in hidden layers, 0.01 for the actor's output layer, 1 for the
critic's, zero biases), where SB3 keeps PyTorch's default ``nn.Linear`` init; and ``learning_starts``
is 1,000 transitions per member (SB3: 100), i.e. the first iteration explores at random, as RLlib's
DDPG (the paper's, 1,500 steps) does. The paper kept RLlib's DDPG defaults; those differ
mainly in tau (0.002) and the noise (OU); both are options here.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import numpy as np
import torch

from ..assist.core import guide_mode_of
from ..validation import is_int
from .base import Population
from .buffers import ReplayBuffer
from .config import AlgoConfig, HiddenSizes
from .device import PRECISIONS, check_precision, cpu_copy, resolve_device, update_autocast
from .nets import RunningMeanStd, StackedAdam, StackedMLP
from .vec_env import EnvSpec, EpisodeSummary

__all__ = ["OFFPOLICY_METRICS", "OffPolicyConfig", "OffPolicyPopulation"]

#: the diagnostics an iteration reports per member (``metrics.csv``), means over its gradient steps:
#: ``critic_loss`` (summed over TD3's twin critics), ``actor_loss`` (-Q(s, mu(s))), ``q_mean`` the
#: critic's Q(s, a) on the sampled batches, ``target_q_mean`` the regression target
#: r + gamma (1 - terminated) Q'(s', mu'(s')), ``noise_std`` the standard deviation of the exploration
#: noise that reached the environment (in the actions' units, before the clip to the action bounds; NaN
#: while actions are still uniform random), and ``replay_fill`` the filled fraction of the member's replay
#: buffer. Under a guide mode of the assist ``noise_std`` counts the learner's part of what ran: under
#: ``mode="jumpstart"`` only the steps whose executed action is the learner's own (the guide's steps are
#: told apart by their executed action, so a guide's step whose action equals the learner's noisy action
#: bit for bit counts as the learner's; NaN when the guide took every step), under ``mode="blend"`` the
#: noise scaled by the learner's share ``1 - alpha``.
OFFPOLICY_METRICS = ("actor_loss", "critic_loss", "q_mean", "target_q_mean", "noise_std", "replay_fill")


class OffPolicyConfig(AlgoConfig):
    """DDPG/TD3 hyperparameters (per member). Every field is a documented default; the ``[ddpg]`` or
    ``[td3]`` table of a spec."""

    _label: ClassVar[str] = "ddpg"

    @classmethod
    def _prefix_for(cls, data) -> str:
        algo = data.get("algo", "ddpg") if isinstance(data, dict) else "ddpg"
        return algo if algo in ("ddpg", "td3") else "ddpg"

    #: "ddpg" or "td3"
    algo: Literal["ddpg", "td3"] = "ddpg"
    #: environment steps per member per iteration (RLlib's DDPG reported every 1,000 steps)
    steps_per_iteration: int = 1000
    #: environments per member; ``steps_per_iteration`` must be a multiple of it
    num_envs: int = 2
    #: replay capacity per member, in transitions
    buffer_size: int = 1_000_000
    #: transitions per member collected with uniform random actions before learning starts
    learning_starts: int = 1000
    #: minibatch size per member
    batch_size: int = 256
    #: learn every ``train_freq`` vector steps (each is ``num_envs`` transitions per member)
    train_freq: int = 1
    #: gradient steps each time it learns
    gradient_steps: int = 1
    #: discount factor
    gamma: float = 0.99
    #: Polyak coefficient of the target networks
    tau: float = 0.005
    #: Adam's learning rate of the actor
    actor_lr: float = 1e-3
    #: Adam's learning rate of the critic(s)
    critic_lr: float = 1e-3
    #: hidden layer widths of the actor and of each critic
    hidden_sizes: HiddenSizes = (400, 300)
    #: activation between hidden layers: "relu" or "tanh"
    activation: Literal["tanh", "relu"] = "relu"
    #: exploration noise: "gaussian" or "ou" (Ornstein-Uhlenbeck)
    noise: Literal["gaussian", "ou"] = "gaussian"
    #: noise scale, as a fraction of half the action range
    noise_sigma: float = 0.1
    #: OU mean-reversion rate
    ou_theta: float = 0.15
    #: TD3: critic updates per actor/target update
    policy_delay: int = 2
    #: TD3: std of the target policy smoothing noise
    target_policy_noise: float = 0.2
    #: TD3: clip of the target policy smoothing noise
    target_noise_clip: float = 0.5
    #: hindsight experience replay ("future" strategy) for goal-based environments
    her: bool = False
    #: relabelled goals per real transition (HER's k)
    n_sampled_goal: int = 4
    #: running observation normalisation per member (applied when acting and learning; raw storage)
    normalize_obs: bool = False
    #: PBT exploit: the clone also takes its parent's replay buffer (else it keeps its own)
    exploit_copies_buffer: bool = True
    #: the action replay stores with each transition: "executed", what the environment acted on (after the
    #: assist and the clip to the action space: every stored transition is then one of the task without
    #: assist, a guide's steps demonstrations), or "policy", the action the policy chose; None (the default)
    #: is "executed" under a guide mode of the assist (``env_kwargs.mode`` "jumpstart" or "blend") and
    #: "policy" otherwise, which keeps every run made before the option existed as it was. A spec resolves
    #: None so (:meth:`resolved`): config.json records the value the run used, and reads a recorded None
    #: as that same value
    replay_action: Literal["executed", "policy"] | None = None
    #: the precision of the update's matrix products: "fp32", or "bf16" (under ``torch.autocast``: the
    #: products in bfloat16 with float32 accumulation; the weights, Adam's moments, the targets, the losses
    #: and Polyak averaging stay float32). Acting (the rollout's forward pass) stays float32: it multiplies
    #: ``num_envs`` rows per member, where casting the weights costs more than bf16 saves. "bf16" is refused
    #: on hardware that would emulate it (``trainer/device.py:check_precision``)
    precision: Literal["fp32", "bf16"] = "fp32"

    def _name(self) -> str:
        return self.algo

    def resolved(self, env_id: str, env_kwargs: Mapping[str, Any]) -> OffPolicyConfig:
        """These options with ``replay_action`` None resolved for a run in ``env_id`` with ``env_kwargs``:
        "executed" under a guide mode of its assist, else "policy".

        >>> OffPolicyConfig(algo="td3").resolved("FetchPush-v4", {"mode": "jumpstart"}).replay_action
        'executed'
        >>> OffPolicyConfig(algo="td3").resolved("FetchPush-v4", {}).replay_action
        'policy'
        """
        if self.replay_action is not None:
            return self
        guided = guide_mode_of(env_id, env_kwargs) is not None
        return self.model_copy(update={"replay_action": "executed" if guided else "policy"})

    @property
    def critics(self) -> int:
        """Critics per member: TD3's twin, DDPG's one."""
        return 2 if self.algo == "td3" else 1

    def _check(self) -> None:
        need = self._need
        need(self.algo in ("ddpg", "td3"), "algo", '"ddpg" or "td3"')
        need(is_int(self.num_envs) and self.num_envs >= 1, "num_envs", "an integer >= 1")
        need(is_int(self.steps_per_iteration) and self.steps_per_iteration >= self.num_envs
             and self.steps_per_iteration % self.num_envs == 0, "steps_per_iteration",
             f"a positive multiple of num_envs ({self.num_envs})")
        need(is_int(self.buffer_size) and self.buffer_size >= self.num_envs, "buffer_size",
             "an integer >= num_envs")
        need(is_int(self.learning_starts) and self.learning_starts >= 0, "learning_starts", "an integer >= 0")
        need(is_int(self.batch_size) and self.batch_size >= 1, "batch_size", "an integer >= 1")
        need(is_int(self.train_freq) and self.train_freq >= 1, "train_freq", "an integer >= 1")
        need(is_int(self.gradient_steps) and self.gradient_steps >= 0, "gradient_steps", "an integer >= 0")
        need(0 < self.gamma <= 1, "gamma", "in (0, 1]")
        need(0 < self.tau <= 1, "tau", "in (0, 1]")
        need(self.actor_lr > 0, "actor_lr", "> 0")
        need(self.critic_lr > 0, "critic_lr", "> 0")
        need(self.noise in ("gaussian", "ou"), "noise", '"gaussian" or "ou"')
        need(self.noise_sigma >= 0, "noise_sigma", ">= 0")
        need(is_int(self.policy_delay) and self.policy_delay >= 1, "policy_delay", "an integer >= 1")
        need(is_int(self.n_sampled_goal) and self.n_sampled_goal >= 1, "n_sampled_goal", "an integer >= 1")
        need(self.activation in ("tanh", "relu"), "activation", '"tanh" or "relu"')
        need(self.ou_theta >= 0, "ou_theta", ">= 0")
        need(self.target_policy_noise >= 0, "target_policy_noise", ">= 0")
        need(self.target_noise_clip >= 0, "target_noise_clip", ">= 0")
        need(self.precision in PRECISIONS, "precision", '"fp32" or "bf16"')
        # an option the run would ignore is refused, so that config.json never records it as used
        fields = type(self).model_fields
        unused = []
        if self.algo == "ddpg":
            unused += [(k, "td3 only") for k in ("policy_delay", "target_policy_noise", "target_noise_clip")]
        if self.noise != "ou":
            unused.append(("ou_theta", 'noise = "ou" only'))
        if not self.her:
            unused.append(("n_sampled_goal", "her = true only"))
        for k, users in unused:
            if getattr(self, k) != fields[k].default:
                raise ValueError(f"{self._name()}.{k} = {getattr(self, k)!r} is not allowed: it is used with {users} "
                                 "(leave it out)")


class OffPolicyPopulation(Population):
    """``P`` DDPG or TD3 agents trained side by side, each with its own alpha and replay slice.

    :param env: an environment id with an assist (continuous actions), or an :class:`EnvSpec`
    :param population: number of members
    :param config: hyperparameters (:class:`OffPolicyConfig`)
    :param seed: run seed
    :param num_workers: environment worker processes (0: step in this process)
    :param eval_episodes: default evaluation episodes per member
    :param device: where the members' tensors and replay buffers live (``"cpu"``, ``"cuda"``, ``"cuda:N"``,
        ``"auto"``; :class:`~assistrl.trainer.base.Population`)
    """

    def __init__(self, env: str | EnvSpec, population: int, config: OffPolicyConfig | None = None, seed: int = 0,
                 num_workers: int = 0, eval_episodes: int = 10, deterministic_eval: bool = True,
                 env_kwargs: dict | None = None, members=None, device: str | torch.device = "cpu"):
        self.config = c = config or OffPolicyConfig()
        c.validate()
        env_id, kwargs = (env.env_id, dict(env.kwargs)) if isinstance(env, EnvSpec) else (env, env_kwargs)
        #: the assist's guide mode in the training environments ("jumpstart", "blend") or None
        self.guide = guide_mode_of(env_id, kwargs)
        #: whether replay stores the executed action (``replay_action``, resolved)
        self.replay_executed = c.replay_action == "executed" or (c.replay_action is None and self.guide is not None)
        # under a jump-start the executed actions also tell the learner's steps from the guide's (noise_std)
        self.records_executed = self.replay_executed or self.guide == "jumpstart"
        # before any environment worker starts: bf16 on hardware that would emulate it is refused
        check_precision(c.precision, resolve_device(device), field=f"{c.algo}.precision")
        super().__init__(env, population, c.num_envs, seed=seed, num_workers=num_workers,
                         eval_episodes=eval_episodes, deterministic_eval=deterministic_eval, env_kwargs=env_kwargs,
                         members=members, device=device)
        if self.discrete:
            self.close()
            raise ValueError(f"{c.algo} needs continuous actions; {self.spec.env_id} has discrete actions "
                             "(LunarLander: pass env_kwargs={'continuous': True})")
        if c.her and not self.venv.goal_based:
            self.close()
            raise ValueError(f"her=True needs a goal-based environment (Dict observations); {self.spec.env_id} is not")
        P, hid, D, A, dev = self.P, tuple(c.hidden_sizes), self.obs_dim, self.act_dim, self.device
        g = [self.rng.init_generator(k) for k in range(P)]  # each member's networks from its own generator
        self.actor = StackedMLP(P, (D, *hid, A), c.activation, out_gain=0.01, generator=g, device=dev)
        n_critics = c.critics
        critics = [StackedMLP(P, (D + A, *hid, 1), c.activation, out_gain=1.0, generator=g, device=dev)
                   for _ in range(n_critics)]
        self.actor_target = StackedMLP(P, (D, *hid, A), c.activation, generator=g, device=dev)
        # the targets are drawn (each member's generator advances as it always has), then overwritten
        critic_targets = [StackedMLP(P, (D + A, *hid, 1), c.activation, generator=g, device=dev)
                          for _ in range(n_critics)]
        #: the critics as one network of ``n_critics * P`` members (critic ``k`` of member ``i`` is row
        #: ``k * P + i``): TD3's twin critics run as one batched product per layer, forward and backward
        self.n_critics = n_critics
        self.critic = StackedMLP.concat(critics)
        self.critic_target = StackedMLP.concat(critic_targets)
        with torch.no_grad():
            for dst, src in ((self.actor_target, self.actor), (self.critic_target, self.critic)):
                for pd, ps in zip(dst.parameters(), src.parameters()):
                    pd.copy_(ps)
                    pd.requires_grad_(False)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        #: (target, source) parameter lists of the Polyak average, kept rather than rebuilt per update
        self._polyak_pairs: list[tuple[list[torch.Tensor], list[torch.Tensor]]] = [
            (list(dst.parameters()), list(src.parameters()))
            for dst, src in ((self.actor_target, self.actor), (self.critic_target, self.critic))]
        self.actor_opt = StackedAdam(self.actor_params,
                                     torch.full((P,), float(c.actor_lr), dtype=torch.float64, device=dev), eps=1e-8)
        self.critic_opt = StackedAdam(self.critic_params,
                                      torch.full((P,), float(c.critic_lr), dtype=torch.float64, device=dev), eps=1e-8,
                                      groups=n_critics)
        self._acc: dict | None = None
        #: the exploration noise of the last action :meth:`_explore` drew, in the actions' units (None: none)
        self._noise: torch.Tensor | None = None
        self.obs_rms = RunningMeanStd(P, D, device=dev) if c.normalize_obs else None
        self.buffer = ReplayBuffer(P, self.N, c.buffer_size, D, A, self.venv.goal_dim if c.her else 0, device=dev)
        _warn_if_replay_exceeds_memory(self.buffer, c)
        low = torch.as_tensor(self.action_space.low, dtype=torch.float32, device=dev)
        high = torch.as_tensor(self.action_space.high, dtype=torch.float32, device=dev)
        self._low, self._high = low, high
        self._scale, self._center = (high - low) / 2, (high + low) / 2
        self._ou = torch.zeros(P, self.N, A, device=dev)
        self.updates = 0
        self._reward_env: Any = None
        if c.her:
            self._reward_env = self.spec.build()
            self._compute_reward = self._reward_env.unwrapped.compute_reward

    # -- networks ----------------------------------------------------------------------------------
    def _norm(self, obs: torch.Tensor) -> torch.Tensor:
        return self.obs_rms.normalize(obs) if self.obs_rms is not None else obs

    def _mu(self, net: StackedMLP, x: torch.Tensor) -> torch.Tensor:
        """Deterministic action in the environment's bounds, from normalised observations."""
        return self._center + self._scale * torch.tanh(net(x))

    def _q(self, net: StackedMLP, x: torch.Tensor, a: torch.Tensor, first: bool = False) -> torch.Tensor:
        """Every critic's value of ``(x, a)`` (``(P, B, ...)`` each), ``(n_critics, P, B)``; with ``first``,
        only the first critic's, ``(P, B)``."""
        xa = torch.cat([x, (a - self._center) / self._scale], -1)
        if first:
            return net(xa, rows=slice(0, self.P)).squeeze(-1)
        if self.n_critics > 1:
            xa = xa.repeat(self.n_critics, 1, 1)
        return net(xa).squeeze(-1).view(self.n_critics, self.P, -1)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = True, rng=None) -> np.ndarray:
        """The actors' actions for ``obs`` ``(P, B, obs_dim)`` (evaluation is always noise-free)."""
        a = self._mu(self.actor, self._norm(torch.as_tensor(obs, dtype=torch.float32, device=self.device)))
        # a failed member's NaN never reaches the environment (Population._mark_failed)
        return self._numpy(torch.maximum(torch.minimum(torch.nan_to_num(a, nan=0.0), self._high), self._low))

    def _explore(self, x: torch.Tensor) -> torch.Tensor:
        c = self.config
        a = self._mu(self.actor, x)
        if c.noise == "ou":
            self._ou += -c.ou_theta * self._ou + c.noise_sigma * self.rng.normal(*self._ou.shape[1:])
            noise = self._ou
        else:
            noise = c.noise_sigma * self.rng.normal(*a.shape[1:])
        scaled = noise * self._scale
        self._noise = scaled
        # nan_to_num: a failed member's NaN never reaches the environment (Population._mark_failed)
        return torch.maximum(torch.minimum(torch.nan_to_num(a + scaled, nan=0.0), self._high), self._low)

    # -- one iteration -----------------------------------------------------------------------------
    def _rollout_and_update(self, obs_np: np.ndarray) -> list[EpisodeSummary]:
        c = self.config
        P, N, D = self.P, self.N, self.obs_dim
        T = c.steps_per_iteration // N
        bufs = self.venv.bufs
        episodes: list[EpisodeSummary] = []
        P_zero = torch.zeros(P, dtype=torch.float64, device=self.device)
        self._acc = {k: P_zero.clone() for k in ("critic_loss", "q_mean", "target_q_mean", "actor_loss",
                                                  "noise_sq", "noise_ran")}
        self._acc.update(critic_n=0, actor_n=0, noise_n=0)
        self._ou.zero_()
        clock = time.perf_counter
        t_env = t_upd = 0.0
        t_start = clock()
        for t in range(T):
            raw = self._tensor(obs_np).view(P, N, D).clone()
            if self.obs_rms is not None:
                self.obs_rms.update(raw)
            self._noise = None
            if self.env_steps[0] < c.learning_starts:
                u = self.rng.uniform(N, self.act_dim)
                a = self._low + u * (self._high - self._low)
            else:
                with torch.no_grad():
                    a = self._explore(self._norm(raw))
            t0 = clock()
            episodes.extend(self.venv.step(self._numpy(a.reshape(P * N, -1))))
            t_env += clock() - t0
            if self._noise is not None:
                self._count_noise(self._noise, a)
            rew = self._tensor(bufs["rew"]).view(P, N).float()
            term = self._tensor(bufs["term"]).view(P, N)
            trunc = self._tensor(bufs["trunc"]).view(P, N)
            done = term | trunc
            nxt = self._tensor(obs_np).view(P, N, D).clone()
            if done.any():
                final = self._tensor(bufs["final_obs"]).view(P, N, D)
                nxt[done] = final[done]
            next_ag = None
            if self.buffer.goal_dim:
                next_ag = self._tensor(bufs["ag"]).view(P, N, -1).clone()
                if done.any():
                    next_ag[done] = self._tensor(bufs["final_ag"]).view(P, N, -1)[done]
            # the buffer ends an episode at ``done``, and by itself where one was cut (a stored obs that is
            # not its stream's previous next_obs); episodes that run on across iterations stay whole
            stored = self._tensor(bufs["executed"]).view(P, N, -1).float() if self.replay_executed else a
            self.buffer.add(raw, nxt, stored, rew, term.float(), done, next_ag)
            if c.noise == "ou" and done.any():
                self._ou[done] = 0.0
            self.env_steps += N
            if self.env_steps[0] >= c.learning_starts and t % c.train_freq == 0 and self.buffer.size > 0:
                t0 = clock()
                for _ in range(c.gradient_steps):
                    self._train_step()
                t_upd += clock() - t0
        self.timings["train_env"] += t_env
        self.timings["update"] += t_upd
        self.timings["train_policy"] += clock() - t_start - t_env - t_upd
        acc, nan = self._acc, torch.full((P,), float("nan"), dtype=torch.float64, device=self.device)

        def mean(key: str, n: int) -> np.ndarray:
            return self._numpy(acc[key] / n if n else nan).copy()

        self.metrics = {"actor_loss": mean("actor_loss", acc["actor_n"]),
                        "critic_loss": mean("critic_loss", acc["critic_n"]),
                        "q_mean": mean("q_mean", acc["critic_n"]),
                        "target_q_mean": mean("target_q_mean", acc["critic_n"]),
                        "noise_std": self._noise_std(),
                        "replay_fill": np.full(P, self.buffer.size / self.buffer.C)}
        return episodes

    @torch.no_grad()
    def _count_noise(self, scaled: torch.Tensor, a: torch.Tensor) -> None:
        """Add the step's exploration noise ``scaled`` ``(P, N, act_dim)`` that reached the environment to the
        sums of ``noise_std``; ``a`` is the action the step sent (see :data:`OFFPOLICY_METRICS`)."""
        acc = self._acc
        if acc is None:
            return
        if self.guide == "jumpstart":  # the learner's steps: those whose executed action is the one sent
            P, N = self.P, self.N
            executed = self._tensor(self.venv.bufs["executed"]).view(P, N, -1)
            ran = (executed == a.double()).all(-1).double()
            acc["noise_sq"] += (scaled.pow(2).mean(-1).double() * ran).sum(1)
            acc["noise_ran"] += ran.sum(1)
            return
        sq = scaled.pow(2).flatten(1).mean(1).double()
        if self.guide == "blend":  # the environment receives (1 - alpha) a + alpha g
            sq = sq * torch.as_tensor((1.0 - self.alphas) ** 2, dtype=torch.float64, device=self.device)
        acc["noise_sq"] += sq
        acc["noise_n"] += 1

    def _noise_std(self) -> np.ndarray:
        """``noise_std`` of the iteration, per member (NaN where no noise reached the environment)."""
        acc = self._acc
        assert acc is not None
        nan = torch.full_like(acc["noise_sq"], float("nan"))
        if self.guide == "jumpstart":
            mean = torch.where(acc["noise_ran"] > 0, acc["noise_sq"] / acc["noise_ran"], nan)
        else:
            mean = acc["noise_sq"] / acc["noise_n"] if acc["noise_n"] else nan
        return np.sqrt(self._numpy(mean).copy())

    def _sample_batch(self) -> dict[str, torch.Tensor]:
        c = self.config
        env, pos = self.buffer.sample(c.batch_size, self.rng)
        if c.her:
            p = c.n_sampled_goal / (c.n_sampled_goal + 1)
            relabel = self.rng.uniform(c.batch_size) < p
            return self.buffer.her_batch(env, pos, relabel, self.rng, self._compute_reward)
        return {k: self.buffer.gather(k, env, pos) for k in ("obs", "next_obs", "action", "reward", "terminated")}

    def _train_step(self) -> None:
        c = self.config
        b = self._sample_batch()
        x, x2 = self._norm(b["obs"]), self._norm(b["next_obs"])
        # the forward passes in the update's precision (a context of its own per optimiser: autocast keeps a
        # bf16 copy of each weight for its whole context, and the critic's weights change before the actor's
        # loss reads them); the backward passes follow the forward's dtypes
        with torch.no_grad(), update_autocast(c.precision, self.device):
            a2 = self._mu(self.actor_target, x2)
            if c.algo == "td3":
                eps = self.rng.normal(*a2.shape[1:]) * c.target_policy_noise
                eps = eps.clamp(-c.target_noise_clip, c.target_noise_clip) * self._scale
                a2 = torch.maximum(torch.minimum(a2 + eps, self._high), self._low)
            q2 = self._q(self.critic_target, x2, a2).min(0).values
            target = b["reward"] + c.gamma * (1.0 - b["terminated"]) * q2
        with update_autocast(c.precision, self.device):
            qs = self._q(self.critic, x, b["action"])
        critic_loss = ((qs - target) ** 2).mean(2).sum(0)  # each critic's mean squared error, summed: (P,)
        self.critic_opt.zero_grad()
        critic_loss.sum().backward()
        self.critic_opt.step()
        self.updates += 1
        acc = self._acc
        if acc is not None:
            acc["critic_loss"] += critic_loss.detach().double()
            acc["q_mean"] += qs[0].detach().mean(1).double()
            acc["target_q_mean"] += target.mean(1).double()
            acc["critic_n"] += 1
        if c.algo == "ddpg" or self.updates % c.policy_delay == 0:
            with update_autocast(c.precision, self.device):
                actor_loss = -self._q(self.critic, x, self._mu(self.actor, x), first=True).mean(1)
            self.actor_opt.zero_grad()
            actor_loss.sum().backward()
            self.actor_opt.step()
            if acc is not None:
                acc["actor_loss"] += actor_loss.detach().double()
                acc["actor_n"] += 1
            for p in self.critic_params:  # the actor's backward also reached the critic
                p.grad = None
            self._polyak()

    @torch.no_grad()
    def _polyak(self) -> None:
        tau = self.config.tau
        for dparams, sparams in self._polyak_pairs:
            torch._foreach_mul_(dparams, 1.0 - tau)
            torch._foreach_add_(dparams, sparams, alpha=tau)

    # -- state -------------------------------------------------------------------------------------
    def _member_tensors(self) -> dict[str, torch.Tensor]:
        out: dict[str, torch.Tensor] = {}
        P, K = self.P, self.n_critics
        for name, net in (("actor", self.actor), ("actor_target", self.actor_target)):
            for pname, p in net.named_parameters():
                out[f"{name}.{pname}"] = p.data
        # critic k's tensors as views of its rows of the stacked critics, named as one network per critic
        for name, net in (("critic{k}", self.critic), ("critic{k}_target", self.critic_target)):
            for k in range(K):
                for pname, p in net.named_parameters():
                    out[f"{name.format(k=k)}.{pname}"] = p.data[k * P:(k + 1) * P]
        for j, (m, v) in enumerate(zip(self.actor_opt.m, self.actor_opt.v)):
            out[f"actor_adam.m{j}"], out[f"actor_adam.v{j}"] = m, v
        out["actor_adam.lr"] = self.actor_opt.lr
        n = len(self.critic_opt.m)  # critic k's moment of parameter l was moment k * n + l of one list per critic
        for k in range(K):
            for j, (m, v) in enumerate(zip(self.critic_opt.m, self.critic_opt.v)):
                out[f"critic_adam.m{k * n + j}"] = m[k * P:(k + 1) * P]
                out[f"critic_adam.v{k * n + j}"] = v[k * P:(k + 1) * P]
        out["critic_adam.lr"] = self.critic_opt.lr
        if self.obs_rms is not None:
            out["obs_rms.mean"], out["obs_rms.var"], out["obs_rms.count"] = (
                self.obs_rms.mean, self.obs_rms.var, self.obs_rms.count)
        return out

    def get_member_state(self, i: int) -> dict[str, torch.Tensor]:
        state = super().get_member_state(i)
        if self.config.exploit_copies_buffer:
            state.update({f"buffer.{k}": v for k, v in self.buffer.member_state(i).items()})
        return state

    @torch.no_grad()
    def set_member_state(self, i: int, state: dict[str, torch.Tensor]) -> None:
        super().set_member_state(i, {k: v for k, v in state.items() if not k.startswith("buffer.")})
        buf = {k[len("buffer."):]: v for k, v in state.items() if k.startswith("buffer.")}
        if buf:
            self.buffer.load_member_state(i, buf)

    def _extra_state(self) -> dict:
        return {"actor_t": self.actor_opt.t, "critic_t": self.critic_opt.t, "updates": self.updates,
                "buffer": self.buffer.state_dict(), "ou": cpu_copy(self._ou)}

    def _load_extra_state(self, state: dict) -> None:
        self.actor_opt.t = int(state["actor_t"])
        self.critic_opt.t = int(state["critic_t"])
        self.updates = int(state["updates"])
        self.buffer.load_state_dict(state["buffer"])
        self._ou.copy_(state["ou"])

    def close(self) -> None:
        super().close()
        reward_env = getattr(self, "_reward_env", None)
        if reward_env is not None:
            reward_env.close()
            self._reward_env = None



def _warn_if_replay_exceeds_memory(buffer: ReplayBuffer, config: OffPolicyConfig) -> None:
    """Warn at start, with the numbers, when the replay buffers will not fit in memory once full.

    The buffers' pages are only backed as they fill (``buffers.py``), so a run starts either way; this
    says how far it can get (as SB3 warns for its replay buffer).
    """
    import warnings

    need = buffer.nbytes()
    from ..system import available_memory_bytes

    avail = available_memory_bytes()
    if avail is None or need <= avail:
        return
    fits = max(1, int(config.buffer_size * avail / need))
    warnings.warn(
        f"the replay buffers need {need / 2**30:.1f} GiB when full ({buffer.P} members x {config.buffer_size:,} "
        f"transitions), but only {avail / 2**30:.1f} GiB of memory is available; reduce {config.algo}.buffer_size "
        f"(e.g. --set {config.algo}.buffer_size={fits // 2}) or the population", stacklevel=3)


def estimate_memory(cfg: Any, config: OffPolicyConfig, obs_dim: int, act_dim: int,
                    goal_dim: int = 0) -> dict[str, float]:
    """Bytes a DDPG or TD3 population of the spec ``cfg`` holds at its largest: ``networks`` (weights,
    gradients and two Adam moments of the actor, the critic(s) and their targets) and ``replay`` (the
    replay buffers as far as the run fills them, with HER's goals). The descriptor's estimate
    (``assistrl.algorithms``)."""
    from .config import network_parameters

    P, S = int(cfg.population), int(cfg.steps_per_iteration)
    params = network_parameters(obs_dim, tuple(config.hidden_sizes), act_dim)
    nets = 2 * (1 + config.critics)  # the actor and each critic, and a target of each
    her = bool(config.her)
    per_transition = 4 * (2 * obs_dim + act_dim + 2 + (goal_dim if her else 0)) + (16 if her else 0)
    filled = min(int(config.buffer_size), int(cfg.iterations) * S)
    return {"networks": float(P * params * nets * 4 * 4), "rollouts": 0.0, "replay": float(P * filled * per_transition)}


def check_env(config: OffPolicyConfig, env: Any) -> None:
    """Refuse (one line) HER on an environment without goals: ``her = true`` relabels ``achieved_goal``
    and ``desired_goal``, which only Dict goal observations have."""
    import gymnasium as gym

    if config.her and not isinstance(env.observation_space, gym.spaces.Dict):
        raise ValueError(f"{config.algo}.her = true needs a goal-based environment (Dict observations with "
                         f"achieved_goal and desired_goal); {env.spec.id if env.spec else env} is not one")
