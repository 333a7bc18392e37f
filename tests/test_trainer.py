"""The batched population trainer: stacked networks, member independence, PPO's bootstrapping."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assistrl.trainer import EnvSpec, PPOConfig, PPOPopulation
from assistrl.trainer.nets import RunningMeanStd, StackedAdam, StackedMLP, clip_grad_norm_per_member


def test_batched_forward_equals_separate_forward_passes():
    net = StackedMLP(5, (7, 16, 16, 3), "tanh", generator=torch.Generator().manual_seed(0))
    x = torch.randn(5, 11, 7)
    out = net(x)
    for i in range(5):
        h = x[i]
        for layer, (w, b) in enumerate(zip(net.weights, net.biases)):
            h = torch.nn.functional.linear(h, w[i].T, b[i, 0])
            if layer < 2:
                h = torch.tanh(h)
        torch.testing.assert_close(out[i], h, rtol=1e-5, atol=1e-6)


def test_one_members_loss_never_moves_another_members_weights():
    net = StackedMLP(3, (4, 8, 2), generator=torch.Generator().manual_seed(0))
    params = list(net.parameters())
    opt = StackedAdam(params, torch.full((3,), 1e-2))
    before = [p.detach().clone() for p in params]
    loss = net(torch.randn(3, 6, 4))[0].pow(2).sum() * 1e6  # only member 0, with a huge gradient
    loss.backward()
    clip_grad_norm_per_member(params, 0.5)
    opt.step()
    for p, b in zip(params, before):
        assert not torch.equal(p[0], b[0])
        assert torch.equal(p[1:], b[1:])


def test_per_member_grad_clipping_uses_each_members_own_norm():
    p = torch.nn.Parameter(torch.zeros(2, 3))
    p.grad = torch.tensor([[3.0, 4.0, 0.0], [0.3, 0.4, 0.0]])
    norms = clip_grad_norm_per_member([p], max_norm=1.0)
    torch.testing.assert_close(norms, torch.tensor([5.0, 0.5]))
    torch.testing.assert_close(p.grad[0], torch.tensor([0.6, 0.8, 0.0]), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(p.grad[1], torch.tensor([0.3, 0.4, 0.0]))  # under the limit: untouched


def test_running_mean_std_is_per_member():
    rms = RunningMeanStd(2, 1)
    rms.update(torch.tensor([[[1.0], [3.0]], [[10.0], [30.0]]]))
    torch.testing.assert_close(rms.mean[:, 0], torch.tensor([2.0, 20.0], dtype=torch.float64), rtol=1e-3, atol=1e-3)


def test_members_are_independent_in_a_full_ppo_iteration(tiny_ppo):
    """Member 0's training does not depend on member 1's alpha (its data) at all: bit-identical."""
    finals = []
    for other_alpha in (0.0, 0.5):
        pop = PPOPopulation("LunarLander-v3", 2, tiny_ppo, seed=3)
        pop.set_alphas([0.0, other_alpha])
        pop.train_iteration()
        finals.append(pop.get_member_state(0) | {"m1": pop.get_member_state(1)["actor.weights.0"]})
        pop.close()
    for k in finals[0]:
        if k == "m1":
            assert not torch.equal(finals[0][k], finals[1][k])
        else:
            assert torch.equal(finals[0][k], finals[1][k]), k


def test_copy_member_makes_actions_identical(tiny_ppo):
    pop = PPOPopulation("LunarLander-v3", 3, tiny_ppo, seed=0)
    pop.set_alphas([0.0, 0.1, 0.01])
    pop.train_iteration()
    obs = np.random.default_rng(0).normal(size=(1, 20, pop.obs_dim)).astype(np.float32).repeat(3, 0)
    before = pop.actor(torch.as_tensor(obs))
    assert not torch.equal(before[0], before[2])
    pop.copy_member(2, 0)
    for k, v in pop.get_member_state(0).items():
        assert torch.equal(v, pop.get_member_state(2)[k]), k
    a = pop.act(obs, deterministic=True)
    assert np.array_equal(a[0], a[2])
    # and they keep behaving identically: same logits on any input
    x = torch.as_tensor(obs)
    out = pop.actor(x)
    assert torch.equal(out[0], out[2])
    pop.close()


def test_member_state_round_trip_and_errors(tiny_ppo):
    pop = PPOPopulation("LunarLander-v3", 2, tiny_ppo, seed=0)
    state = pop.get_member_state(1)
    assert {"actor.weights.0", "critic.weights.0", "adam.m0", "adam.v0", "adam.lr"} <= set(state)
    with pytest.raises(IndexError, match="member index"):
        pop.get_member_state(2)
    with pytest.raises(ValueError, match="missing"):
        pop.set_member_state(0, {"actor.weights.0": state["actor.weights.0"]})
    pop.close()


def _constant_critic(pop, value):
    with torch.no_grad():
        pop.critic.weights[-1].zero_()
        pop.critic.biases[-1].fill_(value)


@pytest.mark.parametrize("end", ["term", "trunc"])
def test_truncation_is_bootstrapped_and_termination_is_not(end):
    cfg = PPOConfig(steps_per_iteration=6, num_envs=1, num_minibatches=1, update_epochs=1, gamma=0.9, gae_lambda=1.0)
    pop = PPOPopulation(EnvSpec("Countdown-v0", (("end", end), ("length", 3))), 1, cfg, seed=0)
    _constant_critic(pop, 5.0)
    obs = pop.venv.reset([0])
    r = pop.collect_rollout(obs)
    rewards = r.rewards[:, 0, 0].tolist()
    dones = r.dones[:, 0, 0].tolist()
    assert dones == [0, 0, 1, 0, 0, 1]
    end_reward = 1.0 + 0.9 * 5.0 if end == "trunc" else 1.0
    assert rewards == pytest.approx([1, 1, end_reward, 1, 1, end_reward])
    # GAE with lambda=1 and a constant critic: the episode boundary cuts the return
    adv = r.advantages[:, 0, 0]
    assert adv[2].item() == pytest.approx(end_reward - 5.0)
    assert adv[0].item() == pytest.approx(1 + 0.9 * 1 + 0.81 * end_reward - 5.0, rel=1e-5)
    # the last step of the rollout is bootstrapped from the value of the next observation
    assert adv[5].item() == pytest.approx(end_reward - 5.0)
    pop.close()


def test_rollout_tail_is_bootstrapped_from_next_value():
    cfg = PPOConfig(steps_per_iteration=2, num_envs=1, num_minibatches=1, update_epochs=1, gamma=0.9, gae_lambda=1.0)
    pop = PPOPopulation(EnvSpec("Countdown-v0", (("length", 10),)), 1, cfg, seed=0)
    _constant_critic(pop, 5.0)
    r = pop.collect_rollout(pop.venv.reset([0]))
    assert r.advantages[1, 0, 0].item() == pytest.approx(1 + 0.9 * 5.0 - 5.0)
    pop.close()


@torch.no_grad()
def _stepwise_rollout(pop, obs_np):
    """The rollout written step by step into preallocated tensors, each step's random numbers drawn at
    that step: the reference that PPOPopulation.collect_rollout must match bit for bit."""
    c, (P, N, D) = pop.config, (pop.P, pop.N, pop.obs_dim)
    T = c.steps_per_iteration // N
    shape = (T, P, N)
    obs = torch.zeros(*shape, D)
    actions = torch.zeros(shape, dtype=torch.long) if pop.discrete else torch.zeros(*shape, pop.act_dim)
    logp, values, rewards, dones = (torch.zeros(shape) for _ in range(4))
    bufs, venv, joint, episodes = pop.venv.bufs, pop.venv, pop._joint_layers(), []

    def act(t, g, sl):
        raw = torch.from_numpy(obs_np).view(P, N, D)[:, sl]
        if pop.obs_rms is not None:
            pop.obs_rms.update(raw)
        x = pop._norm(raw)
        obs[t, :, sl] = x
        head, value = pop._head_and_value(joint, x)
        a = pop._sample(head)
        logp[t, :, sl], actions[t, :, sl], values[t, :, sl] = pop._logp(head, a), a, value
        env_a = a.reshape(-1) if pop.discrete else pop._env_action(a).reshape(-1, pop.act_dim)
        venv.step_async(g, env_a.numpy())

    def record(t, g, sl):
        episodes.extend(venv.step_wait(g))
        rew = torch.from_numpy(bufs["rew"]).view(P, N)[:, sl].float()
        term, trunc = (torch.from_numpy(bufs[k]).view(P, N)[:, sl] for k in ("term", "trunc"))
        boot = trunc & ~term
        if boot.any():
            final = pop._norm(torch.from_numpy(bufs["final_obs"]).view(P, N, D)[:, sl])
            rew = rew + c.gamma * pop.value(final) * boot
        rewards[t, :, sl], dones[t, :, sl] = rew, (term | trunc).float()

    for g, sl in enumerate(pop._env_groups):
        act(0, g, sl)
    for t in range(T):
        for g, sl in enumerate(pop._env_groups):
            record(t, g, sl)
            if t + 1 < T:
                act(t + 1, g, sl)
    return {"obs": obs, "actions": actions, "logp": logp, "values": values, "rewards": rewards,
            "dones": dones}, episodes


@pytest.mark.parametrize("env_id,num_envs,workers,normalize,limit", [
    ("LunarLander-v3", 4, 0, False, 70), ("LunarLander-v3", 1, 0, True, 70), ("LunarLander-v3", 3, 2, False, 70),
    ("MountainCarContinuous-v0", 4, 0, True, 17), ("MountainCarContinuous-v0", 2, 0, False, 17)])
def test_rollout_stores_what_a_step_by_step_rollout_stores(env_id, num_envs, workers, normalize, limit):
    """collect_rollout draws a rollout's random numbers at its start and stacks its steps at the end: the
    same bits as writing and drawing step by step, truncations (bootstrapped) and terminations included,
    with draws that cross the random streams' chunk boundaries."""
    from assistrl.trainer.base import torch_threads
    from assistrl.trainer.rng import MemberRNG

    cfg = PPOConfig(steps_per_iteration=90 * num_envs, num_envs=num_envs, num_minibatches=2, update_epochs=1,
                    normalize_obs=normalize)
    pops = [PPOPopulation(env_id, 3, cfg, seed=4, num_workers=workers, env_kwargs={"max_episode_steps": limit})
            for _ in range(2)]
    try:
        for pop in pops:
            pop.set_alphas([0.0, 0.2, 0.5])
            pop.rng = MemberRNG(4, pop.members, chunk=48)  # a rollout's draws span several chunks
        obs_a, obs_b = (pop.venv.reset([100 + k for k in range(pop.P * pop.N)]) for pop in pops)
        ends = {"terminated": 0, "truncated": 0}
        for _ in range(2):  # the second rollout starts from mid-episode environments and advanced streams
            with torch_threads(1):  # as train_iteration runs it
                got = pops[0].collect_rollout(obs_a)
                want, want_episodes = _stepwise_rollout(pops[1], obs_b)
            for name, tensor in want.items():
                assert torch.equal(getattr(got, name), tensor), name
            def summary(episodes):
                return [(e.env_index, e.ret, e.length, str(e.success), str(e.stage), str(e.distance)) for e in episodes]
            assert summary(got.episodes) == summary(want_episodes)
            ends["truncated"] += sum(e.length == limit for e in want_episodes)
            ends["terminated"] += sum(e.length < limit for e in want_episodes)
        if env_id.startswith("LunarLander"):  # crashes and landings end episodes before the limit
            assert ends["terminated"] > 0
        assert ends["truncated"] > 0
        rng_a, rng_b = pops[0].rng.state_dict(), pops[1].rng.state_dict()
        for stream in ("uniform", "normal"):
            assert torch.equal(rng_a[stream]["states"], rng_b[stream]["states"])
            assert rng_a[stream]["pos"].tolist() == rng_b[stream]["pos"].tolist()
    finally:
        for pop in pops:
            pop.close()


