"""Test-only environments, registered through assistrl's public route."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import assistrl


class CountdownEnv(gym.Env):
    """Reward 1 per step; the episode terminates (``end="term"``) or is truncated after ``length`` steps."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, length: int = 3, end: str = "term"):
        self.length, self.end, self.t = length, end, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0, 1.0], np.float32), {}

    def step(self, action):
        self.t += 1
        over = self.t >= self.length
        obs = np.array([self.t / self.length, 1.0], np.float32)
        return obs, 1.0, over and self.end == "term", over and self.end == "trunc", {}


assistrl.register_assist("Countdown-v0", assistrl.Assist, lambda **kw: CountdownEnv(**kw), overwrite=True)
# CartPole with a do-nothing assist: a fast task to check that learning happens at all
assistrl.register_assist("CartPole-v1", assistrl.Assist, overwrite=True)


@pytest.fixture
def tiny_ppo():
    from assistrl.trainer import PPOConfig

    return PPOConfig(steps_per_iteration=64, num_envs=2, num_minibatches=2, update_epochs=2)
