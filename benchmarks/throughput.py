"""Throughput of the population trainer against the machine's raw environment speed and SB3.

    python benchmarks/throughput.py [--iterations 3] [--population 16]

Prints, measured side by side in one run:
  (a) raw LunarLander-v3 throughput with random actions, one process per core, all cores at once;
  (b) the population trainer, P PPO members (4,000 steps per member per iteration, the paper's
      setting), counting every environment step: training rollouts and evaluation episodes; its wall
      time includes the updates and the evaluation;
  (c) Stable-Baselines3 PPO on the same environment with the same hyperparameters (one process,
      DummyVecEnv of 4 environments, SB3's usual setting for a cheap environment);
and the ratios b/a and b/c, then where (b)'s time goes.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

import numpy as np


def _raw_worker(steps: int, seed: int, q) -> None:
    import gymnasium as gym

    env = gym.make("LunarLander-v3")
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 4, steps)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset()
    q.put((steps, time.perf_counter() - t))


def raw(cores: int, steps: int) -> float:
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    procs = [ctx.Process(target=_raw_worker, args=(steps, i, q)) for i in range(cores)]
    t = time.perf_counter()
    for p in procs:
        p.start()
    results = [q.get() for _ in procs]
    wall = time.perf_counter() - t
    for p in procs:
        p.join()
    return sum(s for s, _ in results) / wall


def population(P: int, iterations: int, alpha: float, workers: int) -> tuple[float, dict, int]:
    from assistrl.trainer import PPOConfig, PPOPopulation

    pop = PPOPopulation("LunarLander-v3", P, PPOConfig(), seed=0, num_workers=workers, eval_episodes=10)
    pop.set_alphas([alpha] * P)
    pop.train_iteration()  # warm-up (worker start, first allocation), not timed
    pop.evaluate()
    for k in pop.timings:
        pop.timings[k] = 0.0
    steps = 0
    t = time.perf_counter()
    for _ in range(iterations):
        pop.train_iteration()
        steps += P * pop.config.steps_per_iteration
        steps += pop.evaluate().env_steps
    wall = time.perf_counter() - t
    timings = dict(pop.timings)
    pop.close()
    return steps / wall, {k: v / wall for k, v in timings.items()}, steps


def sb3(steps: int) -> float:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from assistrl.trainer import PPOConfig

    c = PPOConfig()
    env = make_vec_env("LunarLander-v3", n_envs=c.num_envs, seed=0)
    model = PPO("MlpPolicy", env, n_steps=c.steps_per_iteration // c.num_envs,
                batch_size=c.steps_per_iteration // c.num_minibatches, n_epochs=c.update_epochs,
                learning_rate=c.learning_rate, gamma=c.gamma, gae_lambda=c.gae_lambda, ent_coef=c.ent_coef,
                policy_kwargs={"net_arch": {"pi": list(c.hidden_sizes), "vf": list(c.hidden_sizes)},
                               "activation_fn": torch.nn.Tanh}, device="cpu", seed=0, verbose=0)
    model.learn(c.steps_per_iteration)  # warm-up
    t = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--alpha", type=float, default=0.0, help="assist level of every member during training")
    ap.add_argument("--sb3-steps", type=int, default=40_000)
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0))
    a = raw(cores, 100_000)
    b, parts, steps = population(args.population, args.iterations, args.alpha, cores)
    c = sb3(args.sb3_steps)
    print(f"machine: {cores} cores")
    print(f"(a) raw LunarLander-v3, random actions, {cores} processes: {a:10.0f} steps/s")
    print(f"(b) assistrl population, P={args.population} PPO, alpha={args.alpha}, train+update+eval "
          f"({steps} steps):  {b:10.0f} steps/s")
    print(f"(c) Stable-Baselines3 PPO, 1 process, 4 envs:          {c:10.0f} steps/s")
    print(f"b/a = {b / a:.2f}   b/c = {b / c:.1f}")
    print("where (b)'s wall time goes: " + ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
          + f", other {1 - sum(parts.values()):.0%}")


if __name__ == "__main__":
    main()
