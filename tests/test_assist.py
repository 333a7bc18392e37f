"""The assist environments: what alpha does to LunarLander and FetchReach (paper Eq. 4-7)."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.box2d.lunar_lander import heuristic
from gymnasium.utils.env_checker import check_env

import assistrl
from assistrl.assist.fetch import make_robotics_env

LANDER_KWARGS = [{}, {"continuous": True}]


def _rollout(env, seed, policy, steps=None):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    t = 0
    while steps is None or t < steps:
        obs, r, term, trunc, info = env.step(policy(env, obs))
        out.append((obs, r, term, trunc))
        t += 1
        if term or trunc:
            break
    return out


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, tuple):
            for u, v in zip(x, y):
                _same_obs(u, v)
        else:
            _same_obs(x, y)


def _same_obs(u, v):
    if isinstance(u, dict):
        for k in u:
            assert np.array_equal(u[k], v[k])
    else:
        assert np.array_equal(np.asarray(u), np.asarray(v))


def _random(env, obs):
    return env.action_space.sample()


@pytest.mark.parametrize("kwargs", LANDER_KWARGS)
def test_lunar_lander_alpha_zero_is_bit_identical(kwargs):
    for seed in range(3):
        ref = _rollout(gym.make("LunarLander-v3", **kwargs), seed, _random)
        ours = _rollout(assistrl.make("LunarLander-v3", alpha=0.0, **kwargs), seed, _random)
        _same(ref, ours)


@pytest.mark.parametrize("env_id", ["FetchReach-v4", "FetchReachDense-v4"])
def test_fetch_alpha_zero_is_bit_identical(env_id):
    ref = _rollout(make_robotics_env(env_id), 0, _random)
    ours = _rollout(assistrl.make(env_id, alpha=0.0), 0, _random)
    _same(ref, ours)


def _mean_return(alpha, policy, mode="transient", seeds=range(8), **kwargs):
    rets = []
    for seed in seeds:
        env = assistrl.make("LunarLander-v3", alpha=alpha, mode=mode, **kwargs)
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(env, obs))
            total += r
            done = term or trunc
        rets.append(total)
    return float(np.mean(rets))


def _noop(env, obs):
    return 0


def test_transient_assist_helps_a_do_nothing_lander_and_impulse_hurts():
    base = _mean_return(0.0, _noop)
    assert _mean_return(0.1, _noop) > base + 50  # measured: about -139 -> +21
    assert _mean_return(0.1, _noop, mode="impulse") < base - 200  # measured: about -1250


def test_lander_reaches_pad_region_faster_with_assist():
    def steps_to_pad(alpha):
        counts = []
        for seed in range(5):
            env = assistrl.make("LunarLander-v3", alpha=alpha)
            obs, _ = env.reset(seed=seed)
            for t in range(1, 1001):
                obs, _, term, trunc, _ = env.step(0)
                if abs(obs[0]) < 0.2 and obs[1] < 0.3:
                    break
                if term or trunc:
                    t = 1000
                    break
            counts.append(t)
        return np.mean(counts)

    assert steps_to_pad(0.05) < 0.7 * steps_to_pad(0.0)


def heuristic_landings(seeds: int, alpha: float, **kwargs) -> int:
    """Episodes (seeds 0 .. seeds-1) in which Gymnasium's heuristic pilot lands (+100 at termination)."""
    env = assistrl.make("LunarLander-v3", alpha=alpha, **kwargs)
    landed = 0
    for seed in range(seeds):
        obs, _ = env.reset(seed=seed)
        while True:
            obs, r, term, trunc, _ = env.step(heuristic(env.unwrapped, obs))
            if term or trunc:
                landed += bool(term and r == 100)
                break
    return landed


@pytest.mark.parametrize("alpha", [0.01, 0.1])
def test_landed_lander_still_terminates_with_plus_100(alpha):
    assert heuristic_landings(5, alpha) >= 4


def test_lander_observation_shows_own_velocity_and_info_reports_assist():
    env = assistrl.make("LunarLander-v3", alpha=0.05)
    obs, info = env.reset(seed=1)
    assert np.array_equal(info["assist"], np.zeros(2))
    obs, _, _, _, info = env.step(0)
    assert info["alpha"] == 0.05
    u = env.unwrapped
    # the assist pulls down toward the pad from the spawn point high above it
    assert info["assist"][1] < -10
    # after the step the hull moves with its own velocity: the observation's vy is not the assist's
    from gymnasium.envs.box2d.lunar_lander import FPS, SCALE, VIEWPORT_H

    assert obs[3] == pytest.approx(u.lander.linearVelocity[1] * (VIEWPORT_H / SCALE / 2) / FPS, abs=1e-6)
    assert abs(u.lander.linearVelocity[1]) < 5


