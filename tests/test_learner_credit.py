"""What a learner is credited with under a jump-start guide, and what the guide may not do to it: the
hand-over is fixed for the episode, a learner never steps an episode the guide ended, a share counts
steps of the guide's horizon, ``handover_solved`` and ``learner_success`` leave out what the guide
solved, and a hidden guide's steps are counted with the environment's."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

import assistrl
from assistrl.run.folder import GUIDE_RESULTS_COLUMNS, RESULTS_COLUMNS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _guided_flags(env, steps, set_alpha_at=None, new_alpha=None):
    env.reset(seed=3)
    flags, infos = [], []
    for t in range(steps):
        if t == set_alpha_at:
            env.alpha = new_alpha
        _, _, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
        flags.append(info["guided"])
        infos.append(info)
        if term or trunc:
            break
    return flags, infos


@pytest.mark.parametrize("start,later", [(0.2, 0.9), (0.9, 0.1), (0.0, 1.0), (0.6, 0.0)])
def test_the_hand_over_is_fixed_by_the_alpha_at_the_episodes_first_step(start, later):
    """A schedule that changes alpha mid-episode (PBT between iterations) never moves the running
    episode's hand-over: the guide acts for ceil(start * 50) steps, then never again."""
    env = assistrl.make("FetchPush-v4", alpha=start, mode="jumpstart")
    flags, _ = _guided_flags(env, 50, set_alpha_at=5, new_alpha=later)
    h = int(np.ceil(start * 50))
    assert flags == [True] * h + [False] * (50 - h)
    # the next episode takes the new alpha
    flags, _ = _guided_flags(env, 50)
    h = int(np.ceil(later * 50))
    assert flags == [True] * h + [False] * (50 - h)


def test_a_share_counts_steps_of_the_guides_horizon():
    env = assistrl.make("FetchPush-v4", alpha=1.0, mode="jumpstart", guide_horizon=25)
    flags, _ = _guided_flags(env, 50)
    assert flags == [True] * 25 + [False] * 25
    env.alpha = 0.6
    flags, _ = _guided_flags(env, 50)
    assert flags == [True] * 15 + [False] * 35
    hidden = assistrl.make("FetchPush-v4", alpha=1.0, mode="jumpstart", guide_horizon=25)
    hidden.hide_guide = True
    _, info = hidden.reset(seed=0)
    assert info["hidden_steps"] == 25 and hidden.t == 25


@pytest.mark.parametrize("bad", [0, 51, 2.5, True, "25", -3])
def test_a_bad_guide_horizon_is_refused_in_one_line(bad):
    with pytest.raises(ValueError) as e:
        assistrl.make("FetchPush-v4", alpha=0.5, mode="jumpstart", guide_horizon=bad)
    msg = str(e.value)
    assert "\n" not in msg and "guide_horizon" in msg and "[1, 50]" in msg and repr(bad) in msg


def test_a_guide_horizon_without_a_jump_start_is_refused():
    with pytest.raises(ValueError, match="only mode = 'jumpstart' has a guide horizon"):
        assistrl.make("FetchPush-v4", alpha=0.5, guide_horizon=20)
    with pytest.raises(ValueError, match="only mode = 'jumpstart'"):
        assistrl.make("FetchPush-v4", alpha=0.5, mode="blend", guide_horizon=20)


def test_handover_solved_is_the_success_the_guide_handed_over():
    """At a share of 0.8 the guide hands over after step 40, when it has solved FetchPush in every one of
    100 measured episodes (docs/assist.md): ``handover_solved`` is ``is_success`` at that step, held for
    the rest of the episode; before the hand-over it is False."""
    env = assistrl.make("FetchPush-v4", alpha=0.8, mode="jumpstart")
    for seed in range(3):
        env.reset(seed=seed)
        infos = [env.step(np.zeros(4, dtype=np.float32))[4] for _ in range(50)]
        assert not any(i["handover_solved"] for i in infos[:39])
        assert all(i["handover_solved"] == bool(infos[39]["is_success"]) for i in infos[39:])
        assert infos[39]["is_success"]
    # at alpha 0 the guide never acts and never solves anything
    env.alpha = 0.0
    env.reset(seed=0)
    assert not any(env.step(np.zeros(4, dtype=np.float32))[4]["handover_solved"] for _ in range(50))


def test_the_additive_assist_reports_no_hand_over():
    env = assistrl.make("FetchPush-v4", alpha=1.0)
    env.reset(seed=0)
    assert "handover_solved" not in env.step(np.zeros(4, dtype=np.float32))[4]


