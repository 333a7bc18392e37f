"""`assistrl train`: the spec, the run folder, PBT's bookkeeping, and resume after SIGKILL."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from holding import start_held

from assistrl.cli import main
from assistrl.driver.experiment import run
from assistrl.run.folder import RESULTS_COLUMNS
from assistrl.spec.config import ExperimentConfig
from assistrl.spec.files import load_config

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
    assert list(rows[0]) == RESULTS_COLUMNS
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
    # one per iteration except after the last: the final weights are the ones the last rows evaluated
    assert n_clones == 3
    assert not any(r["cloned_from"] for r in rows if int(r["iteration"]) == 3)


def test_pbt_no_assist_holds_alpha_at_zero_and_still_exploits(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "schedule": "pbt-no-assist", "name": "pbt-no-assist"})
    rows = _rows(run(cfg, tmp_path / "run", progress=False))
    assert {float(r["alpha"]) for r in rows} == {0.0}
    assert sum(1 for r in rows if r["cloned_from"]) == 3


def test_step_and_constant_schedules_spread_alphas_over_members(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "schedule": "step", "alpha": [0.0, 0.01], "step_until": 2})
    rows = _rows(run(cfg, tmp_path / "run", progress=False))
    got = {(int(r["iteration"]), int(r["member"])): float(r["alpha"]) for r in rows}
    assert [got[(0, m)] for m in range(4)] == [0.0, 0.01, 0.0, 0.01]
    assert [got[(2, m)] for m in range(4)] == [0.0] * 4
    assert not any(r["cloned_from"] for r in rows)


def test_replay_applies_the_best_members_lineage(tmp_path):
    src = run(ExperimentConfig.from_dict(TINY), tmp_path / "pbt", progress=False)
    from assistrl.run.lineage import best_final_member, lineage_trace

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
        ({"ppo": {"learnig_rate": 1.0}}, r"unknown key\(s\) in \[ppo\]: \['learnig_rate'\]; allowed: .*learning_rate"),
        ({"populaton": 4}, "unknown key"),
        # wrong types are named, not left to fail deep inside (or, for booleans, silently truthy)
        ({"ppo": {"learning_rate": "abc"}}, r"ppo.learning_rate = 'abc' is not allowed: must be a number"),
        ({"ppo": {"learning_rate": ".001"}}, r"digit before the point: write 0.001"),
        ({"ppo": {"norm_adv": "yes"}}, r"ppo.norm_adv = 'yes' .* true or false"),
        ({"ppo": {"hidden_sizes": "abc"}}, r"ppo.hidden_sizes = 'abc'"),
        ({"ppo": {"num_envs": 2.5}}, r"ppo.num_envs = 2.5 .* an integer"),
        ({"ppo": 3}, r"ppo = 3 is not allowed: must be a table"),
        ({"env_kwargs": 3}, r"env_kwargs = 3"),
        ({"pbt": 3}, r"pbt = 3"),
        ({"pbt": {"perturbation_factors": 3}}, r"pbt.perturbation_factors = 3"),
        ({"pbt": {"quantile_fraction": "a"}}, r"pbt.quantile_fraction = 'a'"),
        # the algorithm sections are type-checked; a section of an algorithm not in use is refused
        ({"algo": "ddpg", "ddpg": {"exploit_copies_buffer": "False"}},
         r"ddpg.exploit_copies_buffer = 'False' .* lower case: false"),
        ({"algo": "td3", "td3": {"bogus": 1}}, r"unknown key\(s\) in \[td3\]: \['bogus'\]"),
        ({"td3": {"batch_size": 64}}, r"algo is 'ppo', so td3.batch_size would be ignored"),
        ({"schedule": "replay", "replay_from": "/nonexistent/run"}, r"replay_from = '/nonexistent/run'"),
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
    assert "unknown key(s): ['populaton']" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown key"):
        load_config(spec)


def test_algorithm_flags_go_to_the_config_files_algorithm(tmp_path):
    from assistrl.cli import build_parser, train_config

    spec = tmp_path / "d.toml"
    spec.write_text('algo = "ddpg"\nenv = "FetchReach-v4"\n')
    cfg = train_config(build_parser().parse_args(["train", "--config", str(spec), "--gamma", "0.5", "--num-envs", "4"]))
    assert cfg.ddpg == {"gamma": 0.5, "num_envs": 4} and cfg.ppo == {}
    assert cfg.algo_config().gamma == 0.5 and cfg.algo_config().num_envs == 4
    with pytest.raises(ValueError, match="--learning-rate is not an option of ddpg"):
        train_config(build_parser().parse_args(["train", "--config", str(spec), "--learning-rate", "1e-3"]))
    # --algo on the command line wins over the file's
    cfg = train_config(build_parser().parse_args(["train", "--config", str(spec), "--algo", "td3", "--gamma", "0.9"]))
    assert cfg.algo == "td3" and cfg.td3 == {"gamma": 0.9}


def test_default_name_is_the_schedule():
    assert ExperimentConfig.from_dict({**TINY, "schedule": "none"}).name == "none"
    assert ExperimentConfig.from_dict({**TINY, "schedule": "none", "name": "baseline"}).name == "baseline"
    assert ExperimentConfig().name == "pbt"


def test_resume_refuses_spec_flags(tmp_path, capsys):
    run(ExperimentConfig.from_dict({**TINY, "iterations": 1}), tmp_path / "run", progress=False)
    before = (tmp_path / "run" / "results.csv").read_text()
    assert main(["train", "--resume", str(tmp_path / "run"), "--iterations", "100", "--population", "64"]) == 2
    err = capsys.readouterr().err
    assert "--resume" in err and "iterations" in err and "population" in err
    assert (tmp_path / "run" / "results.csv").read_text() == before


def test_bad_env_kwargs_and_action_space_are_refused_before_a_run_folder_exists(tmp_path):
    with pytest.raises(ValueError, match=r"env_kwargs = \{'continous': True\} is not accepted by LunarLander-v3: .*"
                                         r"its assist takes mode, clamp_compensation, every other key goes to the env"):
        run(ExperimentConfig.from_dict({**TINY, "env_kwargs": {"continous": True}}), tmp_path / "a", progress=False)
    assert not (tmp_path / "a").exists()
    with pytest.raises(ValueError, match="algo = 'ddpg' needs continuous actions"):
        run(ExperimentConfig.from_dict({**TINY, "algo": "ddpg", "ppo": {}}), tmp_path / "b", progress=False)
    assert not (tmp_path / "b").exists()


def test_replay_needs_a_pbt_source_covering_the_run(tmp_path):
    short = run(ExperimentConfig.from_dict({**TINY, "iterations": 2}), tmp_path / "pbt", progress=False)
    with pytest.raises(ValueError, match=r"has 2 iteration\(s\) of alpha schedule; this run needs 4"):
        ExperimentConfig.from_dict({**TINY, "schedule": "replay", "replay_from": str(short)})
    const = run(ExperimentConfig.from_dict({**TINY, "schedule": "constant"}), tmp_path / "const", progress=False)
    with pytest.raises(ValueError, match="must be a PBT run; that folder's schedule is 'constant'"):
        ExperimentConfig.from_dict({**TINY, "schedule": "replay", "replay_from": str(const)})


def test_existing_run_folder_is_not_overwritten(tmp_path, capsys):
    cfg = ExperimentConfig.from_dict({**TINY, "iterations": 1})
    run(cfg, tmp_path / "run", progress=False)
    with pytest.raises(FileExistsError, match="--resume"):
        run(cfg, tmp_path / "run", progress=False)
    # a run killed before its first checkpoint left only config.json (or a Ray run's backend.json):
    # a new run must not take the folder over either
    for name in ("config.json", "backend.json"):
        (tmp_path / name).mkdir()
        (tmp_path / name / name).write_text("{}")
        with pytest.raises(FileExistsError, match=rf"already holds a run \({name}\)"):
            run(cfg, tmp_path / name, progress=False)


def test_stop_and_resume_gives_the_same_results(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "repeats": 2})
    ref = _rows(run(cfg, tmp_path / "ref", progress=False))
    run(cfg, tmp_path / "cut", progress=False, stop_after=3)
    assert len(_rows(tmp_path / "cut")) == 3 * 4
    run(None, tmp_path / "cut", resume=True, progress=False, stop_after=3)  # crosses into repeat 1
    run(None, tmp_path / "cut", resume=True, progress=False)
    assert _without_wall_time(_rows(tmp_path / "cut")) == _without_wall_time(ref)


@pytest.mark.slow
def test_sigkill_mid_iteration_then_resume_matches_uninterrupted_run(tmp_path):
    args = ["--population", "4", "--iterations", "6", "--steps-per-iteration", "256", "--eval-episodes", "2",
            "--num-workers", "2", "--num-envs", "2", "--set", "ppo.num_minibatches=2",
            "--set", "env_kwargs.max_episode_steps=200", "--quiet"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "assistrl.cli", "train", *args]
    subprocess.run([*cmd, "--out", str(tmp_path / "ref")], check=True, env=env, timeout=300)
    cut = tmp_path / "cut"
    # held inside iteration 2 (tests/holding.py): trained, not yet evaluated, iterations 0 and 1 written
    proc = start_held([*cmd, "--out", str(cut)], 2, env=env, preexec_fn=os.setsid)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(_rows(cut)) // 4
    assert done == 2, f"the kill should land inside iteration 2, {done} iterations were done"
    subprocess.run([*cmd[:3], "train", "--resume", str(cut), "--quiet"], check=True, env=env, timeout=300)
    assert _without_wall_time(_rows(cut)) == _without_wall_time(_rows(tmp_path / "ref"))