def _run(seed, workers, cfg, iters=2):
    pop = PPOPopulation("LunarLander-v3", 2, cfg, seed=seed, num_workers=workers, eval_episodes=2)
    pop.set_alphas([0.0, 0.05])
    out = []
    for _ in range(iters):
        s = pop.train_iteration()
        e = pop.evaluate()
        out.append((s.train_return.tolist(), e.returns.tolist()))
    state = pop.state_dict()["tensors"]
    pop.close()
    return out, state


def test_same_seed_gives_identical_results_in_process_and_with_workers(tiny_ppo):
    a, sa = _run(7, 0, tiny_ppo)
    b, sb = _run(7, 0, tiny_ppo)
    c, sc = _run(7, 2, tiny_ppo)
    d, _ = _run(8, 0, tiny_ppo)
    np.testing.assert_equal(a, b)  # NaN (no finished training episode) compares equal here
    np.testing.assert_equal(a, c)
    for k in sa:
        assert torch.equal(sa[k], sb[k]) and torch.equal(sa[k], sc[k])
    assert not np.array_equal(np.array(a[-1][1]), np.array(d[-1][1]))


def test_checkpoint_round_trip_continues_identically(tiny_ppo):
    pop = PPOPopulation("LunarLander-v3", 2, tiny_ppo, seed=1)
    pop.set_alphas([0.01, 0.0])
    pop.train_iteration()
    state = pop.state_dict()
    pop.train_iteration()
    ref = pop.evaluate(episodes=2).returns
    pop.close()
    fresh = PPOPopulation("LunarLander-v3", 2, tiny_ppo, seed=999)
    fresh.load_state_dict(state)
    fresh.train_iteration()
    assert np.array_equal(fresh.evaluate(episodes=2).returns, ref)
    fresh.close()


