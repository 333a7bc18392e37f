"""The FetchPush and MountainCar assists: alpha 0 is the original env, and a policy that does nothing
reaches the goal at some alpha within the assist's range."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import assistrl
from assistrl.assist import FetchPushAssist, MountainCarAssist, make_robotics_env
from assistrl.assist.fetch_push import PUSH_MODES, STAGES

PUSH_IDS = ("FetchPush-v4", "FetchPushDense-v4")
CAR_IDS = ("MountainCar-v0", "MountainCarContinuous-v0")


def _rollout(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [(obs, None, None, None, info.get("is_success"))]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info.get("is_success")))
        if term or trunc:
            break
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("env_id", PUSH_IDS)
@pytest.mark.parametrize("mode", PUSH_MODES)
def test_push_at_alpha_zero_is_bit_identical_to_gymnasium_robotics(env_id, mode):
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1.5, 1.5, (30, 4)).astype(np.float32)
    ours = _rollout(assistrl.make(env_id, alpha=0.0, mode=mode), actions, seed=5)
    theirs = _rollout(make_robotics_env(env_id), actions, seed=5)
    assert len(ours) == len(theirs)
    for x, y in zip(ours, theirs):
        assert all(_same(p, q) for p, q in zip(x, y))


@pytest.mark.parametrize("env_id", CAR_IDS)
def test_mountain_car_at_alpha_zero_is_bit_identical(env_id):
    base = gym.make(env_id)
    rng = np.random.default_rng(1)
    actions = ([int(a) for a in rng.integers(0, 3, 120)] if env_id == "MountainCar-v0"
               else list(rng.uniform(-1, 1, (120, 1)).astype(np.float32)))
    ours = _rollout(assistrl.make(env_id, alpha=0.0), actions, seed=2)
    theirs = _rollout(base, actions, seed=2)
    assert len(ours) == len(theirs)
    for x, y in zip(ours, theirs):
        assert all(_same(p, q) for p, q in zip(x, y))


def _zero_policy_success(env_id: str, alpha: float, seeds=range(20), **kw) -> float:
    hits = 0
    for seed in seeds:
        env = assistrl.make(env_id, alpha=alpha, **kw)
        env.reset(seed=seed)
        idle = (1 if env_id == "MountainCar-v0" else np.zeros(env.action_space.shape, env.action_space.dtype))
        while True:
            _, _, term, trunc, info = env.step(idle)
            if term or trunc:
                break
        hits += bool(term) if env_id in CAR_IDS else info["is_success"] > 0
    return hits / len(seeds)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ("waypoint", "force"))  # the additive readings: alpha is a gain
def test_a_zero_policy_pushes_the_block_onto_the_goal_at_some_alpha_in_range(mode):
    # docs/assist.md: success 1.00 at alpha 10 in both readings (python docs/measure_assist.py --only push)
    assert 10.0 <= FetchPushAssist.max_alpha
    assert _zero_policy_success("FetchPush-v4", 10.0, mode=mode) >= 0.8
    assert _zero_policy_success("FetchPush-v4", 0.0, mode=mode) <= 0.2


@pytest.mark.parametrize("env_id", CAR_IDS)
def test_a_car_that_never_pushes_reaches_the_flag_at_some_alpha_in_range(env_id):
    assert 0.3 <= MountainCarAssist.max_alpha
    assert _zero_policy_success(env_id, 0.3) >= 0.9
    assert _zero_policy_success(env_id, 0.0, seeds=range(5)) == 0.0


def test_the_mountain_car_keeps_and_observes_its_own_velocity():
    env = assistrl.make("MountainCarContinuous-v0", alpha=0.2)
    obs, _ = env.reset(seed=0)
    x, v = float(obs[0]), float(obs[1])
    obs2, _, _, _, info = env.step(np.zeros(1, np.float32))
    shift = 0.2 * (0.6 - x)
    np.testing.assert_allclose(info["assist"], [shift], rtol=1e-6)
    # the env's own update, started from the shifted position: the slope's pull read there, no push
    v_own = v - 0.0025 * np.cos(3 * (x + shift))
    np.testing.assert_allclose(obs2[1], v_own, rtol=1e-5)
    np.testing.assert_allclose(obs2[0], x + shift + v_own, rtol=1e-5)


@pytest.mark.parametrize("mode", ("waypoint", "force"))  # the additive readings (guides: test_guide.py)
def test_push_info_carries_the_stage_and_the_assist_and_the_env_keeps_its_reward(mode):
    env = assistrl.make("FetchPush-v4", alpha=10.0, mode=mode)
    obs, info = env.reset(seed=1)
    assert info["stage"] in range(len(STAGES)) and info["assist"].shape == (3,)
    seen = set()
    for _ in range(50):
        obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
        seen.add(info["stage"])
        assert r == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert info["is_success"] == env.unwrapped._is_success(obs["achieved_goal"], obs["desired_goal"])
        if term or trunc:
            break
    assert np.any(info["assist"] != 0)
    if mode == "waypoint":
        assert seen >= {1, 2, 3}, seen  # it went over the block, down behind it and pushed
    else:
        assert seen == {3} and info["block_force"].shape == (3,)
        assert not np.any(env.unwrapped.data.xfrc_applied)  # the force is taken off after the step


def test_the_waypoint_path_goes_over_the_block_then_behind_it():
    a = FetchPushAssist()
    obs = {"observation": np.r_[1.0, 0.5, 0.42, np.zeros(22)], "achieved_goal": np.array([1.2, 0.5, 0.425]),
           "desired_goal": np.array([1.4, 0.5, 0.425])}
    a.reset(None, obs, {})
    assert a.stage == 0  # first up, straight above the gripper
    w = a._advance(np.array([1.0, 0.5, 0.42]), obs["achieved_goal"], obs["desired_goal"])
    np.testing.assert_allclose(w, [1.0, 0.5, 0.425 + 0.08])
    # at travel height it heads for the point 6 cm behind the block (on the goal-block line), above it
    w = a._advance(np.array([1.0, 0.5, 0.505]), obs["achieved_goal"], obs["desired_goal"])
    assert a.stage == 1
    np.testing.assert_allclose(w, [1.14, 0.5, 0.505])
    w = a._advance(np.array([1.14, 0.5, 0.505]), obs["achieved_goal"], obs["desired_goal"])
    assert a.stage == 2
    np.testing.assert_allclose(w, [1.14, 0.5, 0.425])
    w = a._advance(np.array([1.14, 0.5, 0.43]), obs["achieved_goal"], obs["desired_goal"])
    assert a.stage == 3
    np.testing.assert_allclose(w, [1.37, 0.5, 0.425])  # the goal, one contact distance short


def test_bad_readings_and_alphas_are_refused_in_one_line():
    with pytest.raises(ValueError, match="mode must be one of"):
        assistrl.make("FetchPush-v4", mode="magnet")
    with pytest.raises(ValueError, match="mode = 'force' is not allowed: must be one of additive, jumpstart, blend"):
        assistrl.make("FetchReach-v4", mode="force")  # no block to push
    with pytest.raises(ValueError, match="at most 20"):
        assistrl.make("FetchPush-v4").alpha = 25.0
    with pytest.raises(ValueError, match="at most 1"):
        assistrl.make("MountainCar-v0").alpha = 1.5


def test_only_an_assist_with_stages_adds_the_stage_column_to_metrics():
    from assistrl.run.folder import metric_columns

    assert metric_columns("ppo", "FetchPush-v4")[-1] == "assist_stage"
    assert "assist_stage" in metric_columns("td3", "FetchPushDense-v4")
    assert "assist_stage" not in metric_columns("ppo", "LunarLander-v3")
    assert "assist_stage" not in metric_columns("ddpg", "FetchReach-v4")
    assert metric_columns("ppo") == metric_columns("ppo", "MountainCar-v0")
    # the force reading has no stages (its info["stage"] is always 3): no column, whatever else is passed
    assert "assist_stage" not in metric_columns("ppo", "FetchPush-v4", {"mode": "force", "max_episode_steps": 50})
    assert metric_columns("ppo", "FetchPush-v4", {"mode": "waypoint"}) == metric_columns("ppo", "FetchPush-v4")
