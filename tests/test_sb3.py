"""The Stable-Baselines3 callback sets alpha on the training environments from a schedule."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402

import assistrl  # noqa: E402
from assistrl.sb3 import AlphaScheduleCallback  # noqa: E402
from assistrl.schedules import Constant, Step  # noqa: E402


class _Recorder(AlphaScheduleCallback):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.seen = []

    def _on_rollout_start(self):
        super()._on_rollout_start()
        self.seen.append(list(self.alphas))


def test_callback_sets_alpha_per_rollout_through_monitor_wrapper():
    env = make_vec_env(lambda: assistrl.make("LunarLander-v3"), n_envs=2, seed=0)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, device="cpu", seed=0)
    cb = _Recorder(Step(0.05, until=2))
    model.learn(4 * 64, callback=cb)
    assert cb.seen == [[0.05, 0.05], [0.05, 0.05], [0.0, 0.0], [0.0, 0.0]]


def test_callback_per_env_and_step_based_iterations():
    env = make_vec_env(lambda: assistrl.make("LunarLander-v3"), n_envs=2, seed=0)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=32, n_epochs=1, device="cpu", seed=0)
    cb = _Recorder(Constant([0.0, 0.1]), per_env=True, steps_per_iteration=64)
    model.learn(64, callback=cb)
    assert cb.seen[0] == [0.0, 0.1]
    with pytest.raises(ValueError, match="steps_per_iteration"):
        AlphaScheduleCallback(Constant(0.1), steps_per_iteration=0)
