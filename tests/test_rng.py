"""Per-member random streams (trainer/rng.py) and what they buy: a member trains the same whatever
population or shard it sits in."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation, PPOConfig, PPOPopulation
from assistrl.trainer.rng import MemberRNG


def _draws(rng: MemberRNG) -> list[torch.Tensor]:
    return [rng.uniform(3, 2), rng.normal(5), rng.integers(7, 4), rng.permutation(6), rng.uniform64(11)]


def test_a_members_numbers_do_not_depend_on_the_others_or_on_the_chunk():
    whole = _draws(MemberRNG(11, [0, 1, 2, 3], chunk=16))
    for members, chunk in (([2], 8192), ([3, 1], 32), ([0, 1, 2, 3], 48)):
        part = _draws(MemberRNG(11, members, chunk=chunk))
        for a, b in zip(whole, part):
            assert torch.equal(a[members], b)
    with pytest.raises(ValueError, match="multiple of 16"):
        MemberRNG(11, [0], chunk=10)
    other_seed = MemberRNG(12, [0, 1, 2, 3]).normal(5)
    assert not torch.equal(other_seed, whole[1])
    assert not torch.equal(whole[1][0], whole[1][1])  # members differ from each other


def test_state_round_trip_in_the_middle_of_a_chunk():
    a = MemberRNG(5, [4, 9], chunk=16)
    a.uniform(10), a.normal(3)
    state = a.state_dict()
    expected = _draws(a) + _draws(a)
    b = MemberRNG(5, [4, 9], chunk=16)
    b.load_state_dict(state)
    for x, y in zip(expected, _draws(b) + _draws(b)):
        assert torch.equal(x, y)
    with pytest.raises(ValueError, match="members"):
        MemberRNG(5, [4, 8]).load_state_dict(state)


def test_distributions():
    rng = MemberRNG(0, [0, 1])
    u = rng.uniform(100_000)
    assert u.dtype == torch.float32 and 0 <= u.min() and u.max() < 1
    assert abs(u.mean().item() - 0.5) < 0.01
    n = rng.normal(100_000)
    assert abs(n.mean().item()) < 0.02 and abs(n.std().item() - 1) < 0.02
    k = rng.integers(6, 60_000)
    counts = torch.stack([torch.bincount(k[i], minlength=6) for i in range(2)])
    assert k.min() >= 0 and k.max() <= 5 and (counts > 9_000).all()
    bounds = torch.tensor([[1, 2, 3]])  # a bound per entry, broadcast over members
    kb = rng.integers(bounds, 3)
    assert (kb < bounds).all() and (kb[:, 0] == 0).all()
    perm = rng.permutation(50)
    assert all(sorted(perm[i].tolist()) == list(range(50)) for i in range(2))


CASES = {
    "ppo-discrete": (PPOPopulation, lambda: PPOConfig(steps_per_iteration=96, num_envs=2, num_minibatches=3,
                                                      update_epochs=2), "LunarLander-v3", {}),
    "ppo-continuous": (PPOPopulation, lambda: PPOConfig(steps_per_iteration=64, num_envs=2, num_minibatches=2,
                                                        update_epochs=2, normalize_obs=True), "LunarLander-v3",
                       {"continuous": True}),
    "td3": (OffPolicyPopulation, lambda: OffPolicyConfig(algo="td3", steps_per_iteration=48, num_envs=2,
                                                         learning_starts=24, batch_size=16, buffer_size=500),
            "LunarLander-v3", {"continuous": True}),
    "ddpg-her": (OffPolicyPopulation, lambda: OffPolicyConfig(algo="ddpg", her=True, steps_per_iteration=60,
                                                              num_envs=2, learning_starts=30, batch_size=16,
                                                              buffer_size=500, noise="ou"), "FetchReach-v4", {}),
}


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c in ("ddpg-her", "td3") else c
                                  for c in sorted(CASES)])
def test_a_shard_trains_its_members_exactly_as_the_whole_population(case):
    """Members 1 and 2 of a 4-member population, alone in a population of their own (as a Ray actor
    holding a shard would have them), and member 3 alone, take the same actions and end with the same
    weights, bit for bit."""
    cls, make_cfg, env, kwargs = CASES[case]
    alphas = [0.0, 0.05, 0.2, 0.01]

    def run(members):
        pop = cls(env, len(members), make_cfg(), seed=21, members=members, env_kwargs=kwargs, eval_episodes=2,
                  deterministic_eval=case != "ppo-continuous")
        out = []
        try:
            for _ in range(2):
                pop.set_alphas([alphas[m] for m in members])
                st = pop.train_iteration()
                ev = pop.evaluate()
                out.append((st.train_return, st.episodes, ev.returns))
            return out, {k: t.clone() for k, t in pop._member_tensors().items()}
        finally:
            pop.close()

    whole, w_tensors = run([0, 1, 2, 3])
    for shard_members in ([1, 2], [3]):  # a shard of one member too (a Ray actor per member)
        shard, s_tensors = run(shard_members)
        sl = slice(shard_members[0], shard_members[-1] + 1)
        for (a_ret, a_eps, a_ev), (b_ret, b_eps, b_ev) in zip(whole, shard):
            np.testing.assert_array_equal(a_ret[sl], b_ret)
            np.testing.assert_array_equal(a_eps[sl], b_eps)
            np.testing.assert_array_equal(a_ev[sl], b_ev)
        for k in w_tensors:
            assert torch.equal(w_tensors[k][sl], s_tensors[k]), (shard_members, k)


def test_the_thread_count_of_the_process_does_not_change_a_members_numbers():
    """A Ray actor with one CPU builds and trains its members with one torch thread, a local run with as
    many as there are cores: initial weights (QR) and updates must come out the same."""
    threads = torch.get_num_threads()
    out = []
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            pop = PPOPopulation("LunarLander-v3", 2, CASES["ppo-discrete"][1](), seed=4)
            pop.set_alphas([0.0, 0.1])
            pop.train_iteration()
            out.append({k: t.clone() for k, t in pop._member_tensors().items()})
            pop.close()
    finally:
        torch.set_num_threads(threads)
    for k in out[0]:
        assert torch.equal(out[0][k], out[1][k]), k