def test_continuous_actions_and_goal_observations():
    cfg = PPOConfig(steps_per_iteration=100, num_envs=2, num_minibatches=2, update_epochs=1, normalize_obs=True)
    pop = PPOPopulation("FetchReach-v4", 2, cfg, seed=0)
    assert pop.obs_dim == 10 + 3  # observation + desired_goal
    pop.set_alphas([0.0, 10.0])
    stats = pop.train_iteration()
    assert stats.episodes.tolist() == [2, 2]  # 50-step episodes
    assert np.isfinite(stats.train_success).all()
    e = pop.evaluate(episodes=2)
    assert e.success.shape == (2,)
    assert stats.env_steps.tolist() == [100, 100]
    pop.close()


def test_bad_configuration_is_refused_with_the_field_name():
    with pytest.raises(ValueError, match="steps_per_iteration"):
        PPOConfig(steps_per_iteration=10, num_envs=4).validate()
    with pytest.raises(ValueError, match=r"unknown key\(s\) in \[ppo\]: \['learnig_rate'\]"):
        PPOConfig.from_dict({"learnig_rate": 1e-3})
    cfg = PPOConfig()
    cfg.num_envs = 3  # attributes are not validated on assignment: the population checks again
    with pytest.raises(ValueError, match=r"ppo.steps_per_iteration = 4000 is not allowed: must be a positive multiple"):
        PPOPopulation("LunarLander-v3", 2, cfg)
    with pytest.raises(ValueError, match="alpha of member 1"):
        pop = PPOPopulation("LunarLander-v3", 2, PPOConfig(steps_per_iteration=8, num_envs=2, num_minibatches=1))
        try:
            pop.set_alphas([0.0, -1.0])
        finally:
            pop.close()


