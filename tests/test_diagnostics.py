"""Training diagnostics: metrics.csv per member and iteration, TensorBoard event files, PPO's target_kl."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from assistrl.driver.experiment import run
from assistrl.run.folder import metric_columns
from assistrl.spec.config import ExperimentConfig
from assistrl.trainer import PPOConfig, PPOPopulation
from assistrl.trainer.ppo import PPO_METRICS

TINY = dict(population=4, iterations=3, steps_per_iteration=64, eval_episodes=2, num_workers=0,
            env_kwargs={"max_episode_steps": 100}, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 2})


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_metrics_csv_has_a_row_per_member_and_iteration_with_sane_values(tmp_path):
    out = run(ExperimentConfig.from_dict({**TINY, "schedule": "pbt"}), tmp_path / "run", progress=False,
              tensorboard=False)
    rows = _read(out / "metrics.csv")
    assert list(rows[0]) == metric_columns("ppo")
    assert len(rows) == 3 * 4
    assert [(int(r["iteration"]), int(r["member"])) for r in rows] == [(i, m) for i in range(3) for m in range(4)]
    for r in rows:
        assert float(r["approx_kl"]) >= 0
        assert 0 <= float(r["clip_fraction"]) <= 1
        assert float(r["entropy"]) > 0  # LunarLander's 4 actions: at most log 4
        assert float(r["entropy"]) <= np.log(4) + 1e-6
        assert float(r["grad_norm"]) > 0
        assert float(r["value_loss"]) >= 0
        assert float(r["explained_variance"]) <= 1
        assert float(r["epochs"]) == 2.0  # no target_kl: every epoch runs
        assert float(r["learning_rate"]) == pytest.approx(3e-4)
        assert float(r["steps_per_s"]) > 0
    assert not (tmp_path / "run" / "tb").exists()
    # assistrl plot draws them: a diagnostics panel per variant
    from assistrl.analysis import plot_runs

    names = [p.name for p in plot_runs([out], tmp_path / "plots", n_resamples=50)]
    assert "runs_pbt_diagnostics.png" in names


def test_interrupted_and_resumed_run_has_the_same_metrics_except_timing(tmp_path):
    cfg = dict(TINY, population=2, schedule="constant", alpha=[0.0, 0.1], iterations=3, repeats=2)
    run(ExperimentConfig.from_dict(cfg), tmp_path / "full", progress=False, tensorboard=False)
    run(ExperimentConfig.from_dict(cfg), tmp_path / "cut", progress=False, stop_after=4, tensorboard=False)
    run(None, tmp_path / "cut", resume=True, progress=False, tensorboard=False)

    def strip(rows):
        return [{k: v for k, v in r.items() if k != "steps_per_s"} for r in rows]

    a, b = _read(tmp_path / "full" / "metrics.csv"), _read(tmp_path / "cut" / "metrics.csv")
    assert len(a) == 2 * 3 * 2
    assert strip(a) == strip(b)


def test_tensorboard_event_files_hold_each_members_scalars_and_exploits(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    # the paper's shape (16 members, PBT), at a tiny number of steps
    cfg = ExperimentConfig.from_dict({**TINY, "schedule": "pbt", "population": 16, "iterations": 5,
                                      "steps_per_iteration": 32})
    out = run(cfg, tmp_path / "run", progress=False, stop_after=2)
    run(None, out, resume=True, progress=False)  # a resumed run appends to the same runs
    members = sorted(p.name for p in (out / "tb" / "repeat0").iterdir())
    assert members == [f"member{m:02d}" for m in range(16)]
    assert len(_read(out / "metrics.csv")) == 16 * 5
    exploited = {int(r["member"]) for r in _read(out / "lineage.csv")}
    assert exploited  # quantile 0.25: four exploits per iteration
    for m, name in enumerate(members):
        acc = EventAccumulator(str(out / "tb" / "repeat0" / name))
        acc.Reload()
        tags = acc.Tags()["scalars"]
        for tag in ("alpha", "eval/return", "diag/approx_kl", "diag/entropy", "diag/explained_variance"):
            assert tag in tags, (name, tag)
        events = sorted((e.step, e.value) for e in acc.Scalars("eval/return"))  # one event file per process
        assert [step for step, _ in events] == [0, 1, 2, 3, 4]  # every iteration once
        results = [r for r in _read(out / "results.csv") if int(r["member"]) == m]
        np.testing.assert_allclose([v for _, v in events], [float(r["eval_return"]) for r in results], rtol=1e-6)
        if m in exploited:
            assert "exploit/text_summary" in acc.Tags()["tensors"]


def test_target_kl_stops_a_member_without_touching_the_others():
    def make(target_kl):
        cfg = PPOConfig(steps_per_iteration=128, num_envs=2, num_minibatches=4, update_epochs=8, target_kl=target_kl)
        pop = PPOPopulation("LunarLander-v3", 2, cfg, seed=5, env_kwargs={"max_episode_steps": 100})
        pop.set_alphas([0.0, 0.0])
        pop.set_learning_rates([3e-2, 1e-7])  # member 0 moves far every step, member 1 hardly at all
        return pop

    ref, kl = make(None), make(0.01)
    s_ref, s_kl = ref.train_iteration(), kl.train_iteration()
    assert s_ref.metrics["epochs"].tolist() == [8.0, 8.0]
    assert s_kl.metrics["epochs"][0] < 8.0  # stopped early ...
    assert s_kl.metrics["epochs"][1] == 8.0  # ... while the other member went on
    a, b = ref._member_tensors(), kl._member_tensors()
    for k in a:
        if k != "adam.lr":
            assert torch.equal(a[k][1], b[k][1]), k  # member 1: exactly as without target_kl
    assert any(not torch.equal(a[k][0], b[k][0]) for k in a if k.startswith("actor."))
    ref.close()
    kl.close()


@pytest.mark.parametrize("value", [0, -0.1, float("nan"), True, "0.01"])
def test_bad_target_kl_is_refused(value):
    with pytest.raises(ValueError, match="target_kl"):
        PPOConfig(target_kl=value).validate()


def test_ppo_metric_names_are_the_documented_ones():
    assert set(PPO_METRICS) >= {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction",
                                "explained_variance", "grad_norm", "learning_rate", "epochs"}


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_offpolicy_metrics_are_written_per_member(tmp_path, algo):
    from assistrl.trainer.offpolicy import OFFPOLICY_METRICS

    cfg = ExperimentConfig.from_dict(dict(
        env="FetchReach-v4", algo=algo, schedule="constant", alpha=[0.0, 1.0], population=2, iterations=3,
        steps_per_iteration=40, eval_episodes=1, num_workers=0,
        **{algo: {"num_envs": 2, "learning_starts": 50, "batch_size": 16, "hidden_sizes": [16]}}))
    out = run(cfg, tmp_path / "run", progress=False, tensorboard=False)
    rows = _read(out / "metrics.csv")
    assert list(rows[0]) == metric_columns(algo) and set(OFFPOLICY_METRICS) <= set(rows[0])
    first, later = rows[:2], rows[2:]
    for r in first:  # iteration 0 explores uniformly at random and does not learn yet
        assert r["critic_loss"] == "" and r["noise_std"] == ""
        assert float(r["replay_fill"]) > 0
    for r in later:
        assert float(r["critic_loss"]) >= 0
        assert r["actor_loss"] != "" and r["q_mean"] != "" and r["target_q_mean"] != ""
        # Gaussian noise of sigma 0.1 in units of half the action range (FetchReach: [-1, 1])
        assert float(r["noise_std"]) == pytest.approx(0.1, rel=0.3)
    fill = [float(r["replay_fill"]) for r in rows if r["member"] == "0"]
    assert fill == sorted(fill) and fill[-1] > fill[0]


def test_a_replay_buffer_larger_than_memory_warns_with_the_numbers(monkeypatch):
    from assistrl import system
    from assistrl.trainer.offpolicy import OffPolicyConfig, OffPolicyPopulation

    monkeypatch.setattr(system, "available_memory_bytes", lambda: 10 * 2**20)  # 10 MiB
    with pytest.warns(UserWarning, match=r"need .* GiB when full .* ddpg\.buffer_size"):
        pop = OffPolicyPopulation("FetchReach-v4", 2, OffPolicyConfig(buffer_size=1_000_000, hidden_sizes=(8,)))
    pop.close()