def test_fetch_action_composed_before_clip():
    env = assistrl.make("FetchReach-v4", alpha=3.0)
    obs, _ = env.reset(seed=0)
    received = []
    inner = env.env
    real_step = inner.step

    def spy(action):
        received.append(np.array(action, dtype=np.float64))
        return real_step(action)

    inner.step = spy
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        expected = a.astype(np.float64)
        expected[:3] += 3.0 * (obs["desired_goal"] - obs["achieved_goal"])
        obs, _, _, _, info = env.step(a)
        np.testing.assert_allclose(received[-1], expected, rtol=1e-6, atol=1e-6)
        assert received[-1][3] == pytest.approx(float(a[3]))  # gripper command untouched
        np.testing.assert_allclose(info["assist"], expected[:3] - a[:3], rtol=1e-5, atol=1e-6)


def test_fetch_random_actions_succeed_far_more_with_assist():
    def success(alpha):
        env = assistrl.make("FetchReach-v4", alpha=alpha)
        env.action_space.seed(0)
        wins = 0
        for seed in range(20):
            env.reset(seed=seed)
            for _ in range(50):
                _, _, term, trunc, info = env.step(env.action_space.sample())
            wins += info["is_success"] > 0
        return wins / 20

    # measured (final-step success, 20 episodes): 0.05 at alpha 0, 0.65 at 10, 1.0 at 30
    base = success(0.0)
    assert success(10.0) >= base + 0.4
    assert success(30.0) >= 0.9


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.1", None, True, [0.1]])
def test_bad_alpha_is_refused_with_a_clear_message(bad):
    env = assistrl.make("LunarLander-v3")
    with pytest.raises(ValueError, match=r"alpha = .* is not allowed: must be a finite number >= 0"):
        env.alpha = bad
    with pytest.raises(ValueError, match=r"alpha = .* is not allowed: must be a finite number >= 0"):
        assistrl.make("LunarLander-v3", alpha=bad)
    assert env.alpha == 0.0


def test_unknown_env_lists_supported_ids():
    with pytest.raises(ValueError, match="supported ids: .*LunarLander-v3"):
        assistrl.make("Acrobot-v1", alpha=0.1)


def test_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="mode must be one of"):
        assistrl.make("LunarLander-v3", mode="teleport")


# ------------------------------------------------------------------- clamp compensation (ablation)
@pytest.mark.parametrize("kwargs", [{}, {"continuous": True}, {"mode": "impulse"}])
def test_lunar_lander_alpha_zero_is_bit_identical_without_clamp_compensation(kwargs):
    plain = {k: v for k, v in kwargs.items() if k != "mode"}
    for seed in range(3):
        ref = _rollout(gym.make("LunarLander-v3", **plain), seed, _random)
        ours = _rollout(assistrl.make("LunarLander-v3", alpha=0.0, clamp_compensation=False, **kwargs), seed, _random)
        _same(ref, ours)


def _first_step(alpha, **kwargs):
    """Hull velocity (Box2D m/s) after one do-nothing step from seed 0's spawn, the assist applied, and
    the hull position before the step and the goal."""
    env = assistrl.make("LunarLander-v3", alpha=alpha, **kwargs)
    env.reset(seed=0)
    u = env.unwrapped
    pos = np.array(u.lander.position)
    goal = np.array(env.assist.goal(u))
    _, _, _, _, info = env.step(0)
    return np.array(u.lander.linearVelocity), info["assist"], pos, goal


def test_transient_without_clamp_compensation_leaves_the_spurious_kick():
    import Box2D
    from gymnasium.envs.box2d.lunar_lander import FPS

    clamp = Box2D.b2_maxTranslation * FPS  # Box2D's speed limit: 2 m per step
    plain, _, _, _ = _first_step(0.0)
    # alpha 1 asks to jump to the pad (about 9 m below the spawn) in one step: far beyond the clamp
    v_on, dv_on, pos, goal = _first_step(1.0)
    v_off, dv_off, _, _ = _first_step(1.0, clamp_compensation=False)
    to_goal = (goal - pos) / np.linalg.norm(goal - pos)
    np.testing.assert_allclose(dv_off, (goal - pos) * FPS, rtol=1e-6)  # the full assist was added
    # compensated: the assist is scaled to keep the total within 95% of the clamp, and after the step
    # the lander has its own velocity back (within what gravity adds in one step)
    assert np.linalg.norm(dv_off) > 2 * clamp > np.linalg.norm(dv_on)
    assert np.linalg.norm(v_on + dv_on) <= 0.95 * clamp + 1.0
    assert np.linalg.norm(v_on - plain) < 0.5
    # without compensation: Box2D clamped the total velocity to its limit, then the full assist was
    # removed, so the lander is left flying away from the pad at hundreds of m/s
    assert np.linalg.norm(v_off + dv_off) == pytest.approx(clamp, rel=1e-3)
    assert np.dot(v_off, to_goal) < -(np.linalg.norm(dv_off) - clamp) + 1.0
    assert np.dot(v_off, to_goal) < -300
    # below the clamp the option changes nothing
    for alpha in (0.01, 0.1):
        on, off = _first_step(alpha), _first_step(alpha, clamp_compensation=False)
        for a, b in zip(on, off):
            assert np.array_equal(a, b)


