"""Jump-Start RL's curriculum (``schedule = "handover"``, ``pbt.explore = "handover"``): a member moves down a
stage when the moving average of its learner's own success at the stage reaches the best so far times
(1 - tolerance); a copied member takes its parent's stage; bad options are refused in one line; a run
resumes exactly."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from assistrl.driver.experiment import run
from assistrl.schedules.curriculum import HandoverPBTCurriculum, ScheduleCurriculum
from assistrl.schedules.fixed import Schedule
from assistrl.schedules.handover import Handover
from assistrl.schedules.pbt import PBT
from assistrl.schedules.pbt_config import PBTConfig
from assistrl.spec.config import ExperimentConfig


def _feed(h: Handover, member: int, successes: list[float], start: int = 0) -> list[int]:
    """The member's stage before each iteration, fed ``successes`` one per iteration."""
    stages = []
    for i, s in enumerate(successes, start):
        stages.append(h.stage(member))
        h.observe(i, member, alpha=h(i, member), eval_return=-50.0, learner_success=s)
    return stages


def test_a_stage_lasts_at_least_the_window_and_falls_when_the_average_reaches_the_best():
    h = Handover(stages=4, window=3, tolerance=0.1)
    assert h(0, 0) == 1.0
    # 3 iterations at stage 4 (average 0.5, the best so far: it reaches itself), then stage 3
    stages = _feed(h, 0, [0.4, 0.5, 0.6])
    assert stages == [4, 4, 4] and h.stage(0) == 3 and h(3, 0) == 0.75
    # at stage 3 the average must reach 0.9 * 0.5 = 0.45; a moving average below it keeps the stage
    stages = _feed(h, 0, [0.2, 0.3, 0.4, 0.5], start=3)
    assert stages == [3, 3, 3, 3] and h.stage(0) == 3  # windows 0.30, 0.40: below 0.45
    _feed(h, 0, [0.6], start=7)  # window 0.4, 0.5, 0.6: 0.5 >= 0.45
    assert h.stage(0) == 2


def test_the_threshold_follows_the_best_average_of_any_stage_and_its_floor():
    h = Handover(stages=3, window=1, tolerance=0.0, min_success=0.3)
    assert _feed(h, 0, [0.8, 0.5, 0.8]) == [3, 2, 2]  # best 0.8 at stage 3; 0.5 < 0.8 keeps stage 2
    assert h.stage(0) == 1
    g = Handover(stages=3, window=1, tolerance=0.0, min_success=0.3)
    assert _feed(g, 0, [0.1, 0.1, 0.2]) == [3, 3, 3]  # the floor: 0.1 is its own best but below 0.3
    assert g.stage(0) == 3


def test_an_iteration_with_nothing_left_to_the_learner_moves_it_down_without_setting_a_best():
    h = Handover(stages=2, window=2)
    assert _feed(h, 0, [math.nan, math.nan]) == [2, 2] and h.stage(0) == 1
    assert h.members[0]["best"] is None
    # a window with one measured iteration averages that one
    _feed(h, 0, [math.nan, 0.3], start=2)
    assert h.stage(0) == 0 and h.members[0]["best"] == pytest.approx(0.3)


def test_stage_zero_is_the_task_and_a_member_stays_there():
    h = Handover(stages=1, window=1)
    _feed(h, 0, [0.0])
    assert h(1, 0) == 0.0
    _feed(h, 0, [0.0, 1.0, 0.0], start=1)
    assert h.stage(0) == 0 and h(9, 0) == 0.0


def test_members_are_their_own_and_a_copy_takes_the_parents_stage_window_and_best():
    h = Handover(stages=5, window=2, start=0.5)
    _feed(h, 0, [0.9, 0.9, 0.9])
    assert h.stage(0) == 4 and h.stage(1) == 5 and h(3, 1) == 0.5 and h(3, 0) == pytest.approx(0.4)
    h.copy_member(0, 1)
    assert h.members[1] == h.members[0] and h.members[1] is not h.members[0]


