"""The guide modes of the action assists (``mode="jumpstart"`` and ``"blend"``, docs/assist.md) and the
learners that meet them: alpha 0 is the environment itself, alpha 1 is the guide alone, a jump-start
hands over at ``ceil(alpha * T)``, off-policy replay stores what the environment acted on, PPO never
sees the guide's steps, and a run under a guide resumes exactly."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import assistrl
from assistrl.assist import FetchPushAssist, make_robotics_env
from assistrl.assist.base import GUIDE_MODES, handover_step
from assistrl.trainer.vec_env import flatten_obs

GUIDED = [("FetchPush-v4", m) for m in GUIDE_MODES] + [("FetchPickAndPlace-v4", m) for m in GUIDE_MODES] + \
    [("FetchReach-v4", m) for m in GUIDE_MODES]


def _run(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [obs]
    infos = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc))
        infos.append(info)
    return out, infos


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("env_id,mode", GUIDED)
def test_a_guide_mode_at_alpha_zero_is_the_raw_environment_bit_for_bit(env_id, mode):
    actions = np.random.default_rng(0).uniform(-1, 1, (50, 4)).astype(np.float32)
    assisted, infos = _run(assistrl.make(env_id, alpha=0.0, mode=mode), actions, seed=5)
    raw, _ = _run(make_robotics_env(env_id), actions, seed=5)
    assert _same(assisted, raw)
    assert not any(i["guided"] for i in infos)
    assert all(np.array_equal(i["executed_action"], a) for i, a in zip(infos, actions))


@pytest.mark.parametrize("env_id,mode", GUIDED)
def test_at_alpha_one_two_action_sequences_give_the_same_trajectory(env_id, mode):
    rng = np.random.default_rng(1)
    a = rng.uniform(-1, 1, (50, 4)).astype(np.float32)
    b = np.sign(rng.uniform(-1, 1, (50, 4))).astype(np.float32)
    first, _ = _run(assistrl.make(env_id, alpha=1.0, mode=mode), a, seed=2)
    second, _ = _run(assistrl.make(env_id, alpha=1.0, mode=mode), b, seed=2)
    assert _same(first, second)


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.9, 0.95])
def test_a_jump_start_hands_over_at_step_ceil_alpha_T(alpha):
    env = assistrl.make("FetchPush-v4", alpha=alpha, mode="jumpstart", max_episode_steps=40)
    actions = np.full((40, 4), 0.7, np.float32)
    _, infos = _run(env, actions, seed=0)
    h = int(np.ceil(round(alpha * 40, 9)))
    assert handover_step(alpha, 40) == h
    assert [i["guided"] for i in infos] == [True] * h + [False] * (40 - h)
    for i, a in zip(infos, actions):
        want = i["guide_action"] if i["guided"] else a
        assert np.array_equal(i["executed_action"], np.clip(np.asarray(want, np.float64), -1, 1))


def test_blend_gives_the_environment_the_weighted_action():
    env = assistrl.make("FetchPush-v4", alpha=0.25, mode="blend")
    actions = np.random.default_rng(3).uniform(-1, 1, (20, 4)).astype(np.float32)
    _, infos = _run(env, actions, seed=1)
    for i, a in zip(infos, actions):
        want = (0.75 * a.astype(np.float64) + 0.25 * i["guide_action"]).astype(np.float32)
        assert np.array_equal(i["executed_action"], np.clip(want.astype(np.float64), -1, 1))


def test_a_hidden_jump_start_runs_the_guides_steps_inside_reset():
    """What PPO sees (``hide_guide``): the reset returns the state at the hand-over, the time limit counts
    the guide's steps, and at alpha 1 the learner still gets the last step."""
    visible = assistrl.make("FetchPush-v4", alpha=0.5, mode="jumpstart")
    hidden = assistrl.make("FetchPush-v4", alpha=0.5, mode="jumpstart")
    hidden.hide_guide = True
    obs, _ = visible.reset(seed=4)
    for _ in range(25):
        obs, *_ = visible.step(np.ones(4, np.float32))
    start, _ = hidden.reset(seed=4)
    assert hidden.t == 25 and _same(start, obs)
    steps = 0
    while True:
        _, _, term, trunc, info = hidden.step(np.zeros(4, np.float32))
        steps += 1
        assert not info["guided"]
        if term or trunc:
            break
    assert steps == 25
    hidden.alpha = 1.0
    hidden.reset(seed=4)
    assert hidden.t == 49


