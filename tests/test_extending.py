"""The doors a user opens from outside the package (CONTRIBUTING.md, "Extending assistrl"): a new
algorithm, a new schedule learner and a new assisted environment, each added from this file alone (no
edit under src/), trained with ``assistrl.train`` and read back with ``assistrl.load`` and ``assistrl
report``."""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
import pandas as pd
import pytest
import torch
from pydantic import Field

import assistrl
from assistrl import ActionAssist, register_assist
from assistrl.algorithms import Algorithm, algorithm_names, register_algorithm, unregister_algorithm
from assistrl.assist import unregister_assist
from assistrl.cli import main
from assistrl.schedules.curriculum import Curriculum
from assistrl.schedules.facts import ScheduleFacts
from assistrl.spec.config import register_schedule, unregister_schedule
from assistrl.spec.schedule import ScheduleSpec
from assistrl.trainer import OnPolicyPopulation, Population, Rollout
from assistrl.trainer.config import AlgoConfig, HiddenSizes

# --- a toy algorithm: random search over linear policies --------------------------------------------


class HillClimbConfig(AlgoConfig):
    """A hill climber's options: the ``[hillclimb]`` table of a spec."""

    _label: ClassVar[str] = "hillclimb"  # the prefix of its fields in messages
    num_envs: int = Field(2, ge=1, description="environments per member")
    steps_per_iteration: int = Field(200, ge=1, description="steps per member per iteration")
    sigma: float = Field(0.5, gt=0, description="standard deviation of the weight perturbation")
    hidden_sizes: HiddenSizes = Field((1,), description="unused; the memory estimate reads it")


class HillClimbPopulation(Population):
    """Each member a linear policy ``argmax(obs @ W)``; every iteration it tries ``W + sigma * noise``
    for its steps and keeps the perturbed weights when their mean reward is the better one."""

    def __init__(self, env, population, config: HillClimbConfig, **kwargs):
        super().__init__(env, population, config.num_envs, **kwargs)
        self.config = config
        n_actions = int(self.action_space.n)
        self.w = torch.zeros(self.P, self.obs_dim, n_actions)
        self.best = torch.full((self.P,), -float("inf"))

    def _member_tensors(self):
        return {"w": self.w, "best": self.best}

    def act(self, obs, deterministic=False, rng=None):
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        return torch.einsum("pbd,pda->pba", x, self.w).argmax(-1).numpy()

    def _rollout_and_update(self, obs):
        P, N = self.P, self.N
        base = self.w.clone()
        self.w += self.config.sigma * self.rng.normal(*self.w.shape[1:]).reshape(self.w.shape)
        total = torch.zeros(P)
        episodes = []
        steps = self.config.steps_per_iteration // N
        for _ in range(steps):
            actions = self.act(self.venv.bufs["obs"].reshape(P, N, -1))
            episodes += self.venv.step(actions.reshape(-1))
            total += torch.as_tensor(self.venv.bufs["rew"].reshape(P, N).sum(1), dtype=torch.float32)
            self.env_steps += N
        score = total / steps
        worse = score <= self.best
        self.w[worse] = base[worse]
        self.best = torch.maximum(self.best, score)
        self.metrics = {"best_reward": self.best.numpy().astype(float).copy()}
        return episodes


def _hillclimb_memory(cfg, config, obs_dim, act_dim, goal_dim):
    return {"networks": float(cfg.population * obs_dim * 4 * 4)}


HILLCLIMB = Algorithm(name="hillclimb", config=HillClimbConfig, population=HillClimbPopulation,
                      metrics=("best_reward",), diagnostics=(("best_reward", "best mean reward"),),
                      default_steps=200, memory=_hillclimb_memory, summary="random-search hill climbing (a test)")


@pytest.fixture
def hillclimb():
    register_algorithm(HILLCLIMB, overwrite=True)
    yield HILLCLIMB
    unregister_algorithm("hillclimb")


