"""DDPG/TD3 on the population trainer: targets, replay per member, HER, exploit, determinism."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation
from assistrl.trainer.buffers import ReplayBuffer
from assistrl.trainer.rng import MemberRNG

SMALL = dict(steps_per_iteration=40, num_envs=2, learning_starts=20, batch_size=16, hidden_sizes=(32, 32))
LANDER = {"continuous": True, "max_episode_steps": 60}


def _pop(algo="ddpg", P=2, seed=0, **kw):
    cfg = OffPolicyConfig(algo=algo, **{**SMALL, **kw})
    return OffPolicyPopulation("LunarLander-v3", P, cfg, seed=seed, env_kwargs=LANDER, eval_episodes=1)


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_target_networks_move_by_exactly_tau(algo):
    pop = _pop(algo, tau=0.1, **({"policy_delay": 1} if algo == "td3" else {}))
    pop.set_alphas([0.0, 0.0])
    pop.train_iteration()  # fills the buffer past learning_starts
    old_targets = [p.detach().clone() for p in pop.actor_target.parameters()]
    pop._train_step()
    for t_old, t_new, p in zip(old_targets, pop.actor_target.parameters(), pop.actor.parameters()):
        torch.testing.assert_close(t_new, 0.9 * t_old + 0.1 * p, rtol=1e-5, atol=1e-7)
    pop.close()


def test_td3_delays_the_actor_and_targets():
    pop = _pop("td3", policy_delay=2)
    pop.set_alphas([0.0, 0.0])
    pop.train_iteration()
    pop.updates = 0
    before = [p.detach().clone() for p in pop.actor.parameters()]
    pop._train_step()  # update 1: critic only
    assert all(torch.equal(a, b) for a, b in zip(before, pop.actor.parameters()))
    pop._train_step()  # update 2: actor and targets too
    assert not all(torch.equal(a, b) for a, b in zip(before, pop.actor.parameters()))
    pop.close()


def test_a_member_samples_only_from_its_own_replay_slice():
    buf = ReplayBuffer(3, 2, 100, obs_dim=2, act_dim=1)
    for _ in range(30):
        member_id = torch.arange(3, dtype=torch.float32).view(3, 1).expand(3, 2)
        buf.add(torch.zeros(3, 2, 2), torch.zeros(3, 2, 2), torch.zeros(3, 2, 1), member_id, torch.zeros(3, 2),
                torch.zeros(3, 2, dtype=torch.bool))
    env, pos = buf.sample(500, MemberRNG(0, range(3)))
    rewards = buf.gather("reward", env, pos)
    for m in range(3):
        assert torch.all(rewards[m] == m)
    assert pos.max() < 30  # only the filled part


def test_her_relabelled_rewards_match_compute_reward_and_future_goals():
    cfg = OffPolicyConfig(algo="ddpg", steps_per_iteration=100, num_envs=2, learning_starts=1000, her=True,
                          hidden_sizes=(16,))
    pop = OffPolicyPopulation("FetchReach-v4", 2, cfg, seed=0, eval_episodes=1)
    pop.set_alphas([0.0, 5.0])
    pop.train_iteration()  # 2 episodes of 50 steps per environment stream, random actions
    buf = pop.buffer
    g = MemberRNG(1, range(2))
    env, pos = buf.sample(400, g)
    batch = buf.her_batch(env, pos, torch.ones_like(env, dtype=torch.bool), g, pop._compute_reward)
    goal = batch["obs"][..., -3:]
    assert torch.equal(goal, batch["next_obs"][..., -3:])
    next_ag = buf.gather("next_ag", env, pos)
    expected = pop._compute_reward(next_ag.numpy(), goal.numpy(), None)
    np.testing.assert_array_equal(batch["reward"].numpy(), expected.astype(np.float32))
    # the relabelled goal is an achieved goal of this step or a later one in the same episode
    t, length = (buf.gather(k, env, pos) for k in ("ep_t", "ep_len"))
    assert torch.all(length == 50) and torch.equal(buf.future_steps(env, pos), 49 - t)
    found = 0
    for m in range(2):
        for b in range(50):
            p, tt = int(pos[m, b]), int(t[m, b])
            future = buf.fields["next_ag"][m, int(env[m, b]), p: p + 50 - tt]
            found += bool((future == goal[m, b]).all(-1).any())
    assert found == 100
    # some relabelled transitions succeed (reward 0) though random actions almost never reach the real goal
    assert (batch["reward"] == 0).float().mean() > 0.1
    pop.close()


@pytest.mark.parametrize("copies", [True, False])
def test_exploit_copies_the_replay_buffer_only_when_asked(copies):
    pop = _pop(exploit_copies_buffer=copies)
    pop.set_alphas([0.0, 0.3])
    pop.train_iteration()
    own = pop.buffer.fields["obs"][1, :, : pop.buffer.size].clone()
    parent = pop.buffer.fields["obs"][0, :, : pop.buffer.size].clone()
    assert not torch.equal(own, parent)
    pop.copy_member(0, 1)
    after = pop.buffer.fields["obs"][1, :, : pop.buffer.size]
    assert torch.equal(after, parent if copies else own)
    for name in ("actor.weights.0", "critic0.weights.0", "actor_target.weights.0", "critic_adam.m0"):
        assert torch.equal(pop.get_member_state(1)[name], pop.get_member_state(0)[name])
    pop.close()


def test_same_seed_same_results_and_checkpoint_round_trip():
    def go(seed):
        pop = _pop("td3", seed=seed)
        pop.set_alphas([0.0, 0.1])
        pop.train_iteration()
        state = pop.state_dict()
        pop.train_iteration()
        out = pop.evaluate().returns
        pop.close()
        return out, state

    a, state = go(3)
    b, _ = go(3)
    np.testing.assert_array_equal(a, b)
    fresh = _pop("td3", seed=99)
    fresh.load_state_dict(state)
    fresh.train_iteration()
    np.testing.assert_array_equal(fresh.evaluate().returns, a)
    fresh.close()


def test_bad_off_policy_setups_are_refused():
    with pytest.raises(ValueError, match="continuous actions"):
        OffPolicyPopulation("LunarLander-v3", 1, OffPolicyConfig(**SMALL))
    with pytest.raises(ValueError, match="her=True needs a goal-based"):
        OffPolicyPopulation("LunarLander-v3", 1, OffPolicyConfig(**SMALL, her=True), env_kwargs=LANDER)
    with pytest.raises(ValueError, match="ddpg.tau"):
        OffPolicyConfig(tau=0.0).validate()
