"""Learners under a guide mode (``mode="jumpstart"`` or ``"blend"``, docs/assist.md): PPO hides a jump-start
guide's steps whatever it is given, the off-policy ``noise_std`` counts only the noise that reached the
environment, and config.json records the replay action that ran."""

from __future__ import annotations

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
