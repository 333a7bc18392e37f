"""PPO for a whole population at once (discrete and continuous actions), on stacked networks.

Read top to bottom, one iteration is:

1. **rollout**: ``T = steps_per_iteration / num_envs`` steps of every member's ``num_envs``
   environments; one stacked forward pass gives every member's actions, values and log-probabilities.
   A time-limit truncation is bootstrapped (``r += gamma * V(final_obs)``); a termination is not.
2. **advantages**: GAE(lambda) per member, from the stored values and the value of the last
   observation.
3. **update**: ``update_epochs`` passes over the rollout in ``num_minibatches`` minibatches. Each
   member's loss (clipped surrogate + ``vf_coef`` * value loss (0.5 x MSE) - ``ent_coef`` * entropy) is a mean
   over its own minibatch, advantages are normalised per member, and gradients are clipped per member.
   The loss's gradient is written out by hand and the parameters live in one flat buffer, so a
   minibatch update of the whole population is a few dozen large operations (``ppo_grad.py``,
   checked against autograd in ``tests/test_numerics.py``).

The rollout is sized to the paper's iteration of 4,000 steps per member. The other defaults were
chosen on LunarLander-v3 *without assist* (alpha = 0, so the choice is neutral to every assist claim),
among four settings, 4 members x 40 iterations each (``docs/ppo_defaults.md``): SB3's generic
defaults with 500-sample minibatches reached a mean training return of -12; SB3-zoo's LunarLander
discounting (gamma 0.999, lambda 0.98) +26; that plus 125-sample minibatches (320 gradient steps per
iteration) +78, the default here. ``benchmarks/ppo_parity.py`` runs SB3's PPO with the same values
(SB3's ``vf_coef`` halved, for its MSE value loss).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from pydantic import Field

from ..validation import is_int, is_real
from .base import Population
from .config import AlgoConfig, HiddenSizes
from .nets import RunningMeanStd, StackedMLP
from .onpolicy import learner_spec
from .ppo_grad import FlatAdam, FlatParams, clip_rows_, ppo_minibatch
from .rng import MemberRNG
from .vec_env import EnvSpec, EpisodeSummary

__all__ = ["PPO_METRICS", "PPOConfig", "PPOPopulation", "Rollout", "estimate_memory"]

#: the diagnostics an iteration reports per member (``metrics.csv``), means over its minibatch updates:
#: losses as optimised (``value_loss`` is 0.5 x MSE, CleanRL's convention), ``approx_kl`` the
#: ``(ratio - 1) - log ratio`` estimator, ``clip_fraction`` the share of samples whose ratio left
#: [1 - clip, 1 + clip], ``grad_norm`` the member's gradient norm before clipping,
#: ``explained_variance`` of the rollout's returns by the values before the update, ``epochs`` the
#: passes actually run (fewer than ``update_epochs`` when ``target_kl`` stopped the member).
PPO_METRICS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance",
               "grad_norm", "learning_rate", "epochs")

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


@dataclass
class Rollout:
    """One iteration's experience, every tensor ``(T, P, N, ...)`` (time, member, environment)."""

    obs: torch.Tensor  # normalised observations the policy saw
    actions: torch.Tensor
    logp: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor  # with the bootstrap of truncated episodes added
    dones: torch.Tensor  # 1 where the episode ended at this step (terminated or truncated)
    advantages: torch.Tensor
    returns: torch.Tensor
    episodes: list[EpisodeSummary]