def test_a_tiny_run_learns_cartpole():
    cfg = PPOConfig(steps_per_iteration=1024, num_envs=4, num_minibatches=4, update_epochs=10, learning_rate=1e-3,
                    ent_coef=0.0)
    pop = PPOPopulation("CartPole-v1", 2, cfg, seed=0, eval_episodes=5)
    pop.set_alphas([0.0, 0.0])
    first = pop.evaluate().mean_return
    for _ in range(8):
        pop.train_iteration()
    last = pop.evaluate().mean_return
    pop.close()
    # learns: the untrained policies score up to about 100 (seed-dependent), trained ones near 500
    assert last.min() > max(150, first.max() + 50)


@pytest.mark.parametrize("workers", [0, 2])
def test_episodes_run_on_across_iterations_and_a_checkpoint_resumes_them_exactly(workers):
    # 16 steps per environment per iteration, episodes of up to 60 steps: most episodes span iterations
    cfg = PPOConfig(steps_per_iteration=32, num_envs=2, num_minibatches=2, update_epochs=1)
    spec = EnvSpec("LunarLander-v3", (("max_episode_steps", 60),))

    def make(seed):
        pop = PPOPopulation(spec, 2, cfg, seed=seed, num_workers=workers)
        pop.set_alphas([0.05, 0.0])
        return pop

    ref = make(3)
    stats = [ref.train_iteration() for _ in range(6)]
    # an episode longer than one iteration's 16 steps per environment was not cut at the boundary
    assert np.nanmax([s.episode_length for s in stats]) > 16
    ref_weights = {k: v.clone() for k, v in ref._member_tensors().items()}
    ref.close()

    cut = make(3)
    for _ in range(3):
        cut.train_iteration()
    state = cut.state_dict()
    cut.close()
    resumed = make(999)
    resumed.load_state_dict(state)
    again = [resumed.train_iteration() for _ in range(3)]
    for a, b in zip(again, stats[3:]):
        np.testing.assert_equal(a.train_return, b.train_return)
        np.testing.assert_equal(a.episode_length, b.episode_length)
    for k, v in resumed._member_tensors().items():
        assert torch.equal(v, ref_weights[k]), k
    resumed.close()