@pytest.fixture
def point_maze():
    """examples/point_maze_assist.py's user assist: PointMaze whose episode ends at the goal."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        import point_maze_assist  # noqa: F401  (registers PointMaze_Open-v3)
    finally:
        sys.path.remove(str(EXAMPLES))
    yield "PointMaze_Open-v3"


@pytest.mark.parametrize("share", [0.5, 0.9])
def test_a_learner_never_steps_an_episode_its_hidden_guide_ended(point_maze, share):
    """The guide reaches PointMaze's goal (which ends the episode) before the hand-over in most resets at
    these shares; each such episode is reported and started afresh, and the learner starts from a state
    that is not at the goal."""
    env = assistrl.make(point_maze, alpha=share, mode="jumpstart")
    env.hide_guide = True
    ended = 0
    base = env.unwrapped
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        ended += len(info["guide_episodes"])
        assert not base.compute_terminated(obs["achieved_goal"], obs["desired_goal"], {})
        for _, length, _ in info["guide_episodes"]:  # each one ended before the hand-over
            assert 0 < length <= int(np.ceil(share * 300))
        _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))  # the learner's first step is a step
    assert ended > 0  # the guide did end episodes: the case is exercised


def _pop_stats(algo, alphas, env_kwargs, steps=100):
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation, PPOConfig, PPOPopulation

    if algo == "td3":
        cfg = OffPolicyConfig(algo="td3", num_envs=1, steps_per_iteration=steps, learning_starts=steps,
                              batch_size=8, hidden_sizes=(8,))
        pop = OffPolicyPopulation("FetchPush-v4", len(alphas), cfg, seed=0, eval_episodes=1, env_kwargs=env_kwargs)
    else:
        cfg = PPOConfig(num_envs=1, steps_per_iteration=steps, num_minibatches=2, update_epochs=1, hidden_sizes=(8,))
        pop = PPOPopulation("FetchPush-v4", len(alphas), cfg, seed=0, eval_episodes=1, env_kwargs=env_kwargs)
    try:
        pop.set_alphas(alphas)
        return pop.train_iteration()
    finally:
        pop.close()


def test_the_learners_success_leaves_out_the_episodes_solved_at_the_hand_over():
    """TD3 with random actions at shares 1 (the guide runs the whole episode), 0.8 (it has solved the task
    at the hand-over) and 0: train_success credits the guide at the first two, the learner's success is
    over what was left to it (nothing at share 1 or 0.8: NaN), and at share 0 it is train_success."""
    stats = _pop_stats("td3", [1.0, 0.8, 0.0], {"mode": "jumpstart", "max_episode_steps": 50}, steps=100)
    assert stats.train_success[0] == 1.0 and stats.train_success[1] == 1.0
    assert stats.handover_solved[0] == 1.0 and stats.handover_solved[1] == 1.0 and stats.handover_solved[2] == 0.0
    assert np.isnan(stats.learner_success[0]) and np.isnan(stats.learner_success[1])
    assert stats.learner_success[2] == stats.train_success[2]
    assert np.array_equal(stats.all_env_steps, stats.env_steps)  # TD3 learns from every step, the guide's too
    assert np.all(stats.episode_steps == 50)


def test_ppo_under_a_hidden_guide_counts_every_environment_step():
    """At a share of 0.5 of a 20-step limit, each PPO episode is 10 hidden guide steps and 10 of its own:
    env_steps counts PPO's, all_env_steps both, and the whole episode is 20 steps."""
    stats = _pop_stats("ppo", [0.5, 0.5], {"mode": "jumpstart", "max_episode_steps": 20}, steps=80)
    assert np.all(stats.episode_length == 10) and np.all(stats.episode_steps == 20)
    assert np.array_equal(stats.env_steps, [80, 80])
    # 8 episodes ended, each with 10 hidden steps; the 9th started (its guide ran) but has not ended
    assert np.array_equal(stats.all_env_steps, [80 + 8 * 10, 80 + 8 * 10])


def _header(path: Path) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader(f))


def test_results_csv_has_the_learners_columns_under_a_jump_start_only(tmp_path):
    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    base = {"env": "FetchPush-v4", "algo": "td3", "population": 2, "iterations": 1, "steps_per_iteration": 50,
            "eval_episodes": 1, "num_workers": 0, "schedule": "constant", "alpha": [0.9],
            "td3": {"num_envs": 1, "learning_starts": 50, "batch_size": 8, "hidden_sizes": [8]}}
    guided = run(ExperimentConfig.from_dict({**base, "env_kwargs": {"mode": "jumpstart"}}), tmp_path / "g",
                 progress=False, tensorboard=False)
    plain = run(ExperimentConfig.from_dict({**base, "alpha": [0.0]}), tmp_path / "p", progress=False,
                tensorboard=False)
    assert _header(guided / "results.csv") == RESULTS_COLUMNS + GUIDE_RESULTS_COLUMNS
    assert _header(plain / "results.csv") == RESULTS_COLUMNS
    rows = list(csv.DictReader(open(guided / "results.csv")))
    assert all(float(r["handover_solved"]) == 1.0 and r["learner_success"] == "" for r in rows)
