"""PBT's selection rules: ``"paper"`` (truncation selection, ties by member index) and ``"evidence"``
(a copy only when a one-sided t-test says the parent is better; docs/training.md, "Selection on
evidence"), on hand-made scores and on tiny runs whose files record every decision."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from tiny_specs import PPO

import assistrl
from assistrl.analysis.io import load_run
from assistrl.analysis.selection import selection_signal
from assistrl.schedules.evidence import (
    Evidence,
    EvidenceWindow,
    better_on,
    paired_p_greater,
    parent_is_better,
    welch_p_greater,
)
from assistrl.schedules.pbt import PBT
from assistrl.schedules.pbt_config import PBTConfig, paper_alpha_space

DATA = Path(__file__).parent / "data" / "paper_rule"

#: the tiny runs whose tables at commit 3702cc7 (before the rule had a name) are in tests/data/paper_rule:
#: a LunarLander run in which the scores differ, and a FetchPush run in which every member ties
PAPER_RUNS = {
    "lunar": dict(PPO, iterations=4),
    "push": dict(env="FetchPush-v4", population=4, iterations=3, steps_per_iteration=100, eval_episodes=2,
                 num_workers=0, pbt={"high": 20.0}, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}),
}
#: the timing columns, which differ between any two runs
TIMING = {"results": "wall_time_s", "metrics": "steps_per_s"}


def _evidence_pbt(seed=0, **cfg):
    search, init = paper_alpha_space()
    return PBT(search, PBTConfig(selection="evidence", **cfg), init_space=init, seed=seed)


def _hp(n, alpha=0.01):
    return [{"alpha": alpha * (1 + m)} for m in range(n)]


# --- the tests, against scipy ------------------------------------------------------------------


def test_the_one_sided_tests_give_scipys_p_values():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(2, 12))
        a, b = rng.normal(rng.normal(), rng.uniform(0.1, 3), n), rng.normal(rng.normal(), rng.uniform(0.1, 3), n)
        welch = stats.ttest_ind(a, b, equal_var=False, alternative="greater").pvalue
        paired = stats.ttest_rel(a, b, alternative="greater").pvalue
        # our tests return 1 for a mean that is not greater (no evidence); scipy's p is then >= 0.5
        assert welch_p_greater(a, b) == pytest.approx(welch if a.mean() > b.mean() else 1.0, rel=1e-9, abs=1e-12)
        assert paired_p_greater(a, b) == pytest.approx(paired if (a - b).mean() > 0 else 1.0, rel=1e-9, abs=1e-12)


def test_equal_scores_are_never_evidence_and_a_spreadless_difference_is():
    same = [3.0, 1.0, 2.0]
    for test in (welch_p_greater, paired_p_greater):
        assert test(same, same) == 1.0
        assert test([0.0, 0.0], [0.0, 0.0]) == 1.0
        assert test([1.0, 1.0], [0.0, 0.0]) == 0.0
        assert test([0.0, 0.0], [1.0, 1.0]) == 1.0
    # equal means with noise: no evidence, whatever the level
    assert welch_p_greater([1.0, 3.0], [2.0, 2.0]) == 1.0 and paired_p_greater([1.0, 3.0], [2.0, 2.0]) == 1.0
    with pytest.raises(ValueError, match="at least 2"):
        welch_p_greater([1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        paired_p_greater([1.0, np.nan], [0.0, 1.0])


def test_the_paired_test_sees_a_difference_that_the_starting_states_hide_from_welch():
    """Every member's episode e starts from the same state: a small, consistent gain on widely spread
    starting states is evidence for the paired test and none for Welch's."""
    start = np.array([0.05, 0.30, 0.12, 0.22, 0.08, 0.27, 0.15, 0.19, 0.10, 0.25])  # block-to-goal, m
    moved = start - np.array([0.010, 0.012, 0.009, 0.011, 0.010, 0.013, 0.008, 0.010, 0.012, 0.011])
    assert paired_p_greater(-moved, -start) < 1e-6
    assert welch_p_greater(-moved, -start) > 0.3


