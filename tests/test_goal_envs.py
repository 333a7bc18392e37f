"""Assisted goal environments keep the goal interface: SB3's check_env passes on each, and SB3's HER
relabels goals through it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import assistrl

pytest.importorskip("stable_baselines3")

from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.env_checker import check_env


def _goal_env_ids() -> list[str]:
    """Every registered assist whose environment has Dict observations (a goal environment)."""
    out = []
    for env_id in assistrl.assisted_env_ids():
        env = assistrl.make(env_id)
        if isinstance(env.observation_space, gym.spaces.Dict):
            out.append(env_id)
        env.close()
    return out


GOAL_ENVS = _goal_env_ids()


def test_the_registry_has_goal_environments():
    assert "FetchReach-v4" in GOAL_ENVS


@pytest.mark.parametrize("env_id", GOAL_ENVS)
def test_sb3_check_env_passes_on_every_assisted_goal_env(env_id):
    env = assistrl.make(env_id, alpha=0.1)
    assert isinstance(env, assistrl.GoalAssistWrapper)
    check_env(env, warn=False)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float)
    base = env.unwrapped
    ag, dg = obs["achieved_goal"], obs["desired_goal"]
    assert reward == env.compute_reward(ag, dg, info) == base.compute_reward(ag, dg, info)
    batch = np.stack([ag, dg])
    np.testing.assert_array_equal(env.compute_reward(batch, batch[::-1], [info, info]),
                                  base.compute_reward(batch, batch[::-1], [info, info]))
    assert env.compute_terminated(ag, dg, info) == base.compute_terminated(ag, dg, info)
    assert env.compute_truncated(ag, dg, info) == base.compute_truncated(ag, dg, info)
    env.close()


def test_an_env_without_goals_has_no_goal_interface():
    env = assistrl.make("LunarLander-v3")
    assert type(env) is assistrl.AssistWrapper and not hasattr(env, "compute_reward")


@pytest.mark.slow
def test_sb3_her_learns_on_the_assisted_fetch_reach():
    env = assistrl.make("FetchReach-v4", alpha=0.1)
    model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                 replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                 learning_starts=100, batch_size=32, buffer_size=1000, policy_kwargs={"net_arch": [16, 16]},
                 device="cpu", seed=0)
    model.learn(110)  # two episodes of 50 steps collected, then 10 gradient steps on relabelled goals
    assert model.num_timesteps == 110 and model.replay_buffer.size() == 110
    sample = model.replay_buffer.sample(64)
    # relabelled goals are scored by the environment's compute_reward: sparse FetchReach gives 0 or -1
    assert set(np.unique(sample.rewards.numpy())) <= {-1.0, 0.0}
    assert env.alpha == 0.1
