"""The doors a user opens from outside the package (CONTRIBUTING.md, "Extending assistrl"): a new
algorithm, a new schedule learner and a new assisted environment, each added from this file alone,
trained with ``assistrl.train`` and read back with ``assistrl.load`` and ``assistrl report``."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pandas as pd
import pytest
import torch
from pydantic import Field

import assistrl
from assistrl.algorithms import Algorithm, algorithm_names, register_algorithm, unregister_algorithm
from assistrl.cli import main
from assistrl.trainer import Population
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


def test_a_toy_algorithm_trains_from_outside_the_package_and_reads_back(hillclimb, tmp_path, capsys):
    assert "hillclimb" in algorithm_names()
    spec = dict(algo="hillclimb", hillclimb={"sigma": 0.3, "num_envs": 2}, population=4, iterations=3,
                steps_per_iteration=100, eval_episodes=4, num_workers=0, env_kwargs={"max_episode_steps": 60},
                pbt={"selection": "evidence"})
    run = assistrl.train(spec, tmp_path / "run", progress=False, tensorboard=False)
    assert run.config.algo == "hillclimb" and run.config.algo_table()["sigma"] == 0.3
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
    with pytest.raises(ValueError, match="registered already"):
        register_algorithm(Algorithm(name="ppo", config=HillClimbConfig, population=HillClimbPopulation))
    with pytest.raises(ValueError, match="a field of the spec"):
        register_algorithm(Algorithm(name="population", config=HillClimbConfig, population=HillClimbPopulation))
    with pytest.raises(ValueError, match="lower-case identifier"):
        register_algorithm(Algorithm(name="Hill Climb", config=HillClimbConfig, population=HillClimbPopulation))
