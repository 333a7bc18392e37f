"""Members whose loss, weights or returns become non-finite: marked failed in results.csv (its last
column, ``failed``), never an exploit source, replaced under PBT, counted in the progress line and the
report; a run whose every member failed stops in one line with a non-zero exit. Finite members' numbers
are untouched (tests/test_bad_input.py), and a table without the column reads as all 0."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import assistrl
from assistrl.cli import main
from assistrl.schedules.pbt import PBT
from assistrl.schedules.pbt_config import LogUniform, PBTConfig

FLAGS = ["--population", "4", "--iterations", "3", "--steps-per-iteration", "64", "--eval-episodes", "1",
         "--num-workers", "0", "--set", "env_kwargs.max_episode_steps=50", "--set", "ppo.num_envs=2",
         "--set", "ppo.num_minibatches=2", "--set", "ppo.update_epochs=1", "--quiet", "--no-tensorboard"]


def rows(out: Path, name: str = "results.csv") -> list[dict]:
    with open(out / name, newline="") as f:
        return list(csv.DictReader(f))


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ----------------------------------------------------------------------------------------------- PBT
def _pbt(seed: int) -> PBT:
    return PBT({"alpha": LogUniform(1e-4, 1.0)}, PBTConfig(quantile_fraction=0.25), seed=seed)


@pytest.mark.parametrize("seed", range(20))
def test_without_failed_members_the_decisions_are_those_without_the_mask(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 17))
    a, b, c = _pbt(seed), _pbt(seed), _pbt(seed)
    hparams = a.initial(n)
    b.initial(n), c.initial(n)
    for _ in range(5):
        scores = [float(x) if x > -1.5 else math.nan for x in rng.standard_normal(n)]
        ea, eb, ec = a.step(scores, hparams), b.step(scores, hparams, failed=None), c.step(scores, hparams,
                                                                                              failed=[False] * n)
        assert ea == eb == ec
        assert a.state_dict() == b.state_dict() == c.state_dict()
        for e in ea:
            hparams[e.member] = e.new


def test_failed_members_are_never_parents_and_are_all_replaced():
    pbt = _pbt(0)
    hparams = pbt.initial(8)
    # members 1, 4 and 6 failed; member 4's score is even the best (a caller may pass any score)
    scores = [5.0, math.nan, 3.0, 2.0, 99.0, 1.0, math.nan, 4.0]
    failed = [False, True, False, False, True, False, True, False]
    exploits = pbt.step(scores, hparams, failed=failed)
    replaced = {e.member for e in exploits}
    assert replaced == {1, 4, 6}  # the bottom quantile (1 and 6, NaN) and every other failed member (4)
    assert {e.parent for e in exploits} <= {0, 7}  # the 2 best healthy members
    assert pbt.step(scores, hparams, failed=[True] * 8) == []  # no healthy parent: nothing to clone
    with pytest.raises(ValueError, match="failed must have one flag per member"):
        pbt.step(scores, hparams, failed=[True])
    with pytest.raises(ValueError, match=r"failed\[0\] must be true or false"):
        pbt.step(scores, hparams, failed=[1] * 8)


# ------------------------------------------------------------------------------------ whole runs
def test_a_run_whose_every_member_fails_stops_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", *FLAGS, "--learning-rate", "1e30", "--out", str(out)]) == 2
    line = one_line(capsys)
    assert line.startswith("assistrl train: error: every member has failed by iteration 0 of repeat 0"), line
    assert "(member 0: its tensor '" in line and "values not finite)" in line, line  # which tensor, which value
    table = rows(out)
    assert list(table[0])[-1] == "failed" and {r["failed"] for r in table} == {"1"}
    assert {r["eval_return"] for r in table} == {""}
    assert not rows(out, "lineage.csv")  # a failed member is never an exploit source
    # resuming it says the same at once, and trains nothing more
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 2
    assert "every member has failed by iteration 0" in one_line(capsys)
    assert rows(out) == table


@pytest.mark.slow
def test_report_and_plot_count_failed_members_and_mark_an_unfinished_run(tmp_path):
    from assistrl.analysis import write_report
    from assistrl.analysis.io import load_run
    from assistrl.analysis.plots import plot_figures

    out = tmp_path / "run"
    assert main(["train", *FLAGS, "--learning-rate", "1e30", "--out", str(out)]) == 2
    report = write_report([out], tmp_path / "REPORT.md", n_resamples=20).read_text()
    assert "| 3 (unfinished: 1 of 3 iterations) |" in report and "| 4 of 4 |" in report  # the runs table
    assert "**Unfinished runs** (iterations done of planned): " in report and " pbt (1 of 3 iterations)." in report
    plots = plot_figures([load_run(out)], tmp_path / "png", n_resamples=20)
    evals = [p for p in plots if p.kind == "eval_return"]
    assert evals and evals[0].path.is_file()  # drawn, saying why it has no curve
    assert evals[0].caption.startswith("Nothing to draw: every member failed")
    assert all("[pbt unfinished: 1 of 3 iterations]" in p.caption for p in plots)  # as in each title


def _register_poisoned_env() -> None:
    """CartPole whose members trained with alpha >= 0.5 get NaN rewards from step 20 of every episode."""
    class Poison(assistrl.Assist):
        dim = 0

        def before_step(self, env, action, alpha):
            env.unwrapped.poisoned = alpha >= 0.5
            return action

    class NaNAfter(gym.Wrapper):
        def reset(self, **kw):
            self.t = 0
            return self.env.reset(**kw)

        def step(self, action):
            obs, r, term, trunc, info = self.env.step(action)
            self.t += 1
            if getattr(self.env.unwrapped, "poisoned", False) and self.t >= 20:
                r = float("nan")
            return obs, r, term, trunc, info

    assistrl.register_assist("PoisonedPole-v1", Poison, make_env=lambda **kw: NaNAfter(gym.make("CartPole-v1", **kw)),
                             overwrite=True)


def test_pbt_replaces_every_failed_member_and_never_clones_one(tmp_path):
    from assistrl.driver.experiment import run

    _register_poisoned_env()
    spec = dict(env="PoisonedPole-v1", population=8, iterations=4, steps_per_iteration=64, eval_episodes=1,
                num_workers=0, seed=5, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1},
                pbt={"init_low": 0.2, "low": 0.2, "high": 1.0, "quantile_fraction": 0.125,
                     "resample_probability": 0.0})
    out = run(spec, tmp_path / "run", progress=False, tensorboard=False)
    table = rows(out)
    by = {(int(r["iteration"]), int(r["member"])): r for r in table}
    failed_at = {i: {m for m in range(8) if by[(i, m)]["failed"] == "1"} for i in range(4)}
    assert failed_at[0] and len(failed_at[0]) > 1, "seed 5 must start with more failed members than the quantile"
    for i in range(3):
        cloned = {m for m in range(8) if by[(i, m)]["cloned_from"]}
        assert failed_at[i] <= cloned  # every failed member is replaced, not only the bottom 1
        assert not {int(by[(i, m)]["cloned_from"]) for m in cloned} & failed_at[i]  # never from a failed one
        for m in failed_at[i]:
            assert by[(i, m)]["eval_return"] == "" and by[(i, m)]["train_return"] == ""
    parents = {int(r["parent"]) for r in rows(out, "lineage.csv")}
    assert not any(p in failed_at[int(r["iteration"])] for r in rows(out, "lineage.csv") for p in [int(r["parent"])])
    assert parents


def test_a_table_without_the_failed_column_reads_as_all_zero(tmp_path):
    from assistrl.analysis.io import load_run
    from assistrl.run.tables import read_results_columns

    out = tmp_path / "old"
    assert main(["train", *FLAGS, "--schedule", "constant", "--alpha", "0", "--iterations", "1",
                 "--out", str(out)]) == 0
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0].endswith(",failed")
    (out / "results.csv").write_text("\n".join(ln.rsplit(",", 1)[0] for ln in lines) + "\n")
    cols = read_results_columns(out)
    assert (cols["failed"] == 0).all() and len(cols["failed"]) == 4
    assert load_run(out).failed_at_end() == (0, 4)