# --- the rule on hand-made scores --------------------------------------------------------------


def test_all_tied_gives_no_copy_and_every_bottom_member_explores():
    pbt = _evidence_pbt(seed=0)
    hp = _hp(8)
    ev = Evidence(np.full((8, 6), -200.0))
    out = pbt.step([-200.0] * 8, hp, evidence=ev)
    assert len(out) == 2 and not any(e.copied for e in out)
    assert all(e.parent == e.member and e.decided == "explore" and e.p_value == 1.0 for e in out)
    assert all(e.old == hp[e.member] and e.new != e.old for e in out)  # explored from its own alpha


def test_ties_are_never_broken_by_member_index():
    """Under the paper rule the tied bottom quantile is always the highest indices; under evidence it is
    drawn at random, so every member is in it at some step."""
    pbt, paper = _evidence_pbt(seed=3), PBT(paper_alpha_space()[0], PBTConfig(), seed=3)
    ev, scores = Evidence(np.zeros((8, 4))), [0.0] * 8
    bottoms, paper_bottoms = set(), set()
    for _ in range(40):
        bottoms |= {e.member for e in pbt.step(scores, _hp(8), evidence=ev)}
        paper_bottoms |= {e.member for e in paper.step(scores, _hp(8))}
    assert paper_bottoms == {6, 7} and bottoms == set(range(8))


def test_clearly_better_members_are_copied():
    returns = np.tile(np.array([1.0, 2.0, 3.0, 4.0]), (8, 1))  # the same 4 starting states
    returns[[2, 5]] += 100.0  # members 2 and 5, the top quantile, are better on every episode
    out = _evidence_pbt(seed=1).step(list(returns.mean(1)), _hp(8), evidence=Evidence(returns))
    assert len(out) == 2 and all(e.copied and e.parent in (2, 5) and e.tested == e.parent for e in out)
    assert all(e.decided == "evidence" and e.on == "return" and e.p_value == 0.0 for e in out)
    assert all(e.new != e.old for e in out)  # explored from the parent's alpha


def test_a_drawn_parent_that_is_not_better_is_not_copied():
    """One member is better, the other top-quantile member ties the rest: a bottom member copies only when it
    drew the better one, and otherwise explores with the tested member recorded."""
    returns = np.tile(np.array([1.0, 2.0, 3.0, 4.0]), (8, 1))
    returns[5] += 100.0
    seen = set()
    for seed in range(20):
        for e in _evidence_pbt(seed=seed).step(list(returns.mean(1)), _hp(8), evidence=Evidence(returns)):
            assert e.copied == (e.tested == 5)
            assert (e.decided, e.parent) == (("evidence", 5) if e.copied else ("explore", e.member))
            seen.add(e.copied)
    assert seen == {True, False}


def test_equal_means_with_noise_give_no_copy_and_noise_alone_passes_at_about_the_level():
    rng = np.random.default_rng(7)
    # equal members: a starting-state effect shared by all, and noise of each member's own
    copies = decisions = 0
    pbt = _evidence_pbt(seed=2)
    for _ in range(300):
        returns = rng.normal(0.0, 50.0, 10)[None] + rng.normal(0.0, 30.0, (16, 10))
        out = pbt.step(list(returns.mean(1)), _hp(16), evidence=Evidence(returns))
        decisions += len(out)
        copies += sum(e.copied for e in out)
    # ranked on 5 episodes, tested on the other 5 at level 0.05: about 5% copy (1,200 decisions; ranking and
    # testing on the same episodes copies about 45%, benchmarks/selection_null.py)
    assert copies / decisions < 0.1
    # exactly equal means with different noise
    returns = np.array([[1.0, 3.0, 2.0, 2.0, 1.0, 3.0]] * 4 + [[2.0] * 6] * 4)
    out = _evidence_pbt().step(list(returns.mean(1)), _hp(8), evidence=Evidence(returns))
    assert not any(e.copied for e in out)