@pytest.mark.slow
def test_a_toy_algorithm_trains_from_outside_the_package_and_reads_back(hillclimb, tmp_path, capsys):
    assert "hillclimb" in algorithm_names()
    spec = dict(algo="hillclimb", hillclimb={"sigma": 0.3, "num_envs": 2}, population=4, iterations=3,
                steps_per_iteration=100, eval_episodes=4, num_workers=0, env_kwargs={"max_episode_steps": 60},
                pbt={"selection": "evidence"})
    run = assistrl.train(spec, tmp_path / "run", progress=False, tensorboard=False)
    assert run.config.algo == "hillclimb" and run.config.algo_table()["sigma"] == 0.3
    assert run.config.hillclimb["sigma"] == 0.3 and run.config.ppo == {}  # every algorithm's table alike
    results = run.results
    assert len(results) == 4 * 3 and results["eval_return"].notna().all()
    metrics = pd.read_csv(run.path / "metrics.csv")
    assert "best_reward" in metrics.columns and metrics["best_reward"].notna().all()
    again = assistrl.load(run.path)  # config.json names the algorithm and its table
    assert again.config.to_dict()["hillclimb"]["sigma"] == 0.3
    assert main(["report", str(run.path), "--out", str(tmp_path / "REPORT.md")]) == 0
    assert "hillclimb" in (tmp_path / "REPORT.md").read_text()


def test_a_toy_algorithm_is_validated_like_a_builtin(hillclimb, tmp_path):
    with pytest.raises(assistrl.AssistRLError, match=r"hillclimb\.sigma = -1"):
        assistrl.train(dict(algo="hillclimb", hillclimb={"sigma": -1.0}), tmp_path / "run", progress=False)
    with pytest.raises(assistrl.AssistRLError, match=r"algo = 'nope' is not allowed: must be one of ppo, ddpg, td3, "
                                                     r"hillclimb"):
        assistrl.train(dict(algo="nope"), tmp_path / "run2", progress=False)
    assert not (tmp_path / "run").exists() and not (tmp_path / "run2").exists()


def test_register_algorithm_refuses_a_name_it_cannot_take():
    with pytest.raises(ValueError, match="built in and cannot be replaced"):
        register_algorithm(Algorithm(name="ppo", config=HillClimbConfig, population=HillClimbPopulation))
    with pytest.raises(ValueError, match="a field or a schedule option of the spec"):
        register_algorithm(Algorithm(name="population", config=HillClimbConfig, population=HillClimbPopulation))
    with pytest.raises(ValueError, match="lower-case identifier"):
        register_algorithm(Algorithm(name="Hill Climb", config=HillClimbConfig, population=HillClimbPopulation))


# --- an assisted environment: Pendulum, its torque nudged toward upright ---------------------------------


class PendulumAssist(ActionAssist):
    """Adds ``alpha * gain * (0 - angle)`` to the torque: toward the upright pole."""

    action_dims = (0,)
    max_alpha = 2.0

    def __init__(self, gain: float = 1.0) -> None:
        if not gain > 0:
            raise ValueError(f"gain = {gain!r} is not allowed: must be > 0")
        super().__init__()
        self.gain = float(gain)

    def goal(self, env, obs):
        return np.zeros(1)

    def position(self, env, obs):
        return np.array([self.gain * np.arctan2(obs[1], obs[0])])


@pytest.fixture
def pendulum():
    register_assist("Pendulum-v1", PendulumAssist, overwrite=True, threshold=("eval_return", -900.0), memory_mb=0.1)
    yield "Pendulum-v1"
    unregister_assist("Pendulum-v1")


@pytest.mark.slow
def test_an_assisted_env_from_outside_gets_its_options_threshold_and_report(pendulum, tmp_path):
    env = assistrl.make(pendulum, alpha=1.0, gain=2.0, max_episode_steps=20)  # gain to the assist, the rest to gym
    obs, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert info["assist"][0] == pytest.approx(-2.0 * np.arctan2(obs[1], obs[0]), rel=1e-6)
    with pytest.raises(ValueError, match=r"alpha = 3\.0 is not allowed"):
        env.alpha = 3.0
    run = assistrl.train(dict(env=pendulum, env_kwargs={"gain": 2.0, "max_episode_steps": 40}, population=4,
                              iterations=3, steps_per_iteration=64, eval_episodes=4, num_workers=0,
                              pbt={"high": 2.0, "selection": "evidence"},
                              ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}),
                         tmp_path / "run", progress=False, tensorboard=False)
    assert run.results["eval_return"].notna().all()
    assert main(["report", str(run.path), "--out", str(tmp_path / "REPORT.md")]) == 0
    text = (tmp_path / "REPORT.md").read_text()
    assert "eval_return >= -900" in text  # the threshold it was registered with times the table


# --- a schedule learner: each member halves its alpha whenever its evaluation improves ---------------


