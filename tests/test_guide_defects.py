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