def test_nan_and_failed_members_are_always_replaced():
    returns = np.tile(np.arange(6.0), (8, 1))
    returns[1] = np.nan  # a member whose evaluation is not finite
    scores = list(returns.mean(1))
    failed = [False] * 8
    failed[6] = True
    out = _evidence_pbt(seed=0).step(scores, _hp(8), failed=failed, evidence=Evidence(returns))
    by = {e.member: e for e in out}
    assert by[1].copied and by[1].decided == "failed" and by[1].parent not in (1, 6)
    assert by[6].copied and by[6].decided == "failed" and by[6].parent not in (1, 6)


def test_on_a_goal_env_success_comes_first_then_the_final_distance():
    succ = np.zeros((8, 4))
    dist = np.tile(np.array([0.10, 0.20, 0.15, 0.25]), (8, 1))
    ret = np.full((8, 4), -50.0)
    # member 0 moves the block 2 cm closer in every episode: no success, but better on distance
    closer = dist.copy()
    closer[0] -= 0.02
    ok, p, on = parent_is_better(Evidence(ret, succ, closer), 0, 3, 0.05)
    assert ok and on == "distance" and p < 1e-12
    # a success rate below the member's is never made up for by distance
    lower = succ.copy()
    lower[3] = [1.0, 0.0, 0.0, 0.0]
    assert parent_is_better(Evidence(ret, lower, closer), 0, 3, 0.05)[0] is False
    # success decides first: member 2 succeeds everywhere, even with a larger final distance
    more = succ.copy()
    more[2] = 1.0
    far = dist.copy()
    far[2] += 0.05
    ok, _, on = parent_is_better(Evidence(ret, more, far), 2, 3, 0.05)
    assert ok and on == "success"
    # equal successes and distances: no evidence
    assert parent_is_better(Evidence(ret, succ, dist), 0, 3, 0.05) == (False, 1.0, "distance")


def test_the_evidence_rule_needs_the_evidence():
    with pytest.raises(ValueError, match="per-episode evaluation"):
        _evidence_pbt().step([0.0] * 4, _hp(4))
    with pytest.raises(ValueError, match="at least 4 evaluation episodes"):
        _evidence_pbt().step([0.0] * 4, _hp(4), evidence=Evidence(np.zeros((4, 3))))
    with pytest.raises(ValueError, match="is not allowed"):
        parent_is_better(Evidence(np.zeros((2, 2))), 0, 1, 0.05, test="student")


def test_the_evidence_rule_resumes_its_stream():
    rng = np.random.default_rng(0)
    runs = [rng.normal(0, 1, (8, 6)) + np.arange(8)[:, None] * 0.3 for _ in range(6)]
    a = _evidence_pbt(seed=5)
    full = [a.step(list(r.mean(1)), _hp(8), evidence=Evidence(r)) for r in runs]
    b = _evidence_pbt(seed=5)
    first = [b.step(list(r.mean(1)), _hp(8), evidence=Evidence(r)) for r in runs[:3]]
    c = _evidence_pbt(seed=99)
    c.load_state_dict(b.state_dict())
    rest = [c.step(list(r.mean(1)), _hp(8), evidence=Evidence(r)) for r in runs[3:]]
    assert first + rest == full


# --- the rules in runs -------------------------------------------------------------------------


def _table(folder: Path, name: str) -> pd.DataFrame:
    df = pd.read_csv(folder / f"{name}.csv", dtype=str, keep_default_na=False)
    return df.drop(columns=[TIMING[name]]) if name in TIMING else df