def test_guide_modes_take_a_share_and_need_a_time_limit():
    with pytest.raises(ValueError, match="alpha = 1.5 is not allowed"):
        assistrl.make("FetchPush-v4", alpha=1.5, mode="blend")
    from gymnasium_robotics.envs.fetch.push import MujocoFetchPushEnv

    from assistrl.assist.wrapper import AssistWrapper

    with pytest.raises(ValueError, match="mode = 'jumpstart' needs the environment's time limit"):
        AssistWrapper(MujocoFetchPushEnv(), FetchPushAssist(mode="jumpstart"))
    with pytest.raises(ValueError, match="mode must be one of"):
        assistrl.make("FetchPush-v4", mode="guide")


# -- the learners -----------------------------------------------------------------------------------

class Recorder(gym.Wrapper):
    """Under the assist: writes every ``(observation, clipped action)`` the environment receives to a file
    of its process (``ASSISTRL_TEST_RECORD``), so that worker processes are recorded too."""

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        self._last = flatten_obs(obs)
        return obs, info

    def step(self, action):
        row = np.concatenate([self._last, np.clip(np.asarray(action, np.float64), -1, 1)])
        with open(Path(os.environ["ASSISTRL_TEST_RECORD"]) / f"{os.getpid()}.bin", "ab") as f:
            f.write(row.astype(np.float64).tobytes())
        obs, r, term, trunc, info = self.env.step(action)
        self._last = flatten_obs(obs)
        return obs, r, term, trunc, info


@pytest.fixture
def recorded(tmp_path, monkeypatch):
    """``RecordedFetchPush-v4``: FetchPush under a :class:`Recorder`, registered for one test (forked
    environment workers inherit it), writing into ``tmp_path``."""
    monkeypatch.setenv("ASSISTRL_TEST_RECORD", str(tmp_path))
    assistrl.register_assist("RecordedFetchPush-v4", FetchPushAssist,
                             lambda **kw: Recorder(make_robotics_env("FetchPush-v4", **kw)), overwrite=True,
                             memory_mb=9.0, goal=True)
    yield tmp_path
    from assistrl.assist import unregister_assist

    unregister_assist("RecordedFetchPush-v4")


def _received(folder: Path, obs_dim: int) -> dict[bytes, np.ndarray]:
    out = {}
    for f in folder.glob("*.bin"):
        rows = np.frombuffer(f.read_bytes(), dtype=np.float64).reshape(-1, obs_dim + 4)
        for r in rows:
            out[r[:obs_dim].astype(np.float32).tobytes()] = r[obs_dim:]
    return out


@pytest.mark.parametrize("num_envs,workers,her", [(1, 0, False), (3, 2, True), (4, 0, True), (2, 2, False)])
def test_replay_stores_the_action_the_environment_received(recorded, num_envs, workers, her):
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation

    tmp_path = recorded
    cfg = OffPolicyConfig(algo="td3", num_envs=num_envs, steps_per_iteration=24 * num_envs,
                          learning_starts=12 * num_envs, batch_size=8, hidden_sizes=(8,), her=her)
    pop = OffPolicyPopulation("RecordedFetchPush-v4", 2, cfg, seed=1, num_workers=workers, eval_episodes=1,
                              env_kwargs={"mode": "jumpstart", "max_episode_steps": 10})
    try:
        assert pop.replay_executed  # the default under a guide mode
        pop.set_alphas([0.5, 0.8])
        pop.train_iteration()
        f = pop.buffer.fields
        n = pop.buffer.size
        obs = f["obs"][:, :, :n].reshape(-1, pop.obs_dim).numpy()
        stored = f["action"][:, :, :n].reshape(-1, 4).numpy()
    finally:
        pop.close()
    received = _received(tmp_path, pop.obs_dim)
    assert len(obs) == 2 * num_envs * n
    guided = 0
    for o, a in zip(obs, stored):
        want = received[o.tobytes()]
        assert np.array_equal(a, want.astype(np.float32)), (a, want)
        guided += 1
    assert guided == len(obs)