class PPOConfig(AlgoConfig):
    """PPO hyperparameters (per member). Every field is a documented default; the ``[ppo]`` table of a spec."""

    _label: ClassVar[str] = "ppo"

    steps_per_iteration: int = Field(4000, description=(
        "environment steps per member per iteration (the paper's RLlib PPO used 4,000)"))
    num_envs: int = Field(4, description=(
        "environments per member; ``steps_per_iteration`` must be a multiple of it"))
    learning_rate: float = Field(3e-4, description="Adam learning rate (SB3: 3e-4)")
    gamma: float = Field(0.999, description=(
        "discount factor (0.999 as in SB3-zoo's LunarLander setting: the +100 landing bonus comes late)"))
    gae_lambda: float = Field(0.98, description="GAE lambda (SB3-zoo's LunarLander setting)")
    update_epochs: int = Field(10, description="passes over each rollout (SB3: 10)")
    num_minibatches: int = Field(32, description=(
        "minibatches per pass; minibatch size = steps_per_iteration / num_minibatches (here 125)"))
    clip_coef: float = Field(0.2, description="surrogate clipping epsilon")
    ent_coef: float = Field(0.01, description=(
        "entropy bonus coefficient (SB3: 0.0; 0.01 keeps LunarLander exploring)"))
    vf_coef: float = Field(0.5, description=(
        "value loss coefficient; the value loss is 0.5 x MSE (CleanRL's convention). SB3's is the MSE itself,"
        " so the SB3 equivalent of a vf_coef here is half of it (benchmarks/ppo_parity.py)"))
    max_grad_norm: float = Field(0.5, description="gradient-norm clip, per member")
    norm_adv: bool = Field(True, description="normalise advantages per member and minibatch")
    normalize_obs: bool = Field(False, description="running observation normalisation per member")
    hidden_sizes: HiddenSizes = Field((64, 64), description=(
        "hidden layer widths of the actor and of the critic (separate networks)"))
    activation: Literal["tanh", "relu"] = Field("tanh", description="hidden activation, \"tanh\" or \"relu\"")
    log_std_init: float = Field(0.0, description=(
        "initial log standard deviation of the Gaussian policy (continuous actions)"))
    target_kl: float | None = Field(None, description=(
        "stop a member's epochs for this iteration once a minibatch's approx_kl exceeds 1.5 x target_kl "
        "(SB3's rule, per member: the other members go on); None: off"))

    def _check(self) -> None:
        need = self._need
        need(is_int(self.num_envs) and self.num_envs >= 1, "num_envs", "an integer >= 1")
        need(is_int(self.steps_per_iteration) and self.steps_per_iteration >= self.num_envs
             and self.steps_per_iteration % self.num_envs == 0, "steps_per_iteration",
             f"a positive multiple of num_envs ({self.num_envs})")
        need(self.learning_rate > 0, "learning_rate", "> 0")
        need(0 < self.gamma <= 1, "gamma", "in (0, 1]")
        need(0 <= self.gae_lambda <= 1, "gae_lambda", "in [0, 1]")
        need(is_int(self.update_epochs) and self.update_epochs >= 1, "update_epochs", "an integer >= 1")
        need(is_int(self.num_minibatches) and 1 <= self.num_minibatches <= self.steps_per_iteration,
             "num_minibatches", "an integer in [1, steps_per_iteration]")
        need(self.clip_coef > 0, "clip_coef", "> 0")
        need(self.ent_coef >= 0, "ent_coef", ">= 0")
        need(self.vf_coef >= 0, "vf_coef", ">= 0")
        need(self.max_grad_norm > 0, "max_grad_norm", "> 0")
        need(len(self.hidden_sizes) >= 1 and all(int(h) >= 1 for h in self.hidden_sizes), "hidden_sizes",
             "one or more positive widths")
        need(self.activation in ("tanh", "relu"), "activation", '"tanh" or "relu"')
        need(self.target_kl is None or (is_real(self.target_kl) and math.isfinite(self.target_kl)
                                        and self.target_kl > 0),
             "target_kl", "a finite number > 0, or absent (off)")