@pytest.mark.parametrize("name", sorted(PAPER_RUNS))
def test_the_paper_rule_is_bit_identical_to_the_code_before_the_option(tmp_path, name):
    """``selection = "paper"`` (the default) reproduces the tables of 3702cc7's code byte for byte."""
    folder = assistrl.train(PAPER_RUNS[name], tmp_path / name, progress=False, tensorboard=False).path
    for table in ("results", "lineage", "metrics"):
        ours, theirs = _table(folder, table), pd.read_csv(DATA / f"{name}_{table}.csv", dtype=str,
                                                           keep_default_na=False)
        pd.testing.assert_frame_equal(ours, theirs)
    assert not (folder / "selection.csv").exists()  # the paper rule's record is lineage.csv


@pytest.mark.slow
def test_a_tied_fetchpush_run_under_evidence_copies_nothing(tmp_path):
    """Every evaluation ties (no member touches the block at this budget): no exploit in lineage.csv,
    every decision an explore of the member's own alpha, and the report replays it with 0 by index."""
    spec = dict(PAPER_RUNS["push"], eval_episodes=4, pbt={"high": 20.0, "selection": "evidence"})
    folder = assistrl.train(spec, tmp_path / "run", progress=False, tensorboard=False).path
    episodes = pd.read_csv(folder / "episodes.csv")
    assert len(episodes) == 4 * 3 * 4 and episodes["distance"].notna().all()
    tied = [it for it, g in episodes.groupby("iteration")
            if g.groupby("member")["distance"].apply(tuple).nunique() == 1]
    assert tied == [0, 1, 2]  # the premise: every member's episodes end alike
    assert pd.read_csv(folder / "lineage.csv").empty
    sel = pd.read_csv(folder / "selection.csv")
    assert list(sel["decided"]) == ["explore", "explore"] and sel["parent"].isna().all()
    results = pd.read_csv(folder / "results.csv")
    assert results["cloned_from"].isna().all()
    for _, row in sel.iterrows():  # the explored alpha is the one the member trains with next
        nxt = results[(results.iteration == row.iteration + 1) & (results.member == row.member)]
        assert float(nxt["alpha"].iloc[0]) == pytest.approx(row.alpha_after)
    sig = selection_signal(load_run(folder))
    assert sig is not None and sig.rule == "evidence"
    assert (sig.steps, sig.by_evidence, sig.explored, sig.by_index, sig.all_tied) == (2, 0, 2, 0, 2)


def test_an_evidence_run_copies_on_evidence_and_the_report_replays_every_copy(tmp_path):
    spec = dict(PPO, iterations=4, eval_episodes=8, pbt={"selection": "evidence"})
    folder = assistrl.train(spec, tmp_path / "run", progress=False, tensorboard=False).path
    sel = pd.read_csv(folder / "selection.csv")
    lineage = pd.read_csv(folder / "lineage.csv")
    copies = sel[sel.decided == "evidence"]
    assert len(copies) == len(lineage) >= 1 and (copies["p_value"] < 0.05).all()
    assert list(copies["parent"].astype(int)) == list(lineage["parent"])
    sig = selection_signal(load_run(folder))
    assert sig.by_evidence == len(copies) and sig.by_index == 0
    assert sig.by_evidence + sig.explored + sig.failed == len(sel)
    # a copy whose evidence does not replay (a hand-edited parent) is counted as decided by index
    edited = tmp_path / "edited"
    shutil.copytree(folder, edited)
    table = pd.read_csv(edited / "selection.csv", dtype=str, keep_default_na=False)
    row = table.index[table["decided"] == "evidence"][0]
    table.loc[row, "parent"] = table.loc[row, "member"]  # a member is never better than itself
    table.to_csv(edited / "selection.csv", index=False)
    assert selection_signal(load_run(edited)).by_index == 1


