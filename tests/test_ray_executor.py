"""The Ray executor (`assistrl train --backend ray`): the same results.csv as a local run, whatever the
number of actors, through faults, and across two Ray nodes.

One Ray instance (2 CPUs) serves the module; the two-node cluster test shuts it down and starts its own.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from holding import start_held
from tiny_specs import DDPG, PPO

from assistrl.cli import main
from assistrl.driver.experiment import run
from assistrl.executors import ExecutorSpec
from assistrl.executors.local import make_population
from assistrl.spec.config import ExperimentConfig

ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]' (the test extra has it)")

#: every test here runs experiments on Ray actors (3-17 s each on 2 cores): the slow tier
pytestmark = pytest.mark.slow



@pytest.fixture(scope="module")
def ray_cluster():
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    yield
    ray.shutdown()


def _table(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv").drop(columns="wall_time_s")


@pytest.fixture(scope="module")
def local_runs(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("local")
    return {name: run(ExperimentConfig.from_dict(spec), base / name, progress=False, tensorboard=False)
            for name, spec in (("ppo", PPO), ("ddpg", DDPG))}


@pytest.mark.parametrize("algo,actors", [("ppo", 1), ("ppo", 2), ("ppo", 4), ("ddpg", 1), ("ddpg", 2), ("ddpg", 4)])
def test_ray_gives_the_local_results_at_any_number_of_actors(algo, actors, ray_cluster, local_runs, tmp_path):
    spec = PPO if algo == "ppo" else DDPG
    out = run(ExperimentConfig.from_dict(spec), tmp_path / "ray", progress=False, tensorboard=False,
              executor=ExecutorSpec("ray", actors=actors))
    local = local_runs[algo]
    pd.testing.assert_frame_equal(_table(out), _table(local))
    assert (out / "lineage.csv").read_text() == (local / "lineage.csv").read_text()
    assert len(pd.read_csv(out / "lineage.csv")) > 0  # PBT did exploit across shards
    # the final checkpoint holds the same members as the local one's
    from assistrl.run.checkpoint import load_checkpoint

    a, b = load_checkpoint(out / "final_repeat0.pt"), load_checkpoint(local / "final_repeat0.pt")
    for k, t in a["population"]["tensors"].items():
        assert t.equal(b["population"]["tensors"][k]), k


def test_a_killed_actor_is_restarted_from_the_last_checkpoint_and_the_results_are_the_same(ray_cluster, tmp_path):
    """A lost machine: the process of one actor is killed in the middle of a run."""
    from assistrl.executors.ray import RayExecutor

    cfg = ExperimentConfig.from_dict(PPO)
    alphas = [0.0, 0.1, 0.01, 0.3]

    def go(ex, kill_at: int | None = None):
        out = []
        try:
            for i in range(3):
                ex.set_alphas(alphas)
                if i == kill_at:
                    os.kill(ex.actor_pids()[1], signal.SIGKILL)
                stats = ex.train_iteration()
                ev = ex.evaluate(seed_key=i)
                if i == 1:
                    ex.copy_member(0, 3)  # across shards
                    ex.copy_member(2, 1)
                ex.state_dict()  # the driver's checkpoint of every iteration
                out.append((stats.train_return.tolist(), ev.returns.tolist()))
            return out
        finally:
            ex.close()

    local = go(make_population(cfg, 5))
    ex = RayExecutor(cfg, 5, actors=2)
    killed = go(ex, kill_at=1)
    assert ex.restarts == 1
    assert str(killed) == str(local)  # NaN-safe equality of the nested lists


def _train_cmd(out: Path) -> list[str]:
    return [sys.executable, "-m", "assistrl.cli", "train", "--backend", "ray", "--actors", "2", "--out", str(out),
            "--population", "4", "--iterations", "4", "--steps-per-iteration", "64", "--eval-episodes", "1",
            "--num-envs", "2", "--num-workers", "0", "--set", "ppo.num_minibatches=2", "--set", "ppo.update_epochs=1",
            "--set", "env_kwargs.max_episode_steps=60", "--quiet", "--no-tensorboard"]


def test_sigkill_of_the_driver_then_resume_gives_the_uninterrupted_results(tmp_path):
    out = tmp_path / "run"
    # held inside iteration 2 (tests/holding.py): iterations 0 and 1 are written, the rest is not
    proc = start_held(_train_cmd(out), 2, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(pd.read_csv(out / "results.csv"))
    assert done == 8
    assert main(["train", "--resume", str(out), "--backend", "ray", "--quiet", "--no-tensorboard"]) == 0
    whole = run(ExperimentConfig.from_dict(__import__("json").loads((out / "config.json").read_text())),
                tmp_path / "local", progress=False, tensorboard=False)
    pd.testing.assert_frame_equal(_table(out), _table(whole))


def test_two_nodes_run_a_small_pbt_with_the_local_results(local_runs, tmp_path):
    from ray.cluster_utils import Cluster

    if ray.is_initialized():
        ray.shutdown()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    try:
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, logging_level="ERROR")
        assert len([n for n in ray.nodes() if n["Alive"]]) == 2
        out = run(ExperimentConfig.from_dict(PPO), tmp_path / "ray", progress=False, tensorboard=False,
                  executor=ExecutorSpec("ray", actors=2, cpus_per_actor=1))
        pd.testing.assert_frame_equal(_table(out), _table(local_runs["ppo"]))
    finally:
        ray.shutdown()
        cluster.shutdown()


# -- bad input ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("argv,message", [
    (["--actors", "0"], "--actors 0 is not allowed: must be an integer >= 1"),
    (["--actors", "5"], "--actors 5 is not allowed: at most one actor per member (this run has 4 members)"),
    (["--cpus-per-actor", "-1"], "--cpus-per-actor -1.0 is not allowed: must be a finite number > 0"),
    (["--address", "127.0.0.1:1"], "--address '127.0.0.1:1': nothing answers there"),
    (["--address", "nonsense"], "--address 'nonsense' is not allowed: give HOST:PORT"),
    (["--actors", "2", "--cpus-per-actor", "3"], "--actors 2 x --cpus-per-actor 3 = 6 CPUs, but the Ray cluster has"),
])
def test_bad_ray_options_are_one_line_and_leave_no_folder(argv, message, tmp_path, capsys):
    out = tmp_path / "run"
    t = time.time()
    code = main(["train", "--backend", "ray", "--population", "4", "--iterations", "1", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert time.time() - t < 30
    assert not out.exists()


def test_ray_options_need_the_ray_backend(tmp_path, capsys):
    assert main(["train", "--actors", "2", "--out", str(tmp_path / "x")]) == 2
    assert "--actors need" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_without_ray_the_error_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    assert main(["train", "--backend", "ray", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "pip install 'assistrl[ray]'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_a_local_run_resumes_on_ray_with_the_same_results_and_says_so(ray_cluster, local_runs, tmp_path, capsys):
    out = tmp_path / "run"
    run(ExperimentConfig.from_dict(PPO), out, progress=False, tensorboard=False, stop_after=1)
    run(None, out, resume=True, progress=False, tensorboard=False, executor=ExecutorSpec("ray", actors=2))
    assert "continues on ray; the results do not depend on the backend" in capsys.readouterr().err
    pd.testing.assert_frame_equal(_table(out), _table(local_runs["ppo"]))
    info = __import__("json").loads((out / "backend.json").read_text())
    assert [p["backend"] for p in info["parts"]] == ["local", "ray"] and info["parts"][1]["iterations_done"] == 1
