"""The FetchPickAndPlace assist: alpha 0 is the original env, a policy that does nothing picks the block
up and places it on the goal (in the air too) at alpha 10, and bad options are refused in one line; the
MountainCar ids refuse each other's options in one line."""

from __future__ import annotations

import numpy as np
import pytest

import assistrl
from assistrl.assist import FetchPickAndPlaceAssist, make_robotics_env, stages_of
from assistrl.assist.fetch_pick import OVER_HEIGHT_RANGE, STAGES
from assistrl.assist.mountain_car import car_options

PICK_IDS = ("FetchPickAndPlace-v4", "FetchPickAndPlaceDense-v4")
#: the keys the assist wrapper adds to the environment's own info
OWN_KEYS = {"alpha", "assist", "stage"}
#: a step's info also says what the environment acted on (the action after the assist and the clip)
STEP_KEYS = OWN_KEYS | {"executed_action"}


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return type(a) is type(b) and a == b


def _in_air(env) -> bool:
    return bool(env.unwrapped.goal[2] > env.unwrapped.height_offset)


@pytest.mark.parametrize("env_id", PICK_IDS)
def test_pick_at_alpha_zero_is_bit_identical_to_gymnasium_robotics(env_id):
    ours_env, theirs_env = assistrl.make(env_id, alpha=0.0), make_robotics_env(env_id)
    rng = np.random.default_rng(7)
    airs = set()
    for seed in (1, 0):  # seed 1's goal is in the air, seed 0's on the table
        o1, i1 = ours_env.reset(seed=seed)
        o2, i2 = theirs_env.reset(seed=seed)
        airs.add(_in_air(theirs_env))
        assert _same(o1, o2) and i1.keys() - i2.keys() == OWN_KEYS
        assert _same({k: i1[k] for k in i2}, i2)
        steps = 0
        while True:
            a = rng.uniform(-1.5, 1.5, 4).astype(np.float32)
            o1, r1, t1, u1, i1 = ours_env.step(a.copy())
            o2, r2, t2, u2, i2 = theirs_env.step(a.copy())
            steps += 1
            assert _same(o1, o2) and r1 == float(r2) and (t1, u1) == (t2, u2)
            assert i1.keys() - i2.keys() == STEP_KEYS and _same({k: i1[k] for k in i2}, i2)
            assert np.array_equal(i1["executed_action"], np.clip(a.astype(np.float64), -1, 1))
            assert not np.any(i1["assist"])
            if u2 or t2:
                break
        assert steps == 50  # the whole episode, to the env's time limit
    assert airs == {True, False}


def _zero_policy(env_id: str, alpha: float, seeds=range(20)) -> list[tuple[bool, bool]]:
    """(goal in the air, success at the end of the episode) for each seed."""
    env = assistrl.make(env_id, alpha=alpha)
    zero = np.zeros(4, np.float32)
    out = []
    for seed in seeds:
        env.reset(seed=seed)
        while True:
            _, _, term, trunc, info = env.step(zero)
            if term or trunc:
                break
        out.append((_in_air(env), bool(info["is_success"] > 0)))
    return out


def test_a_zero_policy_picks_and_places_the_block_at_alpha_10_goals_in_the_air_included():
    # docs/assist.md: success 1.00 from alpha 5 to 20 (python docs/measure_assist.py --only pick)
    assert 10.0 <= FetchPickAndPlaceAssist.max_alpha
    res = _zero_policy("FetchPickAndPlace-v4", 10.0)
    air = [hit for in_air, hit in res if in_air]
    assert len(air) >= 5, "the 20 seeds must include goals in the air"
    assert np.mean([hit for _, hit in res]) >= 0.95
    assert np.mean(air) >= 0.9
    assert not any(hit for _, hit in _zero_policy("FetchPickAndPlace-v4", 0.0, seeds=range(5)))


@pytest.mark.parametrize("env_id", PICK_IDS)
def test_pick_info_carries_the_stage_and_the_assist_and_the_env_keeps_its_reward(env_id):
    env = assistrl.make(env_id, alpha=10.0)
    obs, info = env.reset(seed=1)
    assert _in_air(env)
    assert info["stage"] == 0 and info["assist"].shape == (4,) and not np.any(info["assist"])
    seen = []
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
        seen.append(info["stage"])
        assert r == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert info["is_success"] == env.unwrapped._is_success(obs["achieved_goal"], obs["desired_goal"])
        assert info["assist"].shape == (4,) and np.any(info["assist"])
        if term or trunc:
            break
    # over, down, close and carry, in that order, each once
    assert [s for k, s in enumerate(seen) if k == 0 or s != seen[k - 1]] == [0, 1, 2, 3]
    assert info["is_success"] > 0 and info["stage"] == 3


def test_the_carry_nudge_moves_the_block_onto_the_goal_and_closes_the_fingers():
    env = assistrl.make("FetchPickAndPlace-v4", alpha=10.0)
    obs, _ = env.reset(seed=1)
    zero = np.zeros(4, np.float32)
    info: dict = {}
    while info.get("stage") != 3:
        obs, _, _, _, info = env.step(zero)
    before = obs
    obs, _, _, _, info = env.step(zero)
    assert info["stage"] == 3
    np.testing.assert_allclose(info["assist"][:3], 10.0 * (before["desired_goal"] - before["achieved_goal"]))
    assert info["assist"][3] == pytest.approx(-10.0 * np.mean(before["observation"][9:11]))


def _obs(grip, block, goal, fingers=0.05, speed=0.0):
    o = np.zeros(25)
    o[:3], o[3:6], o[9:11], o[-2:] = grip, block, (fingers, fingers), (speed, speed)
    return {"observation": o, "achieved_goal": np.asarray(block, float), "desired_goal": np.asarray(goal, float)}