def test_a_checkpoint_whose_environments_do_not_replay_is_refused(tiny_ppo):
    pop = PPOPopulation(EnvSpec("LunarLander-v3", (("max_episode_steps", 60),)), 1, tiny_ppo, seed=0)
    pop.train_iteration()
    state = pop.state_dict()
    state["envs"]["obs"][0, 0] += 1.0  # as if the simulator had not been deterministic
    with pytest.raises(RuntimeError, match="did not replay"):
        pop.load_state_dict(state)
    pop.close()


@pytest.mark.parametrize("env_id,kwargs", [("LunarLander-v3", {}), ("LunarLander-v3", {"continuous": True}),
                                           ("FetchReach-v4", {})])
def test_box2d_and_mujoco_environments_replay_deterministically(env_id, kwargs):
    from assistrl.trainer.population_env import PopulationVecEnv

    spec = EnvSpec(env_id, tuple(sorted(kwargs.items())))
    rng = np.random.default_rng(0)
    a = PopulationVecEnv(spec, 3, record=True)
    a.reset([11, 12, 13])
    a.set_alphas([0.0, 0.3, 1.0])

    def actions():
        if a.discrete:
            return rng.integers(0, a.action_space.n, 3)
        return rng.uniform(-1, 1, (3, a.act_dim))

    for t in range(37):
        a.step(actions())
        if t == 20:
            a.set_alphas([0.5, 0.0, 0.1])  # alpha changes mid-episode are part of the recipe
    b = PopulationVecEnv(spec, 3, record=True)
    b.set_alphas([0.5, 0.0, 0.1])
    np.testing.assert_array_equal(b.set_state(a.get_state()), a.bufs["obs"])
    for _ in range(20):  # and both go on identically
        acts = actions()
        ea, eb = a.step(acts), b.step(acts)
        np.testing.assert_array_equal(a.bufs["obs"], b.bufs["obs"])
        np.testing.assert_array_equal(a.bufs["rew"], b.bufs["rew"])
        assert [(e.env_index, e.ret, e.length) for e in ea] == [(e.env_index, e.ret, e.length) for e in eb]
    a.close()
    b.close()


@pytest.mark.parametrize("env_id,kwargs", [("LunarLander-v3", {}), ("FetchReach-v4", {})])
def test_environments_saved_right_after_a_reset_restore(env_id, kwargs):
    # FetchReach's 50-step episodes end exactly at an iteration boundary: every env has 0 steps
    from assistrl.trainer.population_env import PopulationVecEnv

    spec = EnvSpec(env_id, tuple(sorted(kwargs.items())))
    a = PopulationVecEnv(spec, 2, record=True)
    a.reset([1, 2])
    state = a.get_state()
    assert all(len(s["actions"]) == 0 for s in state)
    b = PopulationVecEnv(spec, 2, record=True)
    np.testing.assert_array_equal(b.set_state(state), a.bufs["obs"])
    a.close()
    b.close()
