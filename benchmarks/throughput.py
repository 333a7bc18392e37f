"""Throughput of the population trainer against the machine's raw environment speed and SB3.

    python benchmarks/throughput.py [--env FetchReach-v4] [--iterations 3] [--population 16] [--workers 1 2]

Prints, measured side by side in one run:
  (a) raw throughput of the environment (``--env``: LunarLander-v3, the default, or FetchReach-v4)
      with random actions, one process per core, all cores at once: ``gymnasium.make(env)`` alone,
      without the assist wrapper;
  (b) the population trainer, P PPO members (4,000 steps per member per iteration, the paper's
      setting), counting every environment step: training rollouts and evaluation episodes; its wall
      time includes the updates and the evaluation; once per ``--workers`` count (environment worker
      processes), with its CPU utilisation (user + system CPU seconds of the process and its workers
      over wall time x cores);
  (c) Stable-Baselines3 PPO on the same environment with the same hyperparameters (one process,
      DummyVecEnv of 4 environments, SB3's usual setting for a cheap environment);
  (c') the same SB3 run in one process per core at once, aggregate steps/s (what a user with many
      members and several cores would run);
  (c'') as (c') but doing the paper's work per iteration: 4,000 training steps, then 10 evaluation
      episodes without assist (deterministic actions), every environment step counted as in (b);
and the ratios b/a, b/c, b/c', b/c'', then where (b)'s time goes. The SB3 rows (c) run on
LunarLander-v3 only (on FetchReach SB3 would need its dict-observation policy, a different model).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

#: the environments this benchmark knows (the trainer runs any registered assist; these two are the paper's)
ENVS = ("LunarLander-v3", "FetchReach-v4")


def _gym_env(env_id: str):
    import gymnasium as gym

    if env_id.startswith("Fetch"):
        from assistrl.assist import make_robotics_env

        return make_robotics_env(env_id)
    return gym.make(env_id)


def _raw_worker(env_id: str, steps: int, seed: int, q) -> None:
    env = _gym_env(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    q.put((steps, time.perf_counter() - t))


def raw(cores: int, steps: int, env_id: str = "LunarLander-v3") -> float:
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    procs = [ctx.Process(target=_raw_worker, args=(env_id, steps, i, q)) for i in range(cores)]
    t = time.perf_counter()
    for p in procs:
        p.start()
    results = [q.get() for _ in procs]
    wall = time.perf_counter() - t
    for p in procs:
        p.join()
    return sum(s for s, _ in results) / wall


def _own_cpu() -> float:
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    return own.ru_utime + own.ru_stime


def population(P: int, iterations: int, alpha: float, workers: int,
               env_id: str = "LunarLander-v3") -> tuple[float, dict, int, float]:
    """(steps/s, share of wall time per phase, steps, CPU seconds of this process and its workers)."""
    from assistrl.trainer import PPOConfig, PPOPopulation

    pop = PPOPopulation(env_id, P, PPOConfig(), seed=0, num_workers=workers, eval_episodes=10)
    pop.set_alphas([alpha] * P)
    pop.train_iteration()  # warm-up (worker start, first allocation), not timed
    pop.evaluate()
    for k in pop.timings:
        pop.timings[k] = 0.0
    steps = 0
    cpu0 = _own_cpu() + _worker_cpu(pop)
    t = time.perf_counter()
    for _ in range(iterations):
        pop.train_iteration()
        steps += P * pop.config.steps_per_iteration
        steps += pop.evaluate().env_steps
    wall = time.perf_counter() - t
    timings = dict(pop.timings)
    cpu = _own_cpu() + _worker_cpu(pop) - cpu0  # the workers are read from /proc while they still run
    pop.close()
    return steps / wall, {k: v / wall for k, v in timings.items()}, steps, cpu / wall


def _worker_cpu(pop) -> float:
    """CPU seconds of the population's live worker processes (training and evaluation envs)."""
    total = 0.0
    for venv in (pop.venv, pop._eval_venv):
        for proc in getattr(venv, "_procs", []) if venv is not None else []:
            try:
                with open(f"/proc/{proc.pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
            except (OSError, IndexError, ValueError):
                pass
    return total


def _sb3_model(seed: int):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from assistrl.trainer import PPOConfig

    c = PPOConfig()
    env = make_vec_env("LunarLander-v3", n_envs=c.num_envs, seed=seed)
    model = PPO("MlpPolicy", env, n_steps=c.steps_per_iteration // c.num_envs,
                batch_size=c.steps_per_iteration // c.num_minibatches, n_epochs=c.update_epochs,
                learning_rate=c.learning_rate, gamma=c.gamma, gae_lambda=c.gae_lambda, ent_coef=c.ent_coef,
                policy_kwargs={"net_arch": {"pi": list(c.hidden_sizes), "vf": list(c.hidden_sizes)},
                               "activation_fn": torch.nn.Tanh}, device="cpu", seed=seed, verbose=0)
    model.learn(c.steps_per_iteration)  # warm-up
    return model, c


def sb3(steps: int, seed: int = 0, evaluate: bool = False) -> float:
    """SB3 PPO steps/s over ``steps`` training steps; with ``evaluate``, the paper's iteration: 4,000
    training steps then 10 deterministic evaluation episodes, every environment step counted."""
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    model, c = _sb3_model(seed)
    eval_env = gym.make("LunarLander-v3")
    done_steps = 0
    t = time.perf_counter()
    while done_steps < steps:
        model.learn(c.steps_per_iteration, reset_num_timesteps=False)
        done_steps += c.steps_per_iteration
        if evaluate:
            for ep in range(10):
                obs, _ = eval_env.reset(seed=1000 * done_steps + ep)
                end = False
                while not end:
                    action, _ = model.predict(obs, deterministic=True)
                    obs, _, term, trunc, _ = eval_env.step(int(action))
                    done_steps += 1
                    end = term or trunc
    return done_steps / (time.perf_counter() - t)


def _sb3_worker(steps: int, seed: int, evaluate: bool, q) -> None:
    q.put(sb3(steps, seed, evaluate))


def sb3_per_core(cores: int, steps: int, evaluate: bool) -> float:
    """Aggregate steps/s of one SB3 process per core, all at once."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_sb3_worker, args=(steps, i, evaluate, q)) for i in range(cores)]
    for p in procs:
        p.start()
    rates = [q.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="LunarLander-v3", help=f"one of {', '.join(ENVS)}")
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--alpha", type=float, default=0.0, help="assist level of every member during training")
    ap.add_argument("--sb3-steps", type=int, default=40_000)
    ap.add_argument("--workers", type=int, nargs="+", default=None,
                    help="environment worker counts to measure (b) with (default: one per core)")
    ap.add_argument("--no-sb3", action="store_true", help="skip (c), (c') and (c'')")
    args = ap.parse_args()
    if args.env not in ENVS:
        ap.error(f"--env {args.env!r}: must be one of {', '.join(ENVS)}")
    for name in ("iterations", "population", "sb3_steps"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} {getattr(args, name)}: must be an integer >= 1")
    if args.workers is not None and min(args.workers) < 0:
        ap.error(f"--workers {' '.join(map(str, args.workers))}: every count must be >= 0 (0: step in this process)")
    cores = len(os.sched_getaffinity(0))
    a = raw(cores, 100_000 if args.env == "LunarLander-v3" else 20_000, args.env)
    print(f"machine: {cores} cores")
    print(f"(a) raw {args.env}, random actions, {cores} processes: {a:10.0f} steps/s")
    best = 0.0
    for w in args.workers or [cores]:
        b, parts, steps, util = population(args.population, args.iterations, args.alpha, w, args.env)
        best = max(best, b)
        print(f"(b) assistrl population, P={args.population} PPO, alpha={args.alpha}, train+update+eval, {w} env "
              f"worker(s) ({steps} steps): {b:10.0f} steps/s   b/a = {b / a:.2f}   "
              f"CPU {util / cores:.0%} of {cores} cores")
        print("    where its wall time goes: " + ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
              + f", other {1 - sum(parts.values()):.0%}")
    if args.no_sb3 or args.env != "LunarLander-v3":
        if not args.no_sb3:
            print(f"(c) skipped: the SB3 comparison runs on LunarLander-v3 only, not {args.env}")
        return
    c = sb3(args.sb3_steps)
    c1 = sb3_per_core(cores, args.sb3_steps, evaluate=False)
    c2 = sb3_per_core(cores, args.sb3_steps, evaluate=True)
    print(f"(c)   Stable-Baselines3 PPO, 1 process, 4 envs:                 {c:10.0f} steps/s")
    print(f"(c')  SB3, one process per core ({cores}), aggregate:                {c1:10.0f} steps/s")
    print(f"(c'') SB3 per core, 4,000 steps + 10 evaluation episodes each iteration: {c2:10.0f} steps/s")
    print(f"best (b): b/a = {best / a:.2f}   b/c = {best / c:.1f}   b/c' = {best / c1:.1f}   b/c'' = {best / c2:.1f}")


if __name__ == "__main__":
    main()