def test_the_stages_go_over_down_close_carry_and_fall_back_when_the_block_is_dropped():
    a = FetchPickAndPlaceAssist()
    block, goal = np.array([1.2, 0.6, 0.425]), np.array([1.4, 0.8, 0.7])

    def step(grip, fingers=0.05, speed=0.0, blk=block):
        w, f = a._advance(*a._points(_obs(grip, blk, goal, fingers, speed)))
        return a.stage, w, f

    a.reset(None, _obs([1.34, 0.75, 0.53], block, goal, fingers=0.0), {})
    assert a.stage == 0
    stage, w, f = step([1.34, 0.75, 0.53], fingers=0.0)
    assert stage == 0 and f == 0.05
    np.testing.assert_allclose(w, block + [0, 0, 0.08])  # above the block, fingers opening
    assert step(block + [0.005, 0, 0.08], fingers=0.02)[0] == 0  # over it, but the fingers are not open yet
    stage, w, f = step(block + [0.005, 0, 0.08])
    assert stage == 1 and f == 0.05
    np.testing.assert_allclose(w, block)  # down to the block, fingers open
    assert step(block + [0.005, 0, 0.03])[0] == 1
    stage, w, f = step(block + [0.005, 0, 0.005])
    assert stage == 2 and f == 0.0  # at the block: close
    assert step(block, fingers=0.026, speed=-0.01)[0] == 2  # still closing
    stage, w, f = step(block, fingers=0.024, speed=0.0)
    assert stage == 3 and f == 0.0  # the fingers rest on the block: carry
    np.testing.assert_allclose(w, block + (goal - block))
    carried = block + [0.05, 0.05, 0.1]
    stage, w, _ = step(carried + [0, 0, 0.005], fingers=0.024, blk=carried)
    np.testing.assert_allclose(w, carried + [0, 0, 0.005] + goal - carried)
    # dropped: the block falls away from the gripper, back to the start
    assert step(carried, fingers=0.024, blk=carried - [0, 0, 0.05])[0] == 0
    # and the fingers closed on nothing end a grasp too
    a.stage = 2
    assert step(block, fingers=0.005)[0] == 0
    a.stage = 1
    assert step(block + [0.03, 0, 0.02])[0] == 0  # off to the side on the way down


def test_over_height_sets_the_waypoint_above_the_block():
    env = assistrl.make("FetchPickAndPlace-v4", alpha=10.0, over_height=0.2)
    obs, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    grip, block = obs["observation"][:3], obs["achieved_goal"]
    np.testing.assert_allclose(info["assist"][:3], 10.0 * (block + [0, 0, 0.2] - grip))
    assert env.assist.over_height == 0.2


def _one_line_error(fn, pattern: str) -> str:
    with pytest.raises(ValueError, match=pattern) as exc:
        fn()
    text = str(exc.value)
    assert "\n" not in text, text
    return text


def test_bad_readings_stage_options_and_alphas_are_refused_in_one_line():
    _one_line_error(lambda: assistrl.make("FetchPickAndPlace-v4", mode="force"),
                    r"mode must be one of \('waypoint', 'jumpstart', 'blend'\), got 'force'")
    low, high = OVER_HEIGHT_RANGE
    for bad in (0.01, 0.3, -1.0, float("nan"), "high", True):
        _one_line_error(lambda bad=bad: assistrl.make("FetchPickAndPlace-v4", over_height=bad),
                        rf"over_height = {bad!r} is not allowed: must be a number in \[{low}, {high}\]")
    _one_line_error(lambda: assistrl.make("FetchPickAndPlaceDense-v4", alpha=25.0),
                    r"alpha = 25.0 is not allowed: must be at most 20")

    def raise_alpha():
        assistrl.make("FetchPickAndPlace-v4").alpha = 20.5

    _one_line_error(raise_alpha, r"alpha = 20.5 is not allowed: must be at most 20")
    _one_line_error(lambda: assistrl.make("FetchPush-v4", over_height=0.1),
                    r"does not take the options \['over_height'\]")


def test_the_stages_are_reported_and_add_the_stage_column_to_metrics():
    from assistrl.run.folder import metric_columns

    assert STAGES == ("over", "down", "close", "carry")
    for env_id in PICK_IDS:
        assert stages_of(env_id) == STAGES == stages_of(f"assistrl/{env_id}", {"over_height": 0.1})
        assert metric_columns("ppo", env_id)[-1] == "assist_stage"


@pytest.mark.parametrize(("env_id", "other"), [("MountainCar-v0", "MountainCarContinuous-v0"),
                                               ("MountainCarContinuous-v0", "MountainCar-v0")])
def test_a_car_refuses_the_other_cars_switch_and_unknown_options_in_one_line(env_id, other):
    allowed = ", ".join(car_options(env_id))
    assert allowed == "disable_env_checker, goal_velocity, max_episode_steps, render_mode"
    flag = env_id == "MountainCar-v0"  # the switch that would ask for the other car's actions
    text = _one_line_error(lambda: assistrl.make(env_id, continuous=flag),
                           rf"^{env_id} does not take continuous={flag}: ")
    assert other in text and text.endswith(f"{env_id} takes {allowed}")
    _one_line_error(lambda: assistrl.make(env_id, power=0.002),
                    rf"^{env_id} does not take the option\(s\) power: it takes {allowed}$")
    env = assistrl.make(env_id, alpha=0.1, goal_velocity=0.01, max_episode_steps=7)
    assert env.unwrapped.goal_velocity == 0.01 and env.spec is not None and env.spec.max_episode_steps == 7
