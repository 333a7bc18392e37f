"""`assistrl train`: the spec, the run folder, PBT's bookkeeping, and resume after SIGKILL."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from assistrl.cli import main
from assistrl.experiment import COLUMNS, ExperimentConfig, load_config, run

# short episodes keep the tests fast: an untrained lander can hover for the full 1000 steps
TINY = dict(population=4, iterations=4, steps_per_iteration=64, eval_episodes=2, num_workers=0,
            env_kwargs={"max_episode_steps": 100},
            ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})


def _rows(path: Path) -> list[dict]:
    with open(path / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _without_wall_time(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


def test_run_folder_has_one_row_per_repeat_iteration_member(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "repeats": 2})
    out = run(cfg, tmp_path / "run", progress=False)
    rows = _rows(out)
    assert list(rows[0]) == COLUMNS
    keys = [(int(r["repeat"]), int(r["iteration"]), int(r["member"])) for r in rows]
    assert sorted(keys) == [(r, i, m) for r in range(2) for i in range(4) for m in range(4)]
    assert [int(r["env_steps"]) for r in rows if r["member"] == "0" and r["repeat"] == "0"] == [64, 128, 192, 256]
    resolved = json.loads((out / "config.json").read_text())
    assert resolved["population"] == 4 and resolved["pbt"]["quantile_fraction"] == 0.25
    assert resolved["ppo"]["num_envs"] == 2
    assert (out / "final_repeat1.pt").is_file() and (out / "lineage.csv").is_file()




def test_pbt_clone_takes_parents_alpha_times_a_factor(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "pbt": {"resample_probability": 0.0}})
    rows = _rows(run(cfg, tmp_path / "run", progress=False))
    table = {(int(r["iteration"]), int(r["member"])): r for r in rows}
    n_clones = 0
    for (i, m), r in table.items():
        # exactly one member per iteration (ceil(4 * 0.25) = 1) is replaced, by one of the top quarter
        if r["cloned_from"]:
            n_clones += 1
            parent = int(r["cloned_from"])
            scores = {k: float(table[(i, k)]["eval_return"]) for k in range(4)}
            assert scores[parent] == max(scores.values())
            assert scores[m] == min(scores.values())
            if i + 1 < 4:
                ratio = float(table[(i + 1, m)]["alpha"]) / float(table[(i, parent)]["alpha"])
                clipped = float(table[(i + 1, m)]["alpha"]) in (1e-4, 1.0)
                assert clipped or ratio == pytest.approx(1.2) or ratio == pytest.approx(0.8)
    assert n_clones == 4  # one per iteration, the last iteration included


def test_pbt_no_assist_holds_alpha_at_zero_and_still_exploits(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "schedule": "pbt-no-assist", "name": "pbt-no-assist"})
    rows = _rows(run(cfg, tmp_path / "run", progress=False))
    assert {float(r["alpha"]) for r in rows} == {0.0}
    assert sum(1 for r in rows if r["cloned_from"]) == 4


def test_step_and_constant_schedules_spread_alphas_over_members(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "schedule": "step", "alpha": [0.0, 0.01], "step_until": 2})
    rows = _rows(run(cfg, tmp_path / "run", progress=False))
    got = {(int(r["iteration"]), int(r["member"])): float(r["alpha"]) for r in rows}
    assert [got[(0, m)] for m in range(4)] == [0.0, 0.01, 0.0, 0.01]
    assert [got[(2, m)] for m in range(4)] == [0.0] * 4
    assert not any(r["cloned_from"] for r in rows)


def test_replay_applies_the_best_members_lineage(tmp_path):
    src = run(ExperimentConfig.from_dict(TINY), tmp_path / "pbt", progress=False)
    from assistrl.schedules import best_final_member, lineage_trace

    rows = _rows(src)
    trace = lineage_trace(rows, best_final_member(rows))
    cfg = ExperimentConfig.from_dict({**TINY, "schedule": "replay", "replay_from": str(src), "name": "replay"})
    replay_rows = _rows(run(cfg, tmp_path / "replay", progress=False))
    for r in replay_rows:
        assert float(r["alpha"]) == pytest.approx(trace[int(r["iteration"])])


@pytest.mark.parametrize(
    "change,message",
    [
        ({"env": "Pong-v5"}, "env = 'Pong-v5'"),
        ({"algo": "a2c"}, "algo = 'a2c'"),
        ({"population": 1}, "population"),
        ({"pbt": {"low": -1.0}}, "pbt.low"),
        ({"pbt": {"quantile_fraction": 0.7}}, "quantile_fraction"),
        ({"schedule": "cosine"}, "schedule = 'cosine'"),
        ({"alpha": [-0.5], "schedule": "constant"}, "alpha"),
        ({"ppo": {"learnig_rate": 1.0}}, "unknown PPO option"),
        ({"populaton": 4}, "unknown key"),
    ],
)
def test_bad_configuration_stops_before_training(change, message):
    with pytest.raises(ValueError, match=message):
        ExperimentConfig.from_dict({**TINY, **change})


def test_toml_file_equals_flags_and_unknown_toml_keys_are_refused(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('population = 4\niterations = 2\nsteps_per_iteration = 64\neval_episodes = 2\nnum_workers = 0\n'
                    'schedule = "constant"\nalpha = [0.0, 0.1]\n[ppo]\nnum_envs = 2\nnum_minibatches = 2\n'
                    'update_epochs = 1\n')
    assert main(["train", "--config", str(spec), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert main(["train", "--population", "4", "--iterations", "2", "--steps-per-iteration", "64", "--eval-episodes",
                 "2", "--num-workers", "0", "--schedule", "constant", "--alpha", "0.0", "0.1", "--num-envs", "2",
                 "--set", "ppo.num_minibatches=2", "--set", "ppo.update_epochs=1", "--out", str(tmp_path / "b"),
                 "--quiet"]) == 0
    a, b = _without_wall_time(_rows(tmp_path / "a")), _without_wall_time(_rows(tmp_path / "b"))
    assert a == b
    spec.write_text("populaton = 4\n")
    assert main(["train", "--config", str(spec), "--out", str(tmp_path / "c")]) == 2
    assert "unknown key(s) ['populaton']" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown key"):
        load_config(spec)


def test_existing_run_folder_is_not_overwritten(tmp_path, capsys):
    cfg = ExperimentConfig.from_dict({**TINY, "iterations": 1})
    run(cfg, tmp_path / "run", progress=False)
    with pytest.raises(FileExistsError, match="--resume"):
        run(cfg, tmp_path / "run", progress=False)


def test_stop_and_resume_gives_the_same_results(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "repeats": 2})
    ref = _rows(run(cfg, tmp_path / "ref", progress=False))
    run(cfg, tmp_path / "cut", progress=False, stop_after=3)
    assert len(_rows(tmp_path / "cut")) == 3 * 4
    run(None, tmp_path / "cut", resume=True, progress=False, stop_after=3)  # crosses into repeat 1
    run(None, tmp_path / "cut", resume=True, progress=False)
    assert _without_wall_time(_rows(tmp_path / "cut")) == _without_wall_time(ref)


def test_sigkill_mid_iteration_then_resume_matches_uninterrupted_run(tmp_path):
    args = ["--population", "4", "--iterations", "6", "--steps-per-iteration", "256", "--eval-episodes", "2",
            "--num-workers", "2", "--num-envs", "2", "--set", "ppo.num_minibatches=2",
            "--set", "env_kwargs.max_episode_steps=200", "--quiet"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "assistrl.cli", "train", *args]
    subprocess.run([*cmd, "--out", str(tmp_path / "ref")], check=True, env=env, timeout=300)
    cut = tmp_path / "cut"
    proc = subprocess.Popen([*cmd, "--out", str(cut)], env=env, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and not (cut / "results.csv").exists():
        time.sleep(0.05)
    time.sleep(0.3)  # somewhere inside a later iteration
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(_rows(cut)) // 4
    assert 1 <= done < 6, f"the kill should land mid-run, {done} iterations were done"
    subprocess.run([*cmd[:3], "train", "--resume", str(cut), "--quiet"], check=True, env=env, timeout=300)
    assert _without_wall_time(_rows(cut)) == _without_wall_time(_rows(tmp_path / "ref"))

