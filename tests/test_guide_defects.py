"""Learners under a guide mode (``mode="jumpstart"`` or ``"blend"``, docs/assist.md): PPO hides a jump-start
guide's steps whatever it is given, the off-policy ``noise_std`` counts only the noise that reached the
environment, and config.json records the replay action that ran."""

from __future__ import annotations

import numpy as np
import pytest

from assistrl.trainer.vec_env import EnvSpec

JUMPSTART = (("max_episode_steps", 20), ("mode", "jumpstart"))


def _guided_steps(pop) -> list[bool]:
    """Record ``info["guided"]`` of every step of ``pop``'s in-process training environments."""
    seen: list[bool] = []
    for e in pop.venv._shards[0].envs:
        inner = e.step

        def step(action, _inner=inner):
            out = _inner(action)
            seen.append(out[4]["guided"])
            return out

        e.step = step
    return seen


def test_ppo_given_an_env_spec_runs_the_guides_steps_hidden():
    """An EnvSpec that leaves ``hide_guide`` at False trains PPO as the environment id does: every step PPO
    records is its own."""
    from assistrl.trainer import PPOConfig, PPOPopulation

    cfg = PPOConfig(num_envs=2, steps_per_iteration=80, num_minibatches=2, update_epochs=1, hidden_sizes=(8,))
    pop = PPOPopulation(EnvSpec("FetchPush-v4", JUMPSTART), 2, cfg, seed=0, eval_episodes=1)
    try:
        assert pop.spec.hide_guide and all(e.hide_guide for e in pop.venv._shards[0].envs)
        pop.set_alphas([0.5, 0.5])
        seen = _guided_steps(pop)
        pop.train_iteration()
    finally:
        pop.close()
    assert seen and not any(seen)


def test_an_on_policy_population_that_does_not_see_guide_steps_hides_them_from_an_env_spec():
    from assistrl.trainer import OnPolicyPopulation

    class Hiding(OnPolicyPopulation):
        sees_guide_steps = False

    spec = EnvSpec("FetchPush-v4", JUMPSTART)
    hiding, seeing = Hiding(spec, 1, 1), OnPolicyPopulation(spec, 1, 1)
    try:
        assert hiding.spec.hide_guide and hiding.spec == EnvSpec("FetchPush-v4", JUMPSTART, hide_guide=True)
        assert not seeing.spec.hide_guide  # a learner that sees them keeps the spec it was given
    finally:
        hiding.close()
        seeing.close()


def _offpolicy(mode: str, replay_action=None, num_workers: int = 0):
    """TD3 on FetchPush (actions in [-1, 1]) under ``mode``, 10-step episodes, exploring from its first step
    and never learning (``gradient_steps = 0``): every standard normal it draws is exploration noise."""
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation

    cfg = OffPolicyConfig(algo="td3", num_envs=2, steps_per_iteration=40, learning_starts=0, gradient_steps=0,
                          batch_size=8, hidden_sizes=(8,), replay_action=replay_action)
    return OffPolicyPopulation("FetchPush-v4", 2, cfg, seed=3, num_workers=num_workers, eval_episodes=1,
                               env_kwargs={"mode": mode, "max_episode_steps": 10})


def _draws(pop) -> list[np.ndarray]:
    """Record every standard normal ``pop`` draws, ``(P, N, act_dim)`` per vector step."""
    drawn: list[np.ndarray] = []
    inner = pop.rng.normal

    def normal(*shape):
        z = inner(*shape)
        drawn.append(z.numpy().copy())
        return z

    pop.rng.normal = normal
    return drawn


@pytest.mark.parametrize("replay_action", [None, "policy"])
def test_noise_std_under_a_jump_start_counts_only_the_learners_steps(replay_action):
    """The noise drawn on a step the guide took never reaches the environment: ``noise_std`` is over the
    learner's steps only, NaN for a member whose guide takes every step (alpha 1)."""
    pop = _offpolicy("jumpstart", replay_action)
    try:
        pop.set_alphas([1.0, 0.5])
        seen = _guided_steps(pop)
        drawn = _draws(pop)
        pop.train_iteration()
        got = pop.metrics["noise_std"]
    finally:
        pop.close()
    z = np.stack(drawn)  # (T, P, N, A)
    guided = np.asarray(seen).reshape(z.shape[:3])  # the environments step in member-major order
    sq = (0.1 * z.astype(np.float64)) ** 2
    own = ~guided
    assert guided[:, 0].all() and own[:, 1].any() and guided[:, 1].any()
    with np.errstate(invalid="ignore"):  # member 0 took no step of its own
        want = np.sqrt((sq.mean(-1) * own).sum((0, 2)) / own.sum((0, 2)))
    assert np.isnan(got[0]) and np.isnan(want[0])
    assert got[1] == pytest.approx(want[1], rel=1e-6)
    assert got[1] != pytest.approx(np.sqrt(sq[:, 1].mean()), rel=1e-3)  # not the noise of every step


def test_noise_std_under_a_jump_start_is_the_same_with_environment_workers():
    out = []
    for workers in (0, 2):
        pop = _offpolicy("jumpstart", num_workers=workers)
        try:
            pop.set_alphas([1.0, 0.5])
            pop.train_iteration()
            out.append(pop.metrics["noise_std"])
        finally:
            pop.close()
    np.testing.assert_array_equal(out[0], out[1])