class HalvingCurriculum(Curriculum):
    """Every member starts at ``start``; after an iteration whose alpha-0 evaluation return beats the
    member's best, its alpha is divided by ``factor`` (the training wheels come off as it learns)."""

    def __init__(self, start: float, factor: float) -> None:
        super().__init__()
        self.start_alpha, self.factor = start, factor
        self.best: list[float] = []

    def start(self, population: int) -> None:
        self.hparams = [{"alpha": self.start_alpha} for _ in range(population)]
        self.best = [-float("inf")] * population

    def alphas(self, iteration: int) -> list[float]:
        return [h["alpha"] for h in self.hparams]

    def observe(self, iteration, alphas, stats, ev) -> None:
        for m, score in enumerate(ev.mean_return):
            if np.isfinite(score) and score > self.best[m]:
                self.best[m] = float(score)
                self.hparams[m]["alpha"] /= self.factor

    def state_dict(self):
        return {**super().state_dict(), "schedule": {"best": list(self.best)}}

    def load_state_dict(self, state) -> None:
        super().load_state_dict(state)
        self.best = [float(b) for b in state["schedule"]["best"]]


class HalvingOptions(ScheduleSpec):
    """``halving``: :class:`HalvingCurriculum`, its options flat keys of the spec."""

    schedule: Literal["halving"] = "halving"
    #: it learns alpha, and each member follows its own: drawn as the adaptive schedule is
    facts: ClassVar[ScheduleFacts] = ScheduleFacts(learns=True, alpha_plot="members")
    halving_start: float = Field(0.5, gt=0, description="every member's first alpha")
    halving_factor: float = Field(2.0, gt=1, description="what an improvement divides alpha by")

    def build_curriculum(self, cfg, repeat):
        return HalvingCurriculum(self.halving_start, self.halving_factor)


@pytest.fixture
def halving():
    register_schedule(HalvingOptions, overwrite=True)
    yield "halving"
    unregister_schedule("halving")


@pytest.mark.slow
def test_a_schedule_learner_from_outside_sets_alpha_resumes_and_reads_back(halving, tmp_path):
    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    spec = dict(schedule="halving", halving_start=0.4, halving_factor=4.0, population=2, iterations=4,
                steps_per_iteration=64, eval_episodes=2, num_workers=0, env_kwargs={"max_episode_steps": 40},
                ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})
    whole = assistrl.train(spec, tmp_path / "whole", progress=False, tensorboard=False)
    alphas = whole.results.pivot(index="iteration", columns="member", values="alpha")
    assert (alphas.iloc[0] == 0.4).all()
    ratios = (alphas.iloc[:-1].to_numpy() / alphas.iloc[1:].to_numpy()).round(9)
    assert set(ratios.ravel()) <= {1.0, 4.0} and 4.0 in ratios  # kept, or divided after an improvement
    # stopped after 2 iterations and resumed: the learner's state comes back from the checkpoint
    run(ExperimentConfig.from_dict(spec), tmp_path / "resumed", progress=False, tensorboard=False, stop_after=2)
    resumed = assistrl.load(run(None, tmp_path / "resumed", resume=True, progress=False, tensorboard=False))
    a, b = (r.results.drop(columns=["wall_time_s"]) for r in (whole, resumed))
    pd.testing.assert_frame_equal(a, b)
    assert assistrl.load(whole.path).config.schedule == "halving"
    assert whole.config.halving_start == 0.4 and whole.config.halving_factor == 4.0  # flat, as built-in options are
    assert main(["report", str(whole.path), "--out", str(tmp_path / "REPORT.md")]) == 0
    assert "halving" in (tmp_path / "REPORT.md").read_text()
    # its facts give it an alpha plot, as the built-in learners have (assistrl.schedules.facts)
    assert main(["plot", str(whole.path)]) == 0
    assert any(p.name.endswith("_alpha.png") for p in whole.path.iterdir())