@pytest.mark.parametrize("damage", ["none", "no-episodes", "member-out", "parent-out", "parent-empty", "nan"])
def test_a_windowed_run_is_replayed_as_it_ran_and_damaged_evidence_is_named(tmp_path, capsys, damage):
    """Under pbt.evidence_window = 3 selection.csv counts the pooled episodes and the report's replay pools
    them as the run did (every copy by evidence). Damaged evidence is said, never miscounted nor a
    traceback: no episodes.csv leaves the copies unreplayed; a bad member, parent or value is one line
    naming the file and the line."""
    from assistrl.cli import main

    spec = dict(PPO, iterations=5, eval_episodes=8, pbt={"selection": "evidence", "evidence_window": 3})
    folder = assistrl.train(spec, tmp_path / "run", progress=False, tensorboard=False).path
    sel = pd.read_csv(folder / "selection.csv")
    tested = sel[sel.decided != "failed"]
    assert (tested["member_episodes"] >= 4).all() and (tested["member_episodes"] > 4).any()
    copies = int((sel.decided == "evidence").sum())
    if damage == "none":
        sig = selection_signal(load_run(folder))
        assert sig.by_evidence == copies and sig.by_index == 0 and sig.unreplayed == 0
        return
    table = pd.read_csv(folder / "selection.csv", dtype=str, keep_default_na=False)
    episodes = pd.read_csv(folder / "episodes.csv", dtype=str, keep_default_na=False)
    row = table.index[table["decided"] == "evidence"]
    if damage == "no-episodes":
        (folder / "episodes.csv").unlink()
        sig = selection_signal(load_run(folder))
        assert sig.by_evidence == 0 and sig.by_index == 0 and sig.unreplayed == copies
        assert main(["report", str(folder)]) == 0
        assert f"{copies} not replayed (episodes.csv lacks the episodes of their step)" in \
            (folder / "REPORT.md").read_text()
        return
    if damage == "member-out":
        episodes.loc[0, "member"] = "9"
        episodes.to_csv(folder / "episodes.csv", index=False)
        needle = "episodes.csv, line 2: member 9"
    elif damage == "nan":
        episodes["return"] = "nan"
        episodes.to_csv(folder / "episodes.csv", index=False)
        needle = "cannot be replayed"
    else:
        assert len(row), "the tiny run copied nothing to damage"
        table.loc[row[0], "parent"] = "99" if damage == "parent-out" else ""
        table.to_csv(folder / "selection.csv", index=False)
        needle = f"selection.csv, line {row[0] + 2}: parent = "
    capsys.readouterr()
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err


@pytest.mark.slow
def test_an_evidence_run_is_the_same_resumed_and_on_two_shards(tmp_path):
    from assistrl.driver.experiment import run
    from assistrl.executors import ExecutorSpec
    from assistrl.spec.config import ExperimentConfig

    spec = dict(env="FetchReach-v4", population=4, iterations=4, steps_per_iteration=100, eval_episodes=4,
                num_workers=0, pbt={"high": 10.0, "selection": "evidence"},
                ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})
    whole = run(ExperimentConfig.from_dict(spec), tmp_path / "whole", progress=False, tensorboard=False)
    shards = run(ExperimentConfig.from_dict(spec), tmp_path / "shards", progress=False, tensorboard=False,
                 executor=ExecutorSpec(shards=2))
    run(ExperimentConfig.from_dict(spec), tmp_path / "resumed", progress=False, tensorboard=False, stop_after=2)
    resumed = run(None, tmp_path / "resumed", resume=True, progress=False, tensorboard=False)
    for table in ("results", "lineage", "episodes", "selection"):
        pd.testing.assert_frame_equal(_table(whole, table), _table(shards, table))
        pd.testing.assert_frame_equal(_table(whole, table), _table(resumed, table))