def test_the_state_round_trips_exactly():
    h = Handover(stages=4, window=2)
    for m in range(3):
        _feed(h, m, [0.1 * m, math.nan, 0.5])
    g = Handover(stages=4, window=2)
    g.load_state_dict(h.state_dict())
    assert repr(g.state_dict()) == repr(h.state_dict())  # by its text: the history holds NaN, which != NaN
    assert [g.stage(m) for m in range(3)] == [h.stage(m) for m in range(3)]


@pytest.mark.parametrize("kwargs,name", [({"stages": 0}, "handover.stages"), ({"window": 0}, "handover.window"),
                                         ({"tolerance": 1.0}, "handover.tolerance"),
                                         ({"min_success": 1.5}, "handover.min_success"),
                                         ({"start": 0.0}, "handover.start"), ({"stages": 2.5}, "handover.stages")])
def test_bad_options_of_the_schedule_are_refused_in_one_line(kwargs, name):
    with pytest.raises(ValueError) as e:
        Handover(**kwargs)
    assert name in str(e.value) and "\n" not in str(e.value)


SPEC = {"env": "FetchPush-v4", "algo": "td3", "population": 2, "iterations": 2, "steps_per_iteration": 50,
        "eval_episodes": 2, "num_workers": 0, "env_kwargs": {"mode": "jumpstart"},
        "td3": {"num_envs": 1, "learning_starts": 50, "batch_size": 8, "hidden_sizes": [8]}}


@pytest.mark.parametrize("table,name", [
    ({"stages": 0}, "handover.stages"), ({"window": -1}, "handover.window"), ({"tolerance": 1}, "handover.tolerance"),
    ({"tolerance": "x"}, "handover.tolerance"), ({"min_success": -0.1}, "handover.min_success"),
    ({"start": 2.0}, "handover.start"), ({"n": 3}, "handover"),
])
def test_a_spec_with_a_bad_handover_table_is_refused_in_one_line_naming_it(table, name):
    with pytest.raises(ValueError) as e:
        ExperimentConfig.from_dict({**SPEC, "schedule": "handover", "handover": table})
    msg = str(e.value)
    assert name in msg and "\n" not in msg


def test_pbt_explore_takes_perturb_or_handover_and_the_table_only_with_handover():
    with pytest.raises(ValueError, match="pbt.explore") as e:
        ExperimentConfig.from_dict({**SPEC, "schedule": "pbt", "pbt": {"explore": "jsrl", "high": 1.0}})
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="set pbt.explore = 'handover'"):
        ExperimentConfig.from_dict({**SPEC, "schedule": "pbt", "pbt": {"high": 1.0}, "handover": {"stages": 3}})
    cfg = ExperimentConfig.from_dict({**SPEC, "schedule": "pbt", "pbt": {"high": 1.0, "explore": "handover"}})
    assert cfg.to_dict()["handover"]["stages"] == 5 and cfg.to_dict()["pbt"]["explore"] == "handover"
    plain = ExperimentConfig.from_dict({**SPEC, "schedule": "pbt", "pbt": {"high": 1.0}})
    assert "explore" not in plain.to_dict()["pbt"] and "handover" not in plain.to_dict()


def test_the_handover_schedule_needs_an_environment_that_reports_success():
    with pytest.raises(ValueError, match="reports none") as e:
        ExperimentConfig.from_dict({"env": "LunarLander-v3", "schedule": "handover"})
    assert "\n" not in str(e.value)


class _Recording(Schedule):
    name = "recording"
    learns = True

    def __init__(self):
        self.seen = []

    def value(self, iteration, member):
        return 0.0

    def observe(self, iteration, member, alpha, eval_return, train_return=None, eval_success=None,
                learner_success=None):
        self.seen.append((member, learner_success, eval_success))