def test_a_registered_schedule_refuses_bad_options_in_one_line(halving, tmp_path):
    with pytest.raises(assistrl.AssistRLError, match=r"halving_factor = 0\.5 is not allowed: must be > 1"):
        assistrl.train(dict(schedule="halving", halving_factor=0.5), tmp_path / "run", progress=False)
    with pytest.raises(assistrl.AssistRLError, match=r"halving_start = .* is not used by schedule 'constant'"):
        assistrl.train(dict(schedule="constant", alpha=[0.1], halving_start=0.3), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_a_users_assist_never_takes_another_environments_keywords():
    class Greedy(PendulumAssist):
        def __init__(self, gain: float = 1.0, continuous: bool = False) -> None:
            super().__init__(gain)

    register_assist("Pendulum-v1", Greedy, overwrite=True)
    try:
        env = assistrl.make("LunarLander-v3", continuous=True)  # continuous still reaches LunarLander itself
        assert env.action_space.shape == (2,)
    finally:
        unregister_assist("Pendulum-v1")


# --- registrations are checked when they are made, and the built-ins stay --------------------------


@pytest.mark.parametrize("call,needle", [
    (lambda: register_algorithm(Algorithm(name="ppo", config=HillClimbConfig, population=HillClimbPopulation),
                                overwrite=True), "algo = 'ppo' is built in and cannot be replaced"),
    (lambda: unregister_algorithm("ppo"), "built in"),
    (lambda: register_assist("LunarLander-v3", assistrl.Assist, overwrite=True), "built-in assist"),
    (lambda: unregister_assist("LunarLander-v3"), "built-in assist and cannot be unregistered"),
    (lambda: unregister_assist("FetchPush-v4"), "built-in assist and cannot be unregistered"),
])
def test_a_built_in_cannot_be_replaced_or_removed(call, needle):
    before = (algorithm_names(), assistrl.assisted_env_ids())
    with pytest.raises(ValueError, match=needle):
        call()
    assert (algorithm_names(), assistrl.assisted_env_ids()) == before
    assert assistrl.algorithms.algorithm("ppo").population == "assistrl.trainer.ppo:PPOPopulation"


def test_a_built_in_schedule_cannot_be_replaced():
    from assistrl.spec.schedule import PBTOptions

    class MyPBT(PBTOptions):
        pass

    with pytest.raises(ValueError, match="schedule = 'pbt' is built in and cannot be replaced"):
        register_schedule(MyPBT, overwrite=True)
    from assistrl.spec.config import _OPTION_CLASSES

    assert _OPTION_CLASSES["pbt"] is PBTOptions


@pytest.mark.parametrize("fields,needle", [
    (dict(config=int), "config = <class 'int'> is not allowed: must be an options model"),
    (dict(config="no.such.module:C"), "config = 'no.such.module:C' cannot be imported"),
    (dict(population=3), "population = 3 is not allowed"),
    (dict(metrics=("episodes",)), "episodes is a column every run writes already"),
    (dict(metrics=("a", "a")), "a appears twice"),
    (dict(memory=5), "memory = 5 is not allowed"),
])
def test_an_algorithm_is_checked_when_it_is_registered(fields, needle):
    base = dict(name="brokenalgo", config=HillClimbConfig, population=HillClimbPopulation)
    with pytest.raises(ValueError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        register_algorithm(Algorithm(**{**base, **fields}))
    assert "brokenalgo" not in algorithm_names()


@pytest.mark.parametrize("args,kwargs,needle", [
    (("NoSuchEnv-v9", assistrl.Assist), {}, "Gymnasium has no environment of that id"),
    (("Pendulum-v1", 3), {}, "assist = 3 is not allowed: must be a callable"),
    (("Pendulum-v1", assistrl.Assist), {"threshold": ("eval_return", "abc")}, "threshold = ('eval_return', 'abc')"),
    (("Pendulum-v1", assistrl.Assist), {"memory_mb": "x"}, "memory_mb = 'x' is not allowed"),
    (("Pendulum-v1", assistrl.Assist), {"memory_mb": -5}, "memory_mb = -5 is not allowed"),
    (("Pendulum-v1", assistrl.Assist), {"options": ("alpha",)}, "takes an option named 'alpha'"),
])
def test_an_assist_is_checked_when_it_is_registered(args, kwargs, needle):
    before = assistrl.assisted_env_ids()
    with pytest.raises(ValueError) as info:
        register_assist(*args, **kwargs)
    assert needle in str(info.value) and "\n" not in str(info.value)
    assert assistrl.assisted_env_ids() == before


def test_an_algorithm_cannot_take_the_name_of_a_schedule_option(halving):
    """The reserved names come from the spec itself: its fields and every registered schedule's options,
    a user's schedule's among them."""
    for name in ("step_until", "halving_start", "plugins"):
        with pytest.raises(ValueError, match=f"algorithm name = '{name}' is not allowed: it is a field or a "
                                             "schedule option"):
            register_algorithm(Algorithm(name=name, config=HillClimbConfig, population=HillClimbPopulation))


# --- an on-policy algorithm that writes only its action and its update (trainer/onpolicy.py) --------


class ReinforceConfig(AlgoConfig):
    """REINFORCE with a linear softmax policy: the ``[reinforce]`` table."""

    _label: ClassVar[str] = "reinforce"
    num_envs: int = Field(2, ge=1, description="environments per member")
    steps_per_iteration: int = Field(64, ge=1, description="steps per member per iteration")
    learning_rate: float = Field(0.01, gt=0, description="step size of the policy gradient")
    hidden_sizes: HiddenSizes = Field((1,), description="unused; the memory estimate reads it")


class ReinforcePopulation(OnPolicyPopulation):
    """Each member a linear softmax policy; the update ascends sum_t log pi(a_t|s_t) * (return-to-go of
    its environment in this rollout), per member with its own learning rate."""

    def __init__(self, env, population, config: ReinforceConfig, **kwargs):
        self.config = config
        super().__init__(env, population, config.num_envs, **kwargs)
        self.w = torch.zeros(self.P, self.obs_dim, int(self.action_space.n))

    def _member_tensors(self):
        return {"w": self.w}

    def _logits(self, obs):
        return torch.einsum("pbd,pda->pba", torch.as_tensor(np.asarray(obs), dtype=torch.float32), self.w)

    def act(self, obs, deterministic=False, rng=None):
        logits = self._logits(obs)
        if deterministic:
            return logits.argmax(-1).numpy()
        u = (rng or self.rng).uniform(obs.shape[1], 1)[..., 0]
        cdf = torch.softmax(logits, -1).cumsum(-1)
        drawn = (cdf < torch.as_tensor(u, dtype=torch.float32)[..., None]).sum(-1)
        return drawn.clamp(max=logits.shape[-1] - 1).numpy()

    def rollout_actions(self, obs):
        return self.act(obs), None

    def update(self, rollout: Rollout):
        rew = torch.as_tensor(rollout.rewards, dtype=torch.float32)  # (T, P, N)
        done = torch.as_tensor(rollout.terminated | rollout.truncated)
        ret, togo = torch.zeros_like(rew[0]), torch.zeros_like(rew)
        for t in reversed(range(rew.shape[0])):
            ret = rew[t] + ret * (~done[t]).float()
            togo[t] = ret
        w = self.w.clone().requires_grad_(True)
        logp = torch.log_softmax(torch.einsum("tpnd,pda->tpna", torch.as_tensor(rollout.obs), w), -1)
        chosen = logp.gather(-1, torch.as_tensor(rollout.actions)[..., None].long())[..., 0]
        loss = -(chosen * (togo - togo.mean(0, keepdim=True))).mean()
        loss.backward()
        with torch.no_grad():
            self.w -= self.config.learning_rate * w.grad
        return {"mean_return_to_go": togo.mean((0, 2)).numpy().astype(float)}


REINFORCE = Algorithm(name="reinforce", config=ReinforceConfig, population=ReinforcePopulation,
                      metrics=("mean_return_to_go",), diagnostics=(("mean_return_to_go", "mean return to go"),),
                      default_steps=64, summary="REINFORCE on the on-policy base (a test)")


def test_an_algorithm_on_the_on_policy_base_writes_only_its_action_and_update(tmp_path):
    """The base steps the environments, counts the steps, keeps the rollout and records the update's
    diagnostics: a run of it is resumed exactly and read back as a built-in's."""
    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    register_algorithm(REINFORCE, overwrite=True)
    try:
        spec = dict(algo="reinforce", population=4, iterations=3, steps_per_iteration=64, eval_episodes=4,
                    num_workers=0, env_kwargs={"max_episode_steps": 40})
        whole = assistrl.train(spec, tmp_path / "whole", progress=False, tensorboard=False)
        assert len(whole.results) == 12 and (whole.results["env_steps"].max() == 3 * 64)
        metrics = pd.read_csv(whole.path / "metrics.csv")
        assert metrics["mean_return_to_go"].notna().all() and (metrics["episodes"] > 0).any()
        run(ExperimentConfig.from_dict(spec), tmp_path / "cut", progress=False, tensorboard=False, stop_after=1)
        cut = assistrl.resume(tmp_path / "cut", progress=False, tensorboard=False)
        a, b = (r.results.drop(columns=["wall_time_s"]) for r in (whole, cut))
        pd.testing.assert_frame_equal(a, b)
    finally:
        unregister_algorithm("reinforce")