def test_impulse_without_clamp_compensation_is_limited_by_box2d_instead():
    import Box2D
    from gymnasium.envs.box2d.lunar_lander import FPS

    clamp = Box2D.b2_maxTranslation * FPS
    v_on, dv_on, _, _ = _first_step(1.0, mode="impulse")
    v_off, dv_off, _, _ = _first_step(1.0, mode="impulse", clamp_compensation=False)
    # nothing is removed in impulse mode: the kick stays, capped at 95% of the clamp by the compensation,
    # at 100% (the whole velocity scaled by Box2D) without it
    assert np.linalg.norm(v_on) == pytest.approx(0.95 * clamp, abs=1.0)
    assert np.linalg.norm(v_off) == pytest.approx(clamp, rel=1e-3)
    assert np.linalg.norm(dv_off) > 2 * clamp > np.linalg.norm(dv_on)
    assert np.dot(v_off, dv_off) > 0  # still toward the pad


def test_heuristic_pilot_no_longer_lands_at_alpha_1_without_clamp_compensation():
    def landings(**kwargs):
        return heuristic_landings(3, 1.0, **kwargs)

    # measured over 10 seeds (docs/assist.md): 10/10 landed with the compensation, 0/10 without
    assert landings() == 3
    assert landings(clamp_compensation=False) == 0


@pytest.mark.parametrize("bad", [0, 1, "false", None, np.bool_(False), 0.0])
def test_clamp_compensation_must_be_a_bool(bad):
    with pytest.raises(ValueError, match=r"clamp_compensation must be a bool .*got " + re.escape(repr(bad))):
        assistrl.make("LunarLander-v3", alpha=0.1, clamp_compensation=bad)


def test_clamp_compensation_is_refused_by_an_assist_without_it():
    with pytest.raises(ValueError, match=r"does not take the options \['clamp_compensation'\]"):
        assistrl.make("FetchReach-v4", alpha=1.0, clamp_compensation=False)


def test_clamp_compensation_through_env_kwargs_of_a_spec():
    from assistrl.driver.experiment import check_env
    from assistrl.spec.config import ExperimentConfig

    ok = ExperimentConfig.from_dict({"env": "LunarLander-v3", "env_kwargs": {"clamp_compensation": False}})
    check_env(ok)
    env = assistrl.make(ok.env, alpha=0.1, **ok.env_kwargs)
    assert env.assist.clamp_compensation is False and env.assist.mode == "transient"
    assert assistrl.make("LunarLander-v3").assist.clamp_compensation is True
    bad = ExperimentConfig.from_dict({"env": "LunarLander-v3", "env_kwargs": {"clamp_compensation": "no"}})
    with pytest.raises(ValueError, match="clamp_compensation must be a bool .*'no'"):
        check_env(bad)


def test_gymnasium_make_and_vector_set_attr():
    env = gym.make("assistrl/LunarLander-v3", alpha=0.1)
    assert env.get_wrapper_attr("alpha") == 0.1
    envs = gym.vector.SyncVectorEnv([lambda: assistrl.make("LunarLander-v3") for _ in range(3)])
    envs.reset(seed=0)
    envs.set_attr("alpha", [0.0, 0.01, 0.1])
    assert envs.get_attr("alpha") == (0.0, 0.01, 0.1)
    _, _, _, _, infos = envs.step(np.zeros(3, dtype=np.int64))
    assert list(infos["alpha"]) == [0.0, 0.01, 0.1]
    assert infos["assist"][0].tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="alpha"):
        envs.set_attr("alpha", [0.0, -1.0, 0.0])


@pytest.mark.parametrize(
    "env_id,kwargs",
    [("LunarLander-v3", {}), ("LunarLander-v3", {"continuous": True}), ("FetchReach-v4", {}),
     ("FetchReachDense-v4", {})],
)
def test_gymnasium_env_checker(env_id, kwargs):
    check_env(assistrl.make(env_id, alpha=0.1, **kwargs).unwrapped, skip_render_check=True)
    check_env(assistrl.make(env_id, alpha=0.1, **kwargs), skip_render_check=True)


def test_user_defined_assist_through_public_route():
    from examples.point_maze_assist import PointMazeAssist  # noqa: F401  (registers it)

    env = assistrl.make("PointMaze_Open-v3", alpha=0.5)
    obs, _ = env.reset(seed=0)
    expected = 0.5 * (obs["desired_goal"] - obs["achieved_goal"])
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    np.testing.assert_allclose(info["assist"], expected)

    def reached(alpha):
        env = assistrl.make("PointMaze_Open-v3", alpha=alpha)
        wins = 0
        for seed in range(5):
            env.reset(seed=seed)
            term = trunc = False
            while not (term or trunc):
                _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
            wins += bool(term)
        return wins

    assert reached(0.0) == 0
    assert reached(1.0) >= 4
