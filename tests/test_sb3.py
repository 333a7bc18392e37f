"""The Stable-Baselines3 callback sets alpha on the training environments from a schedule."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import assistrl
from assistrl.sb3 import AlphaScheduleCallback
from assistrl.schedules.fixed import Constant, Step


class _Recorder(AlphaScheduleCallback):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.seen = []

    def _on_rollout_start(self):
        super()._on_rollout_start()
        self.seen.append(list(self.alphas))


@pytest.mark.slow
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


@pytest.mark.slow
def test_adaptive_schedule_learns_in_an_sb3_loop_from_evaluations_without_assist():
    from assistrl.schedules.adaptive import Adaptive

    env = make_vec_env(lambda: assistrl.make("LunarLander-v3", max_episode_steps=60), n_envs=2, seed=0)
    eval_env = assistrl.make("LunarLander-v3", max_episode_steps=60, alpha=0.5)  # the callback zeroes it
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, device="cpu", seed=0)
    sched = Adaptive(grid=(0.0, 0.01, 0.1))
    cb = _Recorder(sched, eval_env=eval_env, eval_episodes=2)
    model.learn(5 * 64, callback=cb)
    # one evaluation per rollout, without assist, each told to the schedule
    assert len(cb.evaluations) == 5 and eval_env.alpha == 0.0
    assert [r[0] for r in sched.history[0]] == [0, 1, 2, 3, 4]
    # untried arms first, smallest first; then the bandit's choice, always an alpha of the grid
    assert [s[0] for s in cb.seen[:3]] == [0.0, 0.01, 0.1]
    assert all(s[0] in (0.0, 0.01, 0.1) for s in cb.seen)
    assert [round(r[2], 6) for r in sched.history[0]] == [round(e[2], 6) for e in cb.evaluations]
    with pytest.raises(ValueError, match="eval_env"):
        AlphaScheduleCallback(Adaptive())


def test_the_callback_refuses_an_environment_without_assist():
    import gymnasium as gym

    env = make_vec_env(lambda: gym.make("CartPole-v1"), n_envs=1, seed=0)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, device="cpu", seed=0)
    with pytest.raises(ValueError, match="the training environment has no assist .*assistrl.make"):
        model.learn(16, callback=AlphaScheduleCallback(Constant(0.1)))
    assert not env.env_method("has_wrapper_attr", "alpha")[0]  # no alpha was set on it
    with pytest.raises(ValueError, match="eval_episodes = True is not allowed"):
        AlphaScheduleCallback(Constant(0.1), eval_episodes=True)


@pytest.mark.parametrize("mode", ["jumpstart", "blend"])
def test_callback_refuses_a_guide_mode_in_one_line(mode):
    """SB3 stores the policy's action with each transition, not the one that ran: a guide mode is refused
    before the first rollout, naming the mode and what to use instead."""
    env = make_vec_env(lambda: assistrl.make("FetchReach-v4", mode=mode, max_episode_steps=10), n_envs=2, seed=0)
    model = PPO("MultiInputPolicy", env, n_steps=16, batch_size=16, n_epochs=1, device="cpu", seed=0)
    with pytest.raises(ValueError, match=f"mode = '{mode}' is not supported by the SB3 callback") as exc:
        model.learn(32, callback=AlphaScheduleCallback(Constant(0.5)))
    assert "\n" not in str(exc.value) and "assistrl train" in str(exc.value) and "'additive'" in str(exc.value)
    assert model.num_timesteps == 0
