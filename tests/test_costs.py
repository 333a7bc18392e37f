"""A run's estimated cost: the cut it is timed on, the arithmetic that scales it, and `reproduce`'s line."""

from __future__ import annotations

import pytest

from assistrl.driver.costs import CostEstimate, cut_spec, estimate
from assistrl.reproduce import preset_configs, reproduce
from assistrl.spec.config import ExperimentConfig

PPO = {"population": 2, "iterations": 7, "repeats": 2, "steps_per_iteration": 640, "eval_episodes": 3,
       "num_workers": 0, "env_kwargs": {"max_episode_steps": 40},
       "ppo": {"num_envs": 4, "num_minibatches": 4, "update_epochs": 1}}
TD3 = {"population": 2, "iterations": 5, "algo": "td3", "env": "FetchReach-v4", "steps_per_iteration": 200,
       "eval_episodes": 2, "num_workers": 0, "schedule": "none",
       "td3": {"num_envs": 2, "learning_starts": 100, "batch_size": 16, "buffer_size": 1000, "hidden_sizes": [16]}}


def test_the_cut_is_a_valid_short_copy_of_the_spec():
    cut = cut_spec(ExperimentConfig.from_dict(PPO), fraction=0.05)
    # 5% of 640 is 32 steps: a multiple of num_envs that PPO's 4 minibatches divide
    assert (cut.steps_per_iteration, cut.iterations, cut.repeats, cut.eval_episodes) == (32, 7, 1, 1)
    assert cut.population == 2 and cut.algo_config().num_minibatches == 4
    off = cut_spec(ExperimentConfig.from_dict(TD3), fraction=0.05)
    assert off.steps_per_iteration == 10
    assert off.algo_config().learning_starts == 0  # the cut learns from its first step, as the run after its start
    assert off.algo_config().batch_size == 16 and off.schedule == "none"


def test_a_schedule_that_names_iterations_of_the_run_is_cut_with_them():
    """A step schedule switched off at iteration 30 of 60 (fig3) and a decay over 48 (her-push-handover's
    fixed-decay arm) keep the run's iterations in their cut, which names them; PBT's evidence rule, which
    tests halves of the evaluation episodes, keeps four."""
    for preset in ("fig3", "her-push-handover", "her-push-evidence2"):
        for cfg in preset_configs(preset, "paper"):
            cut = cut_spec(cfg, fraction=0.05)
            assert cut.iterations == cfg.iterations and cut.schedule == cfg.schedule
            assert cut.steps_per_iteration < cfg.steps_per_iteration
            evidence = cfg.schedule == "pbt" and cfg.pbt.selection == "evidence"
            assert cut.eval_episodes == (4 if evidence else 1)


def test_a_cut_too_small_for_ppos_minibatches_grows_until_each_has_two_samples():
    spec = {**PPO, "ppo": {"num_envs": 4, "num_minibatches": 16, "update_epochs": 1}}
    # 1% of 640 is 6 steps; 16 minibatches of two samples each need 32
    assert cut_spec(ExperimentConfig.from_dict(spec), fraction=0.01).steps_per_iteration == 32


@pytest.mark.parametrize("spec", [PPO, TD3], ids=["ppo", "td3"])
def test_the_estimate_scales_the_timed_cut_to_every_iteration(spec, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = ExperimentConfig.from_dict(spec)
    est = estimate(cfg, fraction=0.05)
    assert list(tmp_path.iterdir()) == []  # the timed cut writes no file
    assert est.train_per_iteration > 0 and est.eval_per_iteration > 0
    assert est.iterations == cfg.iterations * cfg.repeats
    assert est.seconds == pytest.approx(est.iterations * (est.train_per_iteration + est.eval_per_iteration))
    left = estimate(cfg, iterations_left=3, fraction=0.05)
    assert left.iterations == 3
    assert left.seconds == pytest.approx(3 * (left.train_per_iteration + left.eval_per_iteration))


def test_the_line_gives_hours_and_what_they_are_made_of():
    e = CostEstimate(seconds=7200.0, train_per_iteration=100.0, eval_per_iteration=20.0, iterations=60, cut_steps=50)
    assert e.hours == 2.0
    assert e.line() == ("about 2.00 h on this machine (60 iterations x 120.0 s: training 100.0 s, evaluation 20.0 s; "
                        "timed on a cut of 50 steps per member)")


def test_reproduce_prints_each_trained_variants_estimate_before_it_trains(tmp_path, capsys):
    tiny = {"iterations": 2, "steps_per_iteration": 64, "eval_episodes": 1, "num_workers": 0, "repeats": 1,
            "ppo": {"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}}
    names = [c.name for c in preset_configs("fig1", "quick", tiny)]
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=tiny, plots=False, tensorboard=False,
              estimate=True)
    err = capsys.readouterr().err
    for name in names:
        assert f"{tmp_path / 'fig1' / name}: about " in err
    assert err.count("h on this machine") == len(names)
    # a finished figure trains nothing more, and estimates nothing
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=tiny, plots=False, tensorboard=False,
              estimate=True)
    assert "h on this machine" not in capsys.readouterr().err
