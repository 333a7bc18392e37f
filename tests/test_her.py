"""Hindsight relabelling ("future" strategy): which goals the replay buffer may draw for a transition.

The convention (``buffers.py``): a transition at step ``t`` gets the next achieved goal of a step
``t'`` drawn uniformly from ``t <= t' <= end``, ``end`` being the last *stored* step of its episode (the
newest write for a running episode, the last step before the cut for a cut one). A transition's own
goal (``t' = t``, a success) is thus one of ``end - t + 1`` equally likely choices, and the only one just
for the last stored step; before the fix it was forced on every step of running and cut episodes.

Most tests drive the buffer with synthetic streams whose values encode the truth: for a step ``s`` of
the episode with id ``u``, ``obs = [u, s, .]``, ``next_obs = [u, s + 1, .]`` and the next achieved goal is
``[u, s]``, so a relabelled goal names the episode and the step it was taken from.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation
from assistrl.trainer.buffers import ReplayBuffer
from assistrl.trainer.rng import MemberRNG


class Streams:
    """``P x N`` synthetic environment streams writing into ``buf``, with the ground truth kept aside.

    :param lengths: per ``(member, stream)``, a function ``rng -> episode length``
    """

    def __init__(self, buf: ReplayBuffer, lengths, seed: int = 0):
        self.buf = buf
        self.lengths = lengths
        self.rng = np.random.default_rng(seed)
        P, N, C = buf.P, buf.N, buf.C
        self.uid = np.zeros((P, N), dtype=np.int64)
        self.step_no = np.zeros((P, N), dtype=np.int64)
        self.length = np.zeros((P, N), dtype=np.int64)
        self.next_uid = 1
        self.writes = 0
        self.cut_uids: set[int] = set()
        self.true_uid = np.full((P, N, C), -1, dtype=np.int64)  # episode of each stored position
        self.true_step = np.zeros((P, N, C), dtype=np.int64)
        for m in range(P):
            for j in range(N):
                self._new_episode(m, j)

    def _new_episode(self, m: int, j: int) -> None:
        self.uid[m, j], self.step_no[m, j] = self.next_uid, 0
        self.length[m, j] = self.lengths[m, j](self.rng)
        self.next_uid += 1

    def reset(self, streams=None) -> None:
        """Reset environments without an episode end (an iteration boundary): their episodes are cut."""
        for m, j in streams if streams is not None else np.ndindex(self.uid.shape):
            if self.step_no[m, j] > 0:
                self.cut_uids.add(int(self.uid[m, j]))
            self._new_episode(m, j)

    def step(self) -> None:
        """One vector step of every stream; an episode that reaches its length ends (``done``)."""
        u = torch.as_tensor(self.uid, dtype=torch.float32)
        s = torch.as_tensor(self.step_no, dtype=torch.float32)
        dg = torch.stack([u + 0.5, torch.full_like(u, -1.0)], -1)
        obs = torch.cat([torch.stack([u, s], -1), dg], -1)
        next_obs = torch.cat([torch.stack([u, s + 1], -1), dg], -1)
        done = torch.as_tensor(self.step_no + 1 == self.length)
        p = self.buf.ptr
        self.true_uid[:, :, p], self.true_step[:, :, p] = self.uid, self.step_no
        P, N = self.uid.shape
        self.buf.add(obs, next_obs, torch.zeros(P, N, 1), torch.zeros(P, N), torch.zeros(P, N), done,
                     torch.stack([u, s], -1))
        self.writes += 1
        self.step_no += 1
        for m, j in zip(*np.nonzero(done.numpy())):
            self._new_episode(m, j)

    def true_future(self) -> np.ndarray:
        """Per stored position, how many stored steps of its episode come after it (-1: not stored)."""
        out = np.full(self.true_uid.shape, -1, dtype=np.int64)
        size = self.buf.size
        for m, j in np.ndindex(self.uid.shape):
            uids, steps = self.true_uid[m, j, :size], self.true_step[m, j, :size]
            last = {}
            for u, s in zip(uids.tolist(), steps.tolist()):
                last[u] = max(last.get(u, -1), s)
            out[m, j, :size] = [last[u] - s for u, s in zip(uids.tolist(), steps.tolist())]
        return out


def _every_position(buf: ReplayBuffer, repeats: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(env, pos) ``(P, repeats * N * size)`` that index every stored transition ``repeats`` times."""
    env = torch.arange(buf.N).repeat_interleave(buf.size).repeat(repeats)
    pos = torch.arange(buf.size).repeat(buf.N * repeats)
    return env.expand(buf.P, -1).clone(), pos.expand(buf.P, -1).clone()