def test_replay_action_policy_stores_the_policys_action_under_a_guide(recorded):
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation

    tmp_path = recorded
    cfg = OffPolicyConfig(algo="td3", num_envs=1, steps_per_iteration=20, learning_starts=20, batch_size=8,
                          hidden_sizes=(8,), replay_action="policy")
    pop = OffPolicyPopulation("RecordedFetchPush-v4", 1, cfg, seed=1, eval_episodes=1,
                              env_kwargs={"mode": "jumpstart", "max_episode_steps": 10})
    try:
        # the executed actions are kept for noise_std alone (it tells the guide's steps by them), never stored
        assert not pop.replay_executed and "executed" in pop.venv.bufs
        pop.set_alphas([1.0])
        pop.train_iteration()
        obs = pop.buffer.fields["obs"][0, 0, :20].numpy()
        stored = pop.buffer.fields["action"][0, 0, :20].numpy()
    finally:
        pop.close()
    received = _received(tmp_path, pop.obs_dim)
    differ = sum(not np.array_equal(a, received[o.tobytes()].astype(np.float32)) for o, a in zip(obs, stored))
    assert differ >= 15  # at alpha 1 the guide acted at every step; the uniform random actions were stored


def test_ppo_never_sees_the_guides_steps():
    """Under a jump-start at alpha 0.5 and a limit of 20 steps, every training episode PPO records is its
    own 10 steps, and each of them is a step the guide did not take."""
    from assistrl.trainer import PPOConfig, PPOPopulation

    cfg = PPOConfig(num_envs=2, steps_per_iteration=80, num_minibatches=2, update_epochs=1, hidden_sizes=(8,))
    pop = PPOPopulation("FetchPush-v4", 2, cfg, seed=0, eval_episodes=1,
                        env_kwargs={"mode": "jumpstart", "max_episode_steps": 20})
    try:
        pop.set_alphas([0.5, 0.5])
        envs = pop.venv._shards[0].envs
        assert all(e.hide_guide for e in envs)
        seen = []
        for e in envs:
            inner = e.step

            def step(action, _inner=inner, _env=e):
                out = _inner(action)
                seen.append(out[4]["guided"])
                return out

            e.step = step
        stats = pop.train_iteration()
    finally:
        pop.close()
    assert seen and not any(seen)  # every step the learner took was its own
    assert np.all(stats.episodes == 8) and np.all(stats.episode_length == 10)


@pytest.mark.parametrize("algo", ["td3", "ppo"])
def test_a_run_under_a_guide_resumes_exactly(tmp_path, algo):
    """PBT moves the share between iterations while episodes run on, and a hidden jump-start (PPO) acts
    inside resets: a run stopped and resumed writes the tables of the run left alone."""
    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    opts = ({"td3": {"num_envs": 2, "learning_starts": 16, "batch_size": 8, "hidden_sizes": [8]}} if algo == "td3"
            else {"ppo": {"num_envs": 2, "num_minibatches": 2, "update_epochs": 1, "hidden_sizes": [8]}})
    spec = {"env": "FetchPush-v4", "algo": algo, "population": 4, "iterations": 4, "steps_per_iteration": 32,
            "eval_episodes": 4, "num_workers": 0, "schedule": "pbt",
            "pbt": {"high": 1.0, "alpha_scale": "uniform", "init_low": 0.5, "low": 0.0, "selection": "paper"},
            "env_kwargs": {"mode": "jumpstart", "max_episode_steps": 12}, **opts}
    cfg = ExperimentConfig.from_dict(spec)
    whole = run(cfg, tmp_path / "whole", progress=False, tensorboard=False)
    run(cfg, tmp_path / "cut", progress=False, tensorboard=False, stop_after=2)
    cut = run(None, tmp_path / "cut", resume=True, progress=False, tensorboard=False)
    for name in ("results.csv", "lineage.csv", "episodes.csv"):
        a, b = (whole / name).read_text().splitlines(), (cut / name).read_text().splitlines()
        if name == "results.csv":
            drop = a[0].split(",").index("wall_time_s")
            a, b = ([",".join(c for i, c in enumerate(r.split(",")) if i != drop) for r in t] for t in (a, b))
        assert a == b, name
