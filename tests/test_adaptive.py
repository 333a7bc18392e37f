"""The adaptive schedule: each member's alpha from its own history only; resumable; validated."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from assistrl.driver.experiment import run
from assistrl.schedules.adaptive import Adaptive
from assistrl.spec.config import ExperimentConfig


def test_bandit_tries_every_arm_then_prefers_the_one_that_made_progress():
    s = Adaptive(grid=(0.0, 0.1, 1.0), discount=1.0, exploration=0.1)
    ev = 0.0
    for t in range(30):
        a = s(t, 0)
        ev += {0.0: 0.0, 0.1: 10.0, 1.0: -5.0}[a]  # only alpha 0.1 improves the evaluation
        s.observe(t, 0, alpha=a, eval_return=ev)
    chosen = [r[1] for r in s.history[0]]
    assert chosen[:3] == [0.0, 0.1, 1.0]
    assert chosen[-10:].count(0.1) >= 8


def test_members_do_not_see_each_other():
    a, b = Adaptive(), Adaptive()
    for t in range(8):
        for m in (0, 1):
            alpha = a(t, m)
            a.observe(t, m, alpha=alpha, eval_return=float(t * (m + 1)))
        alpha = b(t, 1)
        b.observe(t, 1, alpha=alpha, eval_return=float(t * 2))
    assert a.history[1] == b.history[1]  # member 1's choices are the same with or without member 0


def test_progress_rule_raises_alpha_when_stuck_and_lowers_it_on_a_new_best():
    s = Adaptive(grid=(0.0, 1e-3, 1.0), rule="progress", start=0.01, up=2.0, down=0.5, patience=2)
    assert s(0, 0) == 0.01
    s.observe(0, 0, alpha=0.01, eval_return=-50.0)  # a first best: less help
    assert s(1, 0) == pytest.approx(0.005)
    for t in (1, 2):
        s.observe(t, 0, alpha=s(t, 0), eval_return=-60.0)  # stuck for `patience` iterations: more help
    assert s(3, 0) == pytest.approx(0.01)
    for t in range(3, 12):
        s.observe(t, 0, alpha=s(t, 0), eval_return=-40.0 + t)  # learning every iteration: weaned off
    assert s(12, 0) == 0.0  # below the smallest positive alpha of the grid: switched off


def test_a_non_finite_evaluation_is_refused_and_state_round_trips():
    s = Adaptive(grid=(0.0, 0.1))
    s.observe(0, 0, alpha=s(0, 0), eval_return=-10.0)
    for bad in (float("nan"), float("inf"), "-5", True):
        with pytest.raises(ValueError, match="eval_return = .* is not allowed: must be a finite number"):
            s.observe(1, 0, alpha=s(1, 0), eval_return=bad)
    s.observe(1, 0, alpha=s(1, 0), eval_return=np.float32(-8.0))  # a numpy number is a number
    assert s.history[0][1][2] == -8.0 and len(s.history[0]) == 2
    t = Adaptive(grid=(0.0, 0.1))
    t.load_state_dict(s.state_dict())
    assert t(2, 0) == s(2, 0) and t.history == s.history
    with pytest.raises(ValueError, match="after iteration"):
        s.observe(1, 0, alpha=0.0, eval_return=0.0)


@pytest.mark.parametrize("kwargs,field", [
    ({"grid": []}, "grid"), ({"grid": [-1.0]}, "grid"), ({"grid": "0.1"}, "grid"), ({"grid": [0.1, 0.1]}, "repeated"),
    ({"discount": 0}, "discount"), ({"discount": 1.5}, "discount"), ({"exploration": -1}, "exploration"),
    ({"rule": "magic"}, "rule"), ({"up": 1.0}, "up"), ({"down": 1.0}, "down"), ({"patience": 0}, "patience"),
])
def test_bad_parameters_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Adaptive(**kwargs)


TINY = dict(population=3, iterations=4, steps_per_iteration=32, eval_episodes=1, num_workers=0, schedule="adaptive",
            env_kwargs={"max_episode_steps": 50}, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1},
            adaptive={"grid": [0.0, 0.01, 0.1]})


def _rows(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


def test_train_with_the_adaptive_schedule_resumes_exactly(tmp_path):
    full = run(ExperimentConfig.from_dict(TINY), tmp_path / "full", progress=False, tensorboard=False)
    run(ExperimentConfig.from_dict(TINY), tmp_path / "cut", progress=False, tensorboard=False, stop_after=2)
    run(None, tmp_path / "cut", resume=True, progress=False, tensorboard=False)
    rows = _rows(full / "results.csv")
    assert rows == _rows(tmp_path / "cut" / "results.csv")
    # every member tries the grid's arms in order first; no exploit ever
    for m in range(3):
        alphas = [float(r["alpha"]) for r in rows if int(r["member"]) == m]
        assert alphas[:3] == [0.0, 0.01, 0.1]
    assert all(r["cloned_from"] == "" for r in rows)


@pytest.mark.parametrize("change,field", [
    ({"adaptive": {"grid": []}}, "grid"),
    ({"adaptive": {"discount": 0}}, "discount"),
    ({"adaptive": {"bogus": 1}}, "bogus"),
    ({"adaptive": {"grid": [0.0, 50.0]}}, "max_alpha"),
    ({"pbt": {"quantile_fraction": 0.5}}, "pbt"),  # PBT's options with a schedule that has no population step
    ({"schedule": "constant", "alpha": [0.1]}, "adaptive"),  # [adaptive] with another schedule
])
def test_bad_adaptive_specs_are_refused_before_training(change, field):
    spec = {**TINY, **change}
    with pytest.raises(ValueError, match=field):
        ExperimentConfig.from_dict(spec)


def test_the_custom_loop_example_makes_the_three_calls():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "adaptive_custom_loop.py"
    spec = importlib.util.spec_from_file_location("adaptive_custom_loop", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    log = mod.main(iterations=5, steps=50)
    assert [a for _, a, _ in log[:4]] == [0.0, 1e-3, 1e-2, 1e-1]  # every arm tried, smallest first
    assert all(math.isfinite(score) for _, _, score in log)