class PPOPopulation(Population):
    """``P`` PPO agents trained side by side, each with its own alpha.

    PPO learns only from its own steps: under a jump-start guide (``mode="jumpstart"``) the guide's steps
    are part of the environment for it (``sees_guide_steps = False``: they run inside each reset, its
    episode starts at the handover, and the time limit still counts them), whether it is given an
    environment id or an :class:`EnvSpec` (run with ``hide_guide=True`` whatever its own says); under
    ``mode="blend"`` its action's influence is scaled by ``1 - alpha``, a change of the dynamics like any
    assist's.

    ``diagnostics = False`` (class or instance attribute) skips the per-minibatch diagnostics
    (their metrics are then NaN); ``benchmarks/logging_overhead.py`` uses it to measure their cost.

    >>> from assistrl.trainer import PPOPopulation, PPOConfig
    >>> pop = PPOPopulation("LunarLander-v3", population=2, config=PPOConfig(steps_per_iteration=64, num_envs=2,
    ...                     num_minibatches=2, update_epochs=1), seed=0)
    >>> pop.set_alphas([0.0, 0.1])
    >>> stats = pop.train_iteration()
    >>> pop.evaluate(episodes=1).mean_return.shape
    (2,)
    >>> pop.close()

    :param env: an environment id with an assist, or an :class:`EnvSpec` (run with ``hide_guide=True``)
    :param population: number of members
    :param config: PPO hyperparameters (:class:`PPOConfig`)
    :param seed: run seed
    :param num_workers: environment worker processes (0: step in this process)
    :param eval_episodes: default evaluation episodes per member
    :param device: where the members' tensors live (``"cpu"``, ``"cuda"``, ``"cuda:N"``, ``"auto"``;
        :class:`~assistrl.trainer.base.Population`)
    """

    #: a jump-start guide's steps run inside each reset: PPO's rollouts hold its own steps only
    sees_guide_steps = False

    def __init__(self, env: str | EnvSpec, population: int, config: PPOConfig | None = None, seed: int = 0,
                 num_workers: int = 0, eval_episodes: int = 10, deterministic_eval: bool = True,
                 env_kwargs: dict | None = None, members=None, device: str | torch.device = "cpu"):
        self.config = config = config or PPOConfig()
        config.validate()
        super().__init__(learner_spec(env, self.sees_guide_steps), population, config.num_envs, seed=seed,
                         num_workers=num_workers, eval_episodes=eval_episodes, deterministic_eval=deterministic_eval,
                         env_kwargs=env_kwargs, members=members, device=device)
        P, hid, dev = self.P, tuple(config.hidden_sizes), self.device
        out = int(self.action_space.n) if self.discrete else self.act_dim
        gens = [self.rng.init_generator(k) for k in range(P)]  # each member's actor, then its critic
        self.actor = StackedMLP(P, (self.obs_dim, *hid, out), config.activation, out_gain=0.01, generator=gens,
                                device=dev)
        self.critic = StackedMLP(P, (self.obs_dim, *hid, 1), config.activation, out_gain=1.0, generator=gens,
                                 device=dev)
        self.log_std = torch.nn.Parameter(torch.full((P, self.act_dim), float(config.log_std_init), device=dev))
        self.params = [*self.actor.parameters(), *self.critic.parameters()]
        if not self.discrete:
            self.params.append(self.log_std)
        # every parameter becomes a view of one (P, n) buffer, the update's gradient is one (P, n) tensor
        self._flat = FlatParams(self.params)
        self.optimizer = FlatAdam(self._flat, torch.full((P,), float(config.learning_rate), dtype=torch.float64,
                                                         device=dev))
        self.obs_rms = RunningMeanStd(P, self.obs_dim, device=dev) if config.normalize_obs else None
        if not self.discrete:
            self._low = torch.as_tensor(self.action_space.low, dtype=torch.float32, device=dev)
            self._high = torch.as_tensor(self.action_space.high, dtype=torch.float32, device=dev)

    # -- networks ----------------------------------------------------------------------------------
    def _norm(self, obs: torch.Tensor) -> torch.Tensor:
        return self.obs_rms.normalize(obs) if self.obs_rms is not None else obs

    # The policy's distribution is written out by hand (categorical via log-softmax, diagonal Gaussian)
    # rather than with torch.distributions: on these tiny batches the distribution objects' argument
    # checks and broadcasting cost more than the network itself (measured: about a third of the
    # rollout's policy time).
    #: compute the per-minibatch diagnostics of :data:`PPO_METRICS` (see the class docstring)
    diagnostics: bool = True

    def _logp_all(self, x: torch.Tensor) -> torch.Tensor:
        """Discrete: log-probabilities of every action ``(P, B, n)``; continuous: the mean ``(P, B, d)``."""
        out = self.actor(x)
        return out.log_softmax(-1) if self.discrete else out

    def _sample(self, head: torch.Tensor, rng: MemberRNG | None = None, noise: torch.Tensor | None = None
                ) -> torch.Tensor:
        """An action per row of ``head`` ``(P, B, ...)``, member ``i``'s drawn from its own stream.

        ``noise``: the numbers to use instead of drawing them from ``rng``, as ``rng.uniform(B, 1)``
        (discrete) or ``rng.normal(B, act_dim)`` (continuous) would have drawn them."""
        rng = self.rng if rng is None else rng
        if self.discrete:
            # inverse CDF; u is scaled to the float32 total (often 1 - 1e-7), so that an action of
            # probability 0 is never drawn, at either end (tests/test_numerics.py)
            cdf = head.exp().cumsum(-1)
            u = (rng.uniform(*head.shape[1:-1], 1) if noise is None else noise) * cdf[..., -1:]
            return (cdf <= u).sum(-1)
        if noise is None:
            noise = rng.normal(*head.shape[1:])
        return head + self.log_std.exp().unsqueeze(1) * noise

    def _logp(self, head: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        if self.discrete:
            return head.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        log_std = self.log_std.unsqueeze(1)
        z = (actions - head) * torch.exp(-log_std)
        return (-0.5 * z.pow(2) - log_std - _HALF_LOG_2PI).sum(-1)

    def _entropy(self, head: torch.Tensor) -> torch.Tensor:
        if self.discrete:
            return -(head.exp() * head).sum(-1)
        return (0.5 + _HALF_LOG_2PI + self.log_std).sum(-1).unsqueeze(1).expand(head.shape[:-1])

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False, rng: MemberRNG | None = None) -> np.ndarray:
        x = self._norm(torch.as_tensor(obs, dtype=torch.float32, device=self.device))
        head = self._logp_all(x)
        if deterministic:
            a = head.argmax(-1) if self.discrete else head
        else:
            a = self._sample(head, rng)
        return self._numpy(a) if self.discrete else self._numpy(self._env_action(a))

    def _env_action(self, a: torch.Tensor) -> torch.Tensor:
        """A continuous action as the environment gets it: inside the bounds, and finite (a failed member's
        NaN becomes 0; see Population._mark_failed)."""
        return torch.maximum(torch.minimum(torch.nan_to_num(a, nan=0.0), self._high), self._low)

    def value(self, obs_normed: torch.Tensor) -> torch.Tensor:
        return self.critic(obs_normed).squeeze(-1)

    @torch.no_grad()
    def _joint_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The actor and the critic as one network of twice the width, for the rollout's inference: the
        first layers side by side (both read the observation), the later ones block-diagonal, the output
        the actor's head followed by the value. One forward pass then gives both, in half the operations
        of two (the rollout's batches are a few rows, so the cost is per operation, not per FLOP). A
        copy of the weights, taken at the start of each rollout (they do not change during it).

        The output is padded with zero columns to a multiple of 4: torch's CPU batched matmul rounds
        some narrow widths (measured: 5, 6, 7, 9) differently depending on the number of matrices in
        the batch, and a member's numbers must not depend on how many members share its process."""
        layers = []
        last = len(self.actor._layers) - 1
        for k, ((wa, ba), (wc, bc)) in enumerate(zip(self.actor._layers, self.critic._layers)):
            (i_a, o_a), (i_c, o_c) = wa.shape[1:], wc.shape[1:]
            width = o_a + o_c if k != last else -(-(o_a + o_c) // 4) * 4
            w = torch.zeros(self.P, i_a if k == 0 else i_a + i_c, width, device=self.device)
            b = torch.zeros(self.P, 1, width, device=self.device)
            w[:, :i_a, :o_a] = wa
            w[:, (0 if k == 0 else i_a):, o_a:o_a + o_c] = wc
            b[:, :, :o_a], b[:, :, o_a:o_a + o_c] = ba, bc
            layers.append((w, b))
        return layers

    def _head_and_value(self, layers: list[tuple[torch.Tensor, torch.Tensor]],
                        x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's head (as :meth:`_logp_all`) and the value of ``x`` through :meth:`_joint_layers`."""
        last = len(layers) - 1
        for k, (w, b) in enumerate(layers):
            x = torch.baddbmm(b, x, w)
            if k != last:
                x = self.actor.act(x)
        out = self.actor.sizes[-1]
        head, value = x[..., :out], x[..., out]
        return (head.log_softmax(-1) if self.discrete else head), value

    # -- one iteration -----------------------------------------------------------------------------
    def _rollout_and_update(self, obs_np: np.ndarray) -> list[EpisodeSummary]:
        rollout = self.collect_rollout(obs_np)
        t = time.perf_counter()
        self.update(rollout)
        self.timings["update"] += time.perf_counter() - t
        return rollout.episodes

    @torch.no_grad()
    def collect_rollout(self, obs_np: np.ndarray) -> Rollout:
        """Step every member's environments ``T`` times; returns the rollout with GAE advantages.

        A step's torch work is only what needs torch: the forward pass, the action's draw and its
        log-probability. Everything else is kept out of the per-step path, since on these batches of a
        few rows each torch operation costs its dispatch, not its arithmetic (docs/performance.md):

        - the observation tensors of each group are views of the environments' buffer, made once;
        - the group's random numbers for the whole rollout are drawn at its start, in the order the
          steps would draw them, so every member gets the same numbers as step-by-step draws give;
        - rewards and episode ends are copied into numpy arrays and turned into tensors once, at the end
          (a truncated episode's bootstrapped reward is computed at its step, as before, and written over);
        - each step's tensors are kept in lists and stacked once, at the end.

        The values stored are the same bits as writing each step into preallocated tensors gave
        (``tests/test_trainer.py`` checks a rollout against that step-by-step reference).
        """
        c = self.config
        P, N, D = self.P, self.N, self.obs_dim
        T = c.steps_per_iteration // N
        dev = self.device
        bufs, venv = self.venv.bufs, self.venv
        clock = time.perf_counter
        t_start, t_env = clock(), 0.0
        joint = self._joint_layers()
        groups = self._env_groups
        on_cpu = dev.type == "cpu"
        # on CPU a view of the buffer, made once (the environments write each step into the same memory)
        raws = [self._tensor(obs_np).view(P, N, D)[:, sl] for sl in groups] if on_cpu else []
        # every step's draws, in the order of the steps and, within a step, of the groups
        if self.discrete:
            noise = self.rng.uniform(T, N, 1)
        else:
            noise = self.rng.normal(T, N, self.act_dim)
        rew_np = np.zeros((T, P, N), dtype=np.float64)
        term_np = np.zeros((T, P, N), dtype=bool)
        trunc_np = np.zeros((T, P, N), dtype=bool)
        rew_src: np.ndarray = bufs["rew"].reshape(P, N)
        term_src: np.ndarray = bufs["term"].reshape(P, N)
        trunc_src: np.ndarray = bufs["trunc"].reshape(P, N)
        boot_rewards: list[tuple[int, slice, torch.Tensor]] = []
        kept: list[dict[str, list[torch.Tensor]]] = [{"obs": [], "actions": [], "logp": [], "values": []}
                                                      for _ in groups]
        episodes: list[EpisodeSummary] = []
        copy_obs = self.obs_rms is None  # the policy then sees the buffer itself, which the next step overwrites

        def act(t: int, g: int, sl: slice) -> None:
            """Choose group ``g``'s actions for step ``t`` and start stepping its environments."""
            raw = raws[g] if on_cpu else self._tensor(obs_np).view(P, N, D)[:, sl]
            if self.obs_rms is not None:
                self.obs_rms.update(raw)
            x = self._norm(raw)
            head, value = self._head_and_value(joint, x)
            a = self._sample(head, noise=noise[:, t, sl])
            out = kept[g]
            out["obs"].append(x.clone() if copy_obs else x)
            out["logp"].append(self._logp(head, a))
            out["actions"].append(a)
            out["values"].append(value)
            if self.discrete:
                env_actions = self._numpy(a.reshape(-1))
            else:
                env_actions = self._numpy(self._env_action(a).reshape(-1, self.act_dim))
            venv.step_async(g, env_actions)

        def record(t: int, g: int, sl: slice) -> float:
            """Wait for group ``g``'s step ``t`` and store its rewards and episode ends."""
            t0 = clock()
            episodes.extend(venv.step_wait(g))
            waited = clock() - t0
            rew, term, trunc = rew_src[:, sl], term_src[:, sl], trunc_src[:, sl]  # numpy views
            rew_np[t, :, sl] = rew
            term_np[t, :, sl] = term
            trunc_np[t, :, sl] = trunc
            if trunc.any():
                boot = np.logical_and(trunc, np.logical_not(term))
                if boot.any():
                    # a time-limit truncation is bootstrapped with the value of the episode's last
                    # observation; a termination is not (its future is worth nothing)
                    final = self._norm(self._tensor(bufs["final_obs"]).view(P, N, D)[:, sl])
                    rew_t = self._tensor(np.ascontiguousarray(rew)).float()
                    boot_rewards.append((t, sl, rew_t + c.gamma * self.value(final) * self._tensor(boot)))
            return waited

        # the two halves of every member's environments take turns: while the workers step one
        # half, this process computes the other half's actions (see PopulationVecEnv.set_groups)
        for g, sl in enumerate(groups):
            act(0, g, sl)
        for t in range(T):
            for g, sl in enumerate(groups):
                t_env += record(t, g, sl)
                if t + 1 < T:
                    act(t + 1, g, sl)

        def stacked(name: str) -> torch.Tensor:  # (T, P, N, ...) from each group's (P, n_g, ...) per step
            parts = [torch.stack(k[name]) for k in kept]
            return parts[0] if len(parts) == 1 else torch.cat(parts, 2)

        rewards = self._tensor(rew_np).float()
        for t, sl, value in boot_rewards:
            rewards[t, :, sl] = value
        values, dones = stacked("values"), self._tensor(term_np | trunc_np).float()
        advantages = self._gae(rewards, values, dones, self.value(self._norm(self._tensor(obs_np).view(P, N, D))))
        self.env_steps += T * N
        self.timings["train_env"] += t_env
        self.timings["train_policy"] += clock() - t_start - t_env
        return Rollout(obs=stacked("obs"), actions=stacked("actions"), logp=stacked("logp"), values=values,
                       rewards=rewards, dones=dones, advantages=advantages, returns=advantages + values,
                       episodes=episodes)

    def _gae(self, rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor,
             next_value: torch.Tensor) -> torch.Tensor:
        """GAE(lambda) advantages ``(T, P, N)``; ``next_value`` is the value of the observation after the last
        step."""
        c = self.config
        advantages = torch.zeros_like(values)
        last = torch.zeros_like(next_value)
        T = values.shape[0]
        for t in reversed(range(T)):
            nv = next_value if t == T - 1 else values[t + 1]
            notdone = 1.0 - dones[t]
            delta = rewards[t] + c.gamma * nv * notdone - values[t]
            last = delta + c.gamma * c.gae_lambda * notdone * last
            advantages[t] = last
        return advantages

    def update(self, rollout: Rollout) -> None:
        """``update_epochs`` passes of minibatch PPO updates over ``rollout``, every member at once.

        Leaves the iteration's diagnostics per member in :attr:`metrics` (see :data:`PPO_METRICS`).
        """
        with torch.no_grad():  # how much of the return's variance the critic explained before the update
            v, ret = rollout.values.transpose(0, 1).reshape(self.P, -1), rollout.returns.transpose(0, 1).reshape(self.P,
                                                                                                                 -1)
            var = ret.var(1)
            ev = torch.where(var > 0, 1 - (ret - v).var(1) / var, torch.full_like(var, float("nan")))
        self._update(rollout.obs, rollout.actions, rollout.logp, rollout.advantages, rollout.returns)
        self.metrics["explained_variance"] = self._numpy(ev).astype(np.float64)

    def _update(self, obs, act, logp_old, adv, ret) -> None:
        c = self.config
        P = self.P
        B = obs.shape[0] * obs.shape[2]

        def flat(x):  # (T, P, N, ...) -> (P, T*N, ...)
            return x.transpose(0, 1).reshape(P, B, *x.shape[3:])

        obs, act, logp_old, adv, ret = map(flat, (obs, act, logp_old, adv, ret))
        dev = self.device
        rows = torch.arange(P, device=dev).unsqueeze(1)
        mb = B // c.num_minibatches
        # diagnostics, summed over the minibatch updates each member took (SB3 / CleanRL report means):
        # policy loss, value loss, entropy, approx_kl, clip fraction, grad norm
        sums = torch.zeros(6, P, dtype=torch.float64, device=dev)
        updates = torch.zeros(P, dtype=torch.float64, device=dev)
        # members still updating (target_kl stops them one by one)
        active = torch.ones(P, dtype=torch.bool, device=dev)
        for _ in range(c.update_epochs):
            # each member's own minibatch order: the epoch's data in that order, then contiguous slices
            perm = self.rng.permutation(B)
            e_obs, e_act, e_logp, e_adv, e_ret = (t[rows, perm] for t in (obs, act, logp_old, adv, ret))
            for start in range(0, mb * c.num_minibatches, mb):
                idx = slice(start, start + mb)
                res = ppo_minibatch(self.actor._layers, self.critic._layers, None if self.discrete else self.log_std,
                                    c.activation, e_obs[:, idx], e_act[:, idx], e_logp[:, idx], e_adv[:, idx],
                                    e_ret[:, idx], c.clip_coef, c.vf_coef, c.ent_coef, c.norm_adv)
                if c.target_kl is not None:
                    active &= ~(res.approx_kl > 1.5 * c.target_kl)
                    if not active.any():
                        break
                grad = self._flat.write_grad(res.grads)
                norms = clip_rows_(grad, c.max_grad_norm)
                partial = c.target_kl is not None and not active.all()
                self.optimizer.step(grad, active if partial else None)
                w = active.double()
                if self.diagnostics:
                    sums += torch.stack([res.policy_loss, res.value_loss, res.entropy, res.approx_kl,
                                         res.clip_fraction, norms]).double() * w
                updates += w
            else:
                continue
            break  # every member stopped by target_kl
        with torch.no_grad():
            means = self._numpy((sums / updates.clamp(min=1)).where(updates > 0, torch.full_like(sums, float("nan"))))
        self.metrics = {name: means[k] for k, name in enumerate(
            ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm"))}
        self.metrics["learning_rate"] = self._numpy(self.optimizer.lr).astype(np.float64).copy()
        self.metrics["epochs"] = self._numpy(updates / c.num_minibatches)

    # -- state -------------------------------------------------------------------------------------
    def _member_tensors(self) -> dict[str, torch.Tensor]:
        out: dict[str, torch.Tensor] = {}
        for name, p in [*(("actor." + n, p) for n, p in self.actor.named_parameters()),
                        *(("critic." + n, p) for n, p in self.critic.named_parameters()),
                        ("log_std", self.log_std)]:
            out[name] = p.data
        for j, (m, v) in enumerate(zip(self.optimizer.m, self.optimizer.v)):
            out[f"adam.m{j}"] = m
            out[f"adam.v{j}"] = v
        out["adam.lr"] = self.optimizer.lr
        if self.obs_rms is not None:
            out["obs_rms.mean"] = self.obs_rms.mean
            out["obs_rms.var"] = self.obs_rms.var
            out["obs_rms.count"] = self.obs_rms.count
        return out

    def _extra_state(self) -> dict:
        return {"adam_t": self.optimizer.t}

    def _load_extra_state(self, state: dict) -> None:
        self.optimizer.t = int(state["adam_t"])

    def set_learning_rates(self, lrs) -> None:
        """Per-member learning rates (e.g. searched by PBT alongside alpha)."""
        lrs = torch.as_tensor(lrs, dtype=torch.float64, device="cpu")
        if lrs.shape != (self.P,) or not torch.isfinite(lrs).all() or (lrs <= 0).any():
            raise ValueError(f"need {self.P} finite learning rates > 0, got {lrs.tolist()}")
        self.optimizer.lr.copy_(lrs)


def estimate_memory(cfg: Any, config: PPOConfig, obs_dim: int, act_dim: int, goal_dim: int = 0) -> dict[str, float]:
    """Bytes a PPO population of the spec ``cfg`` holds at its largest: ``networks`` (weights, gradients,
    two Adam moments of the actor and the critic) and ``rollouts`` (the rollout of obs, action, logp,
    value, reward, done, advantage and return, its flattened copy for the update and one epoch's
    permuted copy). The descriptor's estimate (``assistrl.algorithms``)."""
    from .config import network_parameters

    P, S = int(cfg.population), int(cfg.steps_per_iteration)
    params = network_parameters(obs_dim, tuple(config.hidden_sizes), act_dim)
    return {"networks": float(P * params * 2 * 4 * 4), "rollouts": float(3 * P * S * (obs_dim + act_dim + 6) * 4),
            "replay": 0.0}