def _same_goal_reward(achieved: np.ndarray, goal: np.ndarray, info) -> np.ndarray:
    return np.where((achieved == goal).all(-1), 0.0, -1.0)


def _mixed_buffer() -> Streams:
    """A wrapped buffer (C = 16, 160 writes) whose streams hold running, cut and partly overwritten episodes.

    Every stream but ``(1, 2)`` is reset at each iteration boundary (every 25 steps), which cuts its
    running episode; ``(1, 2)`` runs one episode throughout, longer than its stream.
    """
    buf = ReplayBuffer(2, 3, 48, obs_dim=4, act_dim=1, goal_dim=2)
    spans = [(3, 10), (8, 30), (40, 40), (1, 4), (5, 20), (10**6, 10**6)]
    lengths = np.empty((2, 3), dtype=object)
    for k, (lo, hi) in enumerate(spans):
        lengths[k // 3, k % 3] = lambda rng, lo=lo, hi=hi: int(rng.integers(lo, hi + 1))
    streams = Streams(buf, lengths, seed=3)
    for it in range(7):
        if it:
            streams.reset([(m, j) for m in range(2) for j in range(3) if (m, j) != (1, 2)])
        for _ in range(25 if it < 6 else 10):
            streams.step()
    return streams


def test_mixed_buffer_holds_the_cases_under_test():
    s = _mixed_buffer()
    buf = s.buf
    assert s.writes > buf.C and buf.size == buf.C  # wrapped
    assert int((buf.run_len > 0).sum()) >= 4 and int(buf.run_len[1, 2]) == s.writes  # running, one longer than C
    truth = s.true_future()
    stored_cut = np.isin(s.true_uid, list(s.cut_uids)) & (truth > 0)
    assert stored_cut.sum() >= 10  # cut episodes with steps before their last stored one
    first_steps_lost = [(m, j, u) for m, j in np.ndindex(2, 3) for u in set(s.true_uid[m, j].tolist())
                        if s.true_step[m, j][s.true_uid[m, j] == u].min() > 0]
    assert len(first_steps_lost) >= 4  # episodes whose oldest steps the ring overwrote


def test_bookkeeping_counts_the_stored_future_of_every_transition():
    s = _mixed_buffer()
    env, pos = _every_position(s.buf, 1)
    m = torch.arange(s.buf.P).unsqueeze(1)
    np.testing.assert_array_equal(s.buf.future_steps(env, pos).numpy(), s.true_future()[m, env, pos])


def test_future_goals_come_from_the_stored_rest_of_the_same_episode_uniformly():
    s = _mixed_buffer()
    buf = s.buf
    repeats = 300
    env, pos = _every_position(buf, repeats)
    relabel = torch.ones_like(env, dtype=torch.bool)
    batch = buf.her_batch(env, pos, relabel, MemberRNG(0, range(buf.P)), _same_goal_reward)
    goal = batch["obs"][..., -2:].long().numpy()
    assert np.array_equal(goal, batch["next_obs"][..., -2:].long().numpy())
    m = torch.arange(buf.P).unsqueeze(1)
    own_uid, own_step = s.true_uid[m, env, pos], s.true_step[m, env, pos]
    k = s.true_future()[m, env, pos]
    offset = goal[..., 1] - own_step

    # never a goal of another episode, never one before this step or past the last stored step
    assert np.array_equal(goal[..., 0], own_uid)
    assert np.all((offset >= 0) & (offset <= k))
    # the reward is recomputed for the new goal: success exactly when it is this step's own goal
    np.testing.assert_array_equal(batch["reward"].numpy(), np.where(offset == 0, 0.0, -1.0))
    # the own goal is forced only on the last stored step: every other transition drew other goals too
    per_transition = offset.reshape(buf.P, repeats, -1)
    k_per_transition = k.reshape(buf.P, repeats, -1)[:, 0]
    varied = (per_transition != per_transition[:, :1]).any(1)
    assert np.array_equal(varied, k_per_transition > 0)
    # offsets are uniform over the k + 1 stored choices: Pearson chi-square pooled over the values of k
    stat, dof = 0.0, 0
    for kk in np.unique(k[k > 0]):
        counts = np.bincount(offset[k == kk], minlength=kk + 1)
        expected = counts.sum() / (kk + 1)
        stat += float(((counts - expected) ** 2 / expected).sum())
        dof += int(kk)
    assert dof >= 20
    assert stat < dof + 6 * np.sqrt(2 * dof), (stat, dof)


def _one_stream(length: int = 10**6, capacity: int = 50) -> Streams:
    buf = ReplayBuffer(1, 1, capacity, obs_dim=4, act_dim=1, goal_dim=2)
    lengths = np.empty((1, 1), dtype=object)
    lengths[0, 0] = lambda rng: length
    return Streams(buf, lengths)


def _future(buf: ReplayBuffer, positions) -> list[int]:
    pos = torch.as_tensor([positions])
    return buf.future_steps(torch.zeros_like(pos), pos)[0].tolist()


def test_an_episode_runs_on_until_it_ends_or_is_cut_and_a_cut_one_ends_at_the_cut():
    s = _one_stream()
    buf = s.buf
    for _ in range(10):
        s.step()
    assert _future(buf, [0, 9]) == [9, 0]  # running: its end is read at sampling time
    for _ in range(5):  # e.g. an iteration boundary where the environment is not reset
        s.step()
    assert _future(buf, [0, 14]) == [14, 0]
    s.reset()  # the environment is reset without an episode end
    for _ in range(3):
        s.step()
    assert _future(buf, [0, 14, 15, 17]) == [14, 0, 2, 0]  # the cut episode stays ended at the cut
    assert buf.fields["ep_len"][0, 0, :15].eq(15).all()
    buf.end_episodes()  # an explicit cut, even though the next step continues the observations
    s.step()
    assert _future(buf, [15, 17, 18]) == [2, 0, 0]
    assert buf.fields["ep_t"][0, 0, 18] == 0


def test_an_episode_that_ends_is_closed_with_its_length():
    s = _one_stream(length=4, capacity=10)
    for _ in range(6):
        s.step()
    assert s.buf.fields["ep_len"][0, 0, :6].tolist() == [4, 4, 4, 4, 0, 0]
    assert _future(s.buf, list(range(6))) == [3, 2, 1, 0, 1, 0]
    for _ in range(6):  # wraps: positions 8, 9, 0, 1 hold the third episode; 2, 3 what is left of the first
        s.step()
    assert s.buf.fields["ep_len"][0, 0].tolist() == [4] * 10
    assert _future(s.buf, list(range(10))) == [1, 0, 1, 0, 3, 2, 1, 0, 3, 2]


def test_an_exploit_copy_ends_the_parents_running_episodes_in_the_clone():
    buf = ReplayBuffer(2, 1, 30, obs_dim=4, act_dim=1, goal_dim=2)
    lengths = np.empty((2, 1), dtype=object)
    lengths[0, 0] = lambda rng: 10**6
    lengths[1, 0] = lambda rng: 10**6
    s = Streams(buf, lengths)
    for _ in range(8):
        s.step()
    buf.load_member_state(1, buf.member_state(0))
    assert buf.run_len.tolist() == [[8], [0]]
    for _ in range(4):  # member 1's environment goes on with its own episode, member 0's with its own
        s.step()
    pos = torch.tensor([[0, 7, 8], [0, 7, 8]])
    assert buf.future_steps(torch.zeros_like(pos), pos).tolist() == [[11, 4, 3], [7, 0, 3]]
    assert torch.equal(buf.fields["next_ag"][1, 0, :8], buf.fields["next_ag"][0, 0, :8])


def test_a_checkpointed_buffer_continues_exactly():
    original = _mixed_buffer()  # mid-episode in every stream
    resumed = copy.deepcopy(original)  # the same synthetic environments...
    resumed.buf = ReplayBuffer(2, 3, 48, obs_dim=4, act_dim=1, goal_dim=2)  # ...and a buffer from the checkpoint
    resumed.buf.load_state_dict(original.buf.state_dict())
    for _ in range(7):
        original.step()
        resumed.step()
    a, b = original.buf, resumed.buf
    assert (a.ptr, a.size) == (b.ptr, b.size) and torch.equal(a.run_len, b.run_len)
    for k in a.fields:
        assert torch.equal(a.fields[k], b.fields[k]), k
    env, pos = _every_position(a, 2)
    relabel = torch.ones_like(env, dtype=torch.bool)
    out_a = a.her_batch(env, pos, relabel, MemberRNG(5, range(a.P)), _same_goal_reward)
    out_b = b.her_batch(env, pos, relabel, MemberRNG(5, range(b.P)), _same_goal_reward)
    for k in out_a:
        assert torch.equal(out_a[k], out_b[k]), k


def test_trainer_stored_episodes_follow_the_environment_trajectories():
    """End to end on FetchReach (50-step episodes), with 60 steps per stream per iteration.

    Two consecutive stored steps are of one episode exactly when the second starts where the first
    ended (``obs == next_obs``): the time limit and a reset break that, an iteration boundary breaks it
    if the trainer resets its environments there and not if their episodes run on. Either way the
    episode that crosses the first boundary (from position 50) must offer its later steps.
    """
    cfg = OffPolicyConfig(algo="ddpg", steps_per_iteration=120, num_envs=2, learning_starts=10**6, her=True,
                          hidden_sizes=(16,))
    pop = OffPolicyPopulation("FetchReach-v4", 1, cfg, seed=0, eval_episodes=1)
    pop.set_alphas([0.0])
    for _ in range(2):
        pop.train_iteration()
    buf = pop.buffer
    f, size = buf.fields, buf.size
    assert size == 120
    continues = (f["obs"][:, :, 1:size] == f["next_obs"][:, :, : size - 1]).all(-1)
    truth = torch.zeros(buf.P, buf.N, size, dtype=torch.long)
    for q in range(size - 2, -1, -1):
        truth[:, :, q] = torch.where(continues[:, :, q], truth[:, :, q + 1] + 1, 0)
    env, pos = _every_position(buf, 1)
    assert torch.equal(buf.future_steps(env, pos), truth[0, env[0], pos[0]].unsqueeze(0))
    assert torch.all(truth[:, :, 0] == 49) and torch.all(truth[:, :, 49] == 0)  # the time limit
    assert torch.all((truth[:, :, 50] == 9) | (truth[:, :, 50] == 49))  # cut at the boundary, or run on
    pop.close()


@pytest.mark.slow
def test_her_training_resumed_from_a_checkpoint_mid_episode_repeats_the_uninterrupted_run():
    # 30 steps per environment stream per iteration, 50-step episodes: the checkpoint falls mid-episode
    cfg = OffPolicyConfig(algo="ddpg", steps_per_iteration=60, num_envs=2, learning_starts=60, her=True,
                          batch_size=32, hidden_sizes=(16,))

    def make(seed):
        pop = OffPolicyPopulation("FetchReach-v4", 2, cfg, seed=seed, eval_episodes=1)
        pop.set_alphas([0.0, 2.0])
        return pop

    ref = make(4)
    for _ in range(4):
        ref.train_iteration()
    cut = make(4)
    for _ in range(2):
        cut.train_iteration()
    state = cut.state_dict()
    assert torch.all(state["extra"]["buffer"]["run_len"] == 10)
    cut.close()
    resumed = make(77)
    resumed.load_state_dict(state)
    for _ in range(2):
        resumed.train_iteration()
    for k, v in resumed._member_tensors().items():
        assert torch.equal(v, ref._member_tensors()[k]), k
    for k, v in resumed.buffer.fields.items():
        assert torch.equal(v, ref.buffer.fields[k]), k
    assert torch.equal(resumed.buffer.run_len, ref.buffer.run_len)
    ref.close()
    resumed.close()