def test_a_learning_schedule_is_told_the_learners_success_not_the_guides():
    s = _Recording()
    c = ScheduleCurriculum(s)
    c.start(2)
    stats = SimpleNamespace(train_return=np.array([-10.0, -20.0]), train_success=np.array([1.0, 1.0]),
                            learner_success=np.array([0.25, np.nan]))
    ev = SimpleNamespace(mean_return=np.array([-50.0, -40.0]), success=np.array([0.0, 0.1]))
    c.observe(0, [0.9, 0.9], stats, ev)
    assert s.seen[0] == (0, 0.25, 0.0) and s.seen[1][0] == 1 and math.isnan(s.seen[1][1])
    # a trainer without the column: the training success
    c.observe(1, [0.9, 0.9], SimpleNamespace(train_return=stats.train_return, train_success=np.array([0.5, 0.75])), ev)
    assert [x[1] for x in s.seen[2:]] == [0.5, 0.75]


def test_pbt_with_the_handover_explore_copies_the_parents_stage_and_leaves_exploit_alone():
    cfg = PBTConfig(high=1.0, alpha_scale="uniform", init_low=0.5, low=0.0, selection="paper")
    plan = HandoverPBTCurriculum(PBT({}, cfg, seed=0), iterations=10, handover=Handover(stages=4, window=1))
    plan.start(4)
    assert plan.alphas(0) == [1.0] * 4
    stats = SimpleNamespace(train_return=np.zeros(4), train_success=np.ones(4),
                            learner_success=np.array([0.9, 0.0, 0.0, 0.0]))
    ev = SimpleNamespace(mean_return=np.array([-10.0, -50.0, -50.0, -50.0]), success=np.zeros(4),
                         returns=np.zeros((4, 2)), episode_success=None, distance=None)
    exploits = plan.decide(0, ev, np.zeros(4, dtype=bool))
    assert [(e.member, e.parent) for e in exploits] == [(3, 0)]  # the paper rule: the bottom copies the top
    plan.observe(0, plan.alphas(0), stats, ev)
    for e in exploits:
        plan.adopt(e)
    # every member reached its own best (window 1): all move down; member 3 then takes member 0's state
    assert [plan.handover.stage(m) for m in range(4)] == [3, 3, 3, 3]
    assert plan.handover.members[3] == plan.handover.members[0]
    assert plan.alphas(1) == [0.75] * 4
    state = plan.state_dict()
    again = HandoverPBTCurriculum(PBT({}, cfg, seed=0), iterations=10, handover=Handover(stages=4, window=1))
    again.load_state_dict(state)
    assert again.alphas(1) == plan.alphas(1) and again.handover.state_dict() == plan.handover.state_dict()


@pytest.mark.parametrize("schedule", ["handover", "pbt"])
def test_a_handover_run_resumes_exactly_and_its_alpha_moves_in_stages(tmp_path, schedule):
    extra = ({"handover": {"stages": 4, "window": 1, "tolerance": 0.5}} if schedule == "handover" else
             {"pbt": {"high": 1.0, "explore": "handover", "selection": "paper"},
              "handover": {"stages": 4, "window": 1, "tolerance": 0.5}})
    spec = {**SPEC, "population": 4, "iterations": 4, "steps_per_iteration": 100, "schedule": schedule,
            "env_kwargs": {"mode": "jumpstart", "guide_horizon": 20}, **extra}
    cfg = ExperimentConfig.from_dict(spec)
    whole = run(cfg, tmp_path / "whole", progress=False, tensorboard=False)
    run(cfg, tmp_path / "cut", progress=False, tensorboard=False, stop_after=2)
    cut = run(None, tmp_path / "cut", resume=True, progress=False, tensorboard=False)
    a, b = ((d / "results.csv").read_text().splitlines() for d in (whole, cut))
    drop = a[0].split(",").index("wall_time_s")
    a, b = ([",".join(c for i, c in enumerate(r.split(",")) if i != drop) for r in t] for t in (a, b))
    assert a == b
    alphas = {float(r.split(",")[3]) for r in a[1:]}
    assert alphas <= {1.0, 0.75, 0.5, 0.25, 0.0} and 1.0 in alphas