@pytest.mark.parametrize("mode", ["blend", "additive"])
def test_noise_std_under_a_blend_is_scaled_by_the_learners_share(mode):
    """Under ``mode="blend"`` the environment receives ``(1 - alpha) a + alpha g``: the noise that reaches it
    is ``1 - alpha`` of the noise drawn. Without a guide it is the noise drawn."""
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation

    cfg = OffPolicyConfig(algo="td3", num_envs=2, steps_per_iteration=40, learning_starts=0, gradient_steps=0,
                          batch_size=8, hidden_sizes=(8,))
    kwargs = {"mode": "blend", "max_episode_steps": 10} if mode == "blend" else {"max_episode_steps": 10}
    pop = OffPolicyPopulation("FetchReach-v4", 2, cfg, seed=3, eval_episodes=1, env_kwargs=kwargs)
    alphas = np.array([0.25, 1.0])
    try:
        pop.set_alphas(list(alphas))
        drawn = _draws(pop)
        pop.train_iteration()
        got = pop.metrics["noise_std"]
    finally:
        pop.close()
    drawn_std = np.sqrt(((0.1 * np.stack(drawn).astype(np.float64)) ** 2).mean((0, 2, 3)))
    share = 1.0 - alphas if mode == "blend" else np.ones(2)
    np.testing.assert_allclose(got, share * drawn_std, rtol=1e-6)


GUIDE_RUNS = [("her-push-guide", "pbt"), ("her-pick-guide", "pbt")]


@pytest.mark.parametrize("figure,variant", GUIDE_RUNS)
def test_config_json_records_the_replay_action_that_ran(figure, variant):
    """config.json records the resolved ``replay_action`` ("executed" under a guide mode), and a committed
    config.json that recorded None reads as that same value: the preset still finds its committed run."""
    from pathlib import Path

    from assistrl.reproduce import _spec_key, preset_configs
    from assistrl.run.json_files import read_run_config
    from assistrl.spec.config import ExperimentConfig

    path = Path(__file__).parents[1] / "docs" / "results" / figure / variant / "config.json"
    recorded = read_run_config(path)
    assert recorded["env_kwargs"]["mode"] == "jumpstart" and recorded["td3"]["replay_action"] is None
    old = ExperimentConfig.from_dict(recorded, recorded=True)
    preset = {c.name: c for c in preset_configs(figure, "paper")}[variant]
    assert preset.to_dict()["td3"]["replay_action"] == "executed"
    assert old.to_dict()["td3"]["replay_action"] == "executed" and old.algo_config().replay_action == "executed"
    assert _spec_key(old) == _spec_key(preset)
    # and a config.json written now reads back as the same spec
    again = ExperimentConfig.from_dict(preset.to_dict(), recorded=True)
    assert _spec_key(again) == _spec_key(preset) == _spec_key(old)


@pytest.mark.parametrize("env_kwargs,want", [({"mode": "blend"}, "executed"), ({}, "policy")])
def test_the_replay_action_left_to_the_environment_is_resolved(env_kwargs, want):
    from assistrl.spec.config import ExperimentConfig

    cfg = ExperimentConfig.from_dict({"env": "FetchPush-v4", "algo": "ddpg", "schedule": "none",
                                      "env_kwargs": env_kwargs})
    assert cfg.algo_config().replay_action == want and cfg.to_dict()["ddpg"]["replay_action"] == want
    given = ExperimentConfig.from_dict({"env": "FetchPush-v4", "algo": "ddpg", "schedule": "none",
                                        "env_kwargs": env_kwargs, "ddpg": {"replay_action": "policy"}})
    assert given.to_dict()["ddpg"]["replay_action"] == "policy"  # a value given is kept


def test_a_run_whose_files_recorded_replay_action_none_resumes(tmp_path):
    """A run made when config.json and its checkpoint recorded ``replay_action = None`` resumes (its spec is
    the one it trained with), and trains on as the run left alone."""
    import json

    from assistrl.driver.experiment import run
    from assistrl.run.checkpoint import load_checkpoint, save_checkpoint
    from assistrl.run.folder import CHECKPOINT_FILE, CONFIG_FILE
    from assistrl.spec.config import ExperimentConfig

    spec = {"env": "FetchPush-v4", "algo": "td3", "population": 2, "iterations": 3, "steps_per_iteration": 16,
            "eval_episodes": 1, "num_workers": 0, "schedule": "constant", "alpha": [0.5],
            "env_kwargs": {"mode": "jumpstart", "max_episode_steps": 8},
            "td3": {"num_envs": 2, "learning_starts": 8, "batch_size": 8, "hidden_sizes": [8]}}
    cfg = ExperimentConfig.from_dict(spec)
    whole = run(cfg, tmp_path / "whole", progress=False, tensorboard=False)
    cut = tmp_path / "cut"
    run(cfg, cut, progress=False, tensorboard=False, stop_after=1)
    config = json.loads((cut / CONFIG_FILE).read_text())
    assert config["td3"]["replay_action"] == "executed"
    config["td3"]["replay_action"] = None  # as a run of the version that recorded None wrote it
    (cut / CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")
    state = load_checkpoint(cut / CHECKPOINT_FILE)
    state["config"]["td3"]["replay_action"] = None
    save_checkpoint(cut / CHECKPOINT_FILE, state)
    run(None, cut, resume=True, progress=False, tensorboard=False)
    drop = "wall_time_s"
    for name in ("results.csv", "episodes.csv"):
        a, b = ((p / name).read_text().splitlines() for p in (whole, cut))
        if name == "results.csv":
            k = a[0].split(",").index(drop)
            a, b = ([",".join(c for i, c in enumerate(r.split(",")) if i != k) for r in t] for t in (a, b))
        assert a == b, name
