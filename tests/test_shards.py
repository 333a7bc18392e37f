"""The local sharded executor (`assistrl train --shards K`): the same numbers as one population, whatever
K, across a resume with another K, and one line when a shard dies or --shards is bad."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pandas as pd
import pytest
import torch
from tiny_specs import DDPG, PPO

from assistrl.cli import main
from assistrl.driver.experiment import run
from assistrl.executors import ExecutorSpec, make_executor
from assistrl.executors.process import ProcessExecutor, ShardDied
from assistrl.run.checkpoint import load_checkpoint
from assistrl.spec.config import ExperimentConfig


def _table(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv").drop(columns="wall_time_s")


def _same_run(a: Path, b: Path) -> None:
    pd.testing.assert_frame_equal(_table(a), _table(b))
    assert (a / "lineage.csv").read_text() == (b / "lineage.csv").read_text()
    x, y = load_checkpoint(a / "final_repeat0.pt"), load_checkpoint(b / "final_repeat0.pt")
    for k, t in x["population"]["tensors"].items():
        assert t.equal(y["population"]["tensors"][k]), k


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("one")
    return {name: run(ExperimentConfig.from_dict(spec), base / name, progress=False, tensorboard=False)
            for name, spec in (("ppo", PPO), ("ddpg", DDPG))}


@pytest.mark.parametrize("algo,shards", [("ppo", 2), pytest.param("ppo", 3, marks=pytest.mark.slow),
                                         pytest.param("ddpg", 2, marks=pytest.mark.slow)])
def test_shards_give_the_numbers_of_one_population(algo, shards, one_process, tmp_path):
    spec = PPO if algo == "ppo" else DDPG
    out = run(ExperimentConfig.from_dict(spec), tmp_path / "sharded", progress=False, tensorboard=False,
              executor=ExecutorSpec(shards=shards))
    _same_run(out, one_process[algo])
    assert len(pd.read_csv(out / "lineage.csv")) > 0  # PBT did exploit, across shards too


def test_a_checkpoint_continues_the_same_with_another_number_of_shards():
    cfg = ExperimentConfig.from_dict(PPO)
    alphas = [0.0, 0.1, 0.01, 0.3]

    def step(ex) -> tuple:
        ex.set_alphas(alphas)
        stats = ex.train_iteration()
        ev = ex.evaluate(seed_key=ex.iteration)
        return stats.train_return.tolist(), ev.returns.tolist()

    two = make_executor(cfg, 0, ExecutorSpec(shards=2))
    try:
        step(two)
        state = two.state_dict()
        expected = step(two)
    finally:
        two.close()
    for spec in (ExecutorSpec(shards=3), ExecutorSpec()):
        ex = make_executor(cfg, 0, spec)
        try:
            ex.load_state_dict(state)
            assert step(ex) == expected, spec
        finally:
            ex.close()


def test_a_shard_that_dies_ends_the_call_with_one_line(tmp_path):
    ex = ProcessExecutor(ExperimentConfig.from_dict(PPO), 0, shards=2)
    try:
        os.kill(ex.pids[1], signal.SIGKILL)
        with pytest.raises(ShardDied, match=r"members 2-3 ended unexpectedly .*--resume"):
            ex.train_iteration()
    finally:
        ex.close()
    assert all(not p.is_alive() for p in ex._procs) if ex._procs else True


def test_an_error_in_a_shard_is_raised_in_the_driver_as_itself():
    ex = ProcessExecutor(ExperimentConfig.from_dict(PPO), 0, shards=2)
    try:
        with pytest.raises(ValueError, match="alpha of member 0"):
            ex.set_alphas([-1.0, 0.0, 0.0, 0.0])
        ex.set_alphas([0.0, 0.1, 0.0, 0.1])  # the pipes are still in step
        assert ex.train_iteration().train_return.shape == (4,)
    finally:
        ex.close()


@pytest.mark.parametrize("argv,message", [
    (["--shards", "0"], "--shards 0 is not allowed: must be an integer >= 1"),
    (["--shards", "5"], "--shards 5 is not allowed: at most one shard per member (this run has 4 members)"),
    (["--shards", "2", "--backend", "ray"], "--shards needs --backend local"),
])
def test_bad_shards_are_refused_in_one_line_before_any_folder(argv, message, tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["train", "--population", "4", "--iterations", "1", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert code != 0 and message in err and "Traceback" not in err
    assert not out.exists()


def test_a_run_that_names_no_shards_takes_one_per_core(monkeypatch):
    from assistrl.executors import local

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    base = {**DDPG, "population": 8}
    base.pop("num_workers")
    assert local.auto_shards(ExperimentConfig.from_dict(base)) == 4  # 2 members per core
    assert local.auto_shards(ExperimentConfig.from_dict({**base, "population": 7})) == 1
    assert local.auto_shards(ExperimentConfig.from_dict({**base, "num_workers": 0})) == 1  # the user chose
    ppo = {**PPO, "population": 16}
    ppo.pop("num_workers")
    assert local.auto_shards(ExperimentConfig.from_dict(ppo)) == 4  # PPO as DDPG and TD3
    assert local.auto_shards(ExperimentConfig.from_dict({**ppo, "population": 7})) == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert local.auto_shards(ExperimentConfig.from_dict(base)) == 1
    assert local.auto_shards(ExperimentConfig.from_dict(ppo)) == 1  # one core: one process, no warning


@pytest.mark.slow
def test_the_default_plan_shards_ppo_over_the_cores_with_the_numbers_of_one_process(monkeypatch, tmp_path):
    """A PPO run that names no shards on a 2-core machine takes 2 shard processes, and its tables are those
    of ``--shards 1``."""

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    spec = {**PPO}
    spec.pop("num_workers")
    cfg = ExperimentConfig.from_dict(spec)
    ex = make_executor(cfg, 0)
    try:
        assert isinstance(ex, ProcessExecutor) and ex.K == 2
    finally:
        ex.close()
    default = run(cfg, tmp_path / "default", progress=False, tensorboard=False)
    one = run(cfg, tmp_path / "one", progress=False, tensorboard=False, executor=ExecutorSpec(shards=1))
    for table in ("results.csv", "lineage.csv", "episodes.csv"):
        a, b = pd.read_csv(default / table), pd.read_csv(one / table)
        pd.testing.assert_frame_equal(a.drop(columns=["wall_time_s"], errors="ignore"),
                                      b.drop(columns=["wall_time_s"], errors="ignore"))


@pytest.mark.slow
def test_an_interrupt_stops_the_driver_at_once_and_the_shards_with_it():
    """Ctrl-C or SIGTERM while the shards are mid-call: the driver does not wait for their answers."""
    import threading
    import time

    spec = {**DDPG, "population": 2, "steps_per_iteration": 400,
            "ddpg": {**DDPG["ddpg"], "learning_starts": 0, "gradient_steps": 40, "batch_size": 256,
                     "hidden_sizes": [256, 256], "buffer_size": 1000}}
    ex = ProcessExecutor(ExperimentConfig.from_dict(spec), 0, shards=2)
    procs = list(ex._procs)
    # Python's own Ctrl-C handler, and the signal aimed at the main thread (where the driver waits), so
    # that neither another thread of this process nor an earlier test's handler can take it
    old_handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])
    main = threading.main_thread().ident
    assert main is not None
    timer = threading.Timer(1.0, lambda: signal.pthread_kill(main, signal.SIGINT))
    timer.start()
    t = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            ex.train_iteration()  # 16,000 gradient steps per shard: far longer than the 1 s before the signal
        assert time.monotonic() - t < 10
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, old_handler)
        ex.close()
    assert time.monotonic() - t < 20 and not any(p.is_alive() for p in procs)


@pytest.mark.slow
def test_a_guided_td3_her_run_stores_the_same_executed_actions_in_shards_as_in_one_process(tmp_path):
    """TD3 + HER under a jump-start guide with executed replay: two shard processes end with the tables, the
    members' networks and the replay buffers (the stored executed actions among them) of one process."""
    spec = dict(population=4, iterations=3, algo="td3", env="FetchPush-v4", steps_per_iteration=40,
                eval_episodes=1, num_workers=0, schedule="pbt",
                env_kwargs={"mode": "jumpstart", "max_episode_steps": 10},
                td3={"num_envs": 2, "learning_starts": 20, "batch_size": 8, "buffer_size": 200, "her": True,
                     "hidden_sizes": [8]},
                pbt={"high": 1.0, "alpha_scale": "uniform", "init_low": 0.5, "low": 0.0,
                     "resample_probability": 0.25})
    cfg = ExperimentConfig.from_dict(spec)
    one = run(cfg, tmp_path / "one", progress=False, tensorboard=False, executor=ExecutorSpec(shards=1))
    two = run(cfg, tmp_path / "two", progress=False, tensorboard=False, executor=ExecutorSpec(shards=2))
    _same_run(two, one)
    x, y = load_checkpoint(one / "final_repeat0.pt"), load_checkpoint(two / "final_repeat0.pt")
    bx, by = x["population"]["extra"]["buffer"], y["population"]["extra"]["buffer"]
    assert set(bx) == set(by) and "action" in bx and bx["size"] > 0
    for k in bx:
        if isinstance(bx[k], torch.Tensor):
            assert bx[k].equal(by[k]), k
        else:
            assert bx[k] == by[k], k