def test_the_default_rule_is_evidence_with_enough_episodes_and_a_recorded_spec_keeps_its_own():
    from assistrl.spec.config import ExperimentConfig

    assert ExperimentConfig().pbt.selection == "evidence"  # what `assistrl train` runs (claim E1 held)
    assert ExperimentConfig(eval_episodes=3).pbt.selection == "paper"  # too few episodes to rank and test
    assert ExperimentConfig(pbt={"selection": "paper"}).pbt.selection == "paper"
    assert ExperimentConfig(schedule="pbt-no-assist").pbt.selection == "evidence"
    # a config.json written before the rule had a name was made by the paper rule, and reads so
    old = {"schedule": "pbt", "pbt": {"high": 1.0}, "eval_episodes": 10}
    assert ExperimentConfig.from_dict(old, recorded=True).pbt.selection == "paper"
    # config.json always names the rule
    assert ExperimentConfig().to_dict()["pbt"]["selection"] == "evidence"
    with pytest.raises(ValueError, match="eval_episodes = 3 is not allowed: must be >= 4"):
        ExperimentConfig(eval_episodes=3, pbt={"selection": "evidence"})


# -- the evidence window: its false-copy rate and its power (benchmarks/selection_power.py) --------------

def _power_module():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "selection_power.py"
    spec = importlib.util.spec_from_file_location("assistrl_selection_power", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("kind", ["goal", "returns"])
@pytest.mark.parametrize("window", [1, 3])
def test_equal_members_are_copied_in_at_most_level_of_the_decisions(kind, window):
    """16 equal members for 400 iterations under PBT.step (4 bottom members each: 1,600 decisions): the
    share that copied stays within the level, allowing three standard errors of the estimate."""
    share, n = _power_module().population_false_rate(kind, 10, window, 400, seed=11)
    assert n == 1600
    assert share <= 0.05 + 3 * (0.05 * 0.95 / n) ** 0.5


@pytest.mark.parametrize("window", [1, 3])
def test_on_a_goal_environment_each_of_the_two_tests_runs_at_half_the_level(window):
    """Equal members that never succeed: only the final-distance test can copy, at level / 2 = 0.025. Run at
    the full level it would copy about 0.05 of the time, which this bound (three standard errors above
    0.025) refuses."""
    m = _power_module()
    rng = np.random.default_rng(5)
    copies = trials = 0
    for _ in range(1500):
        w = EvidenceWindow(window)
        for it in range(window):
            w.add(it, m.goal_episodes(rng, [0.0, 0.0], 10))
        a, b = w.pooled(0, 1, window - 1, "paired")
        copies += better_on(a, b, 0.05, "paired")[0]
        trials += 1
    assert copies / trials <= 0.025 + 3 * (0.025 * 0.975 / trials) ** 0.5


def test_the_window_finds_a_truly_better_parent_as_often_as_the_benchmark_says():
    """0.45 against 0.10 at eval_episodes = 10: the benchmark gives power 0.12 without a window and 0.83
    with a window of 3; 500 trials each land within four standard errors of those."""
    m = _power_module()
    rng = np.random.default_rng(7)
    one = m.pair_rate("goal", True, 10, 1, 500, rng)
    three = m.pair_rate("goal", True, 10, 3, 500, rng)
    se = (0.25 / 500) ** 0.5
    assert abs(one - 0.122) <= 4 * se and abs(three - 0.831) <= 4 * se
    assert three >= 0.6


def test_a_copy_restarts_the_childs_window_and_the_paired_test_pools_shared_iterations():
    ev = [Evidence(np.arange(8, dtype=float).reshape(2, 4) + it) for it in range(3)]
    w = EvidenceWindow(3)
    for it, e in enumerate(ev):
        w.add(it, e)
    assert w.iterations(0, 2) == [0, 1, 2]
    w.copied(1, 0)  # member 1 took another's weights after iteration 0
    assert w.iterations(1, 2) == [1, 2]
    a, b = w.pooled(0, 1, 2, "paired")
    assert a.episodes == b.episodes == 4 + 2  # iteration 1 whole, iteration 2's test half
    a, b = w.pooled(0, 1, 2, "welch")
    assert (a.episodes, b.episodes) == (4 + 4 + 2, 4 + 2)
    w.add(3, ev[0])
    assert w.iterations(0, 3) == [1, 2, 3]  # the window keeps 3 iterations
