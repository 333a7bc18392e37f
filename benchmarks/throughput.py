"""Throughput of the population trainer against the machine's raw environment speed and SB3.

    python benchmarks/throughput.py [--env FetchReach-v4] [--algo ppo|ddpg|td3] [--iterations 3]
                                    [--population 16] [--workers 1 2] [--shards 1 2]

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
and the ratios b/a, b/c, b/c', b/c'', then where (b)'s time goes and its O/E (below). The SB3 rows (c) run on
LunarLander-v3 only (on FetchReach SB3 would need its dict-observation policy, a different model).

(b) runs once per ``--workers`` count (one process, its environments on that many workers) and once per
``--shards`` count above 1 (``assistrl train --shards K``: K processes, each stepping its own members'
environments). With ``--algo ddpg`` or ``td3`` (FetchReach-v4, Figure 6's setting: 1,000 steps per member
per iteration) it is the off-policy population. Every (b) row also gives the achieved GFLOP/s of the
update: the FLOPs of the update's matrix products (counted from the layer shapes: forward 2 x in x out
per sample and layer, backward twice that) over the update's wall time; and (m) measures the ceiling, a
plain batched matrix product of the same shapes on every core.

Each (b) row also prints O/E: with E the raw environment's CPU time per step (from (a)), O all other CPU
time per step (the trainer's inference, update, bookkeeping and its own environment-stepping code) and
u the CPU share, ``b / a = u E / (E + O)``, so ``O / E = u a / b - 1``.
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


def experiment(env_id: str, algo: str, P: int, workers: int):
    """The spec of the measured population: the paper's settings for ``algo`` (PPO: 4,000 steps per member
    per iteration; DDPG/TD3: Figure 6's 1,000), 10 evaluation episodes."""
    from assistrl.spec.config import ExperimentConfig

    return ExperimentConfig.from_dict({"env": env_id, "algo": algo, "population": P, "eval_episodes": 10,
                                       "steps_per_iteration": 4000 if algo == "ppo" else 1000,
                                       "num_workers": workers, "schedule": "none"})


def _mlp_macs(sizes: list[int]) -> int:
    return sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))


def update_flops(cfg, obs_dim: int, act_dim: int, discrete: bool) -> float:
    """FLOPs of one iteration's updates for the whole population, counted from the layer shapes."""
    c = cfg.algo_config()
    hidden = list(c.hidden_sizes)
    if cfg.algo == "ppo":
        actor = _mlp_macs([obs_dim, *hidden, act_dim])
        critic = _mlp_macs([obs_dim, *hidden, 1])
        return 6.0 * (actor + critic) * c.steps_per_iteration * c.update_epochs * cfg.population
    actor = _mlp_macs([obs_dim, *hidden, act_dim])
    critic = _mlp_macs([obs_dim + act_dim, *hidden, 1])
    critics = 2 if cfg.algo == "td3" else 1
    actor_share = 1.0 / c.policy_delay if cfg.algo == "td3" else 1.0
    per_sample = 2.0 * (actor + critics * 4 * critic) + actor_share * 2.0 * 3 * (actor + critic)
    updates = c.steps_per_iteration // c.num_envs // c.train_freq * c.gradient_steps
    return per_sample * c.batch_size * updates * cfg.population


def _dims(env_id: str) -> tuple[int, int, bool]:
    from assistrl.trainer.population_env import PopulationVecEnv
    from assistrl.trainer.vec_env import EnvSpec

    v = PopulationVecEnv(EnvSpec(env_id), 1, num_workers=0)
    dims = (v.obs_dim, v.act_dim if not v.discrete else int(v.action_space.n), v.discrete)
    v.close()
    return dims


def population(cfg, iterations: int, alpha: float, shards: int = 1) -> tuple[float, dict, int, float, float]:
    """(steps/s, share of wall time per phase, steps, CPU seconds of this process tree over wall time,
    achieved GFLOP/s of the update)."""
    from assistrl.executors import ExecutorSpec, make_executor

    P = cfg.population
    ex = make_executor(cfg, 0, ExecutorSpec(shards=shards if shards > 1 else None))
    ex.set_alphas([alpha] * P)
    ex.train_iteration()  # warm-up (worker start, first allocation, replay warm-up), not timed
    ex.evaluate()
    before = dict(ex.timings)
    steps = 0
    cpu0 = _tree_cpu()
    t = time.perf_counter()
    for _ in range(iterations):
        ex.train_iteration()
        steps += P * cfg.steps_per_iteration
        steps += ex.evaluate().env_steps
    wall = time.perf_counter() - t
    cpu = _tree_cpu() - cpu0  # the workers are read from /proc while they still run
    timings = {k: v - before[k] for k, v in ex.timings.items()}
    ex.close()
    flops = update_flops(cfg, *_dims(cfg.env)) * iterations
    gflops = flops / max(timings["update"], 1e-9) / 1e9
    return steps / wall, {k: v / wall for k, v in timings.items()}, steps, cpu / wall, gflops


def _tree_cpu() -> float:
    """CPU seconds (user + system) of this process and every live process below it, from /proc."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                children.setdefault(int(fields[1]), []).append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    total, todo = _own_cpu(), list(children.get(os.getpid(), []))
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            pass
    return total


def _bmm_worker(shapes: list[tuple[int, int, int, int]], dtype_name: str, seconds: float, q) -> None:
    import torch

    torch.set_num_threads(1)
    dtype = getattr(torch, dtype_name)
    xs = [(torch.randn(p, m, k).to(dtype), torch.randn(p, k, n).to(dtype)) for p, m, k, n in shapes]
    flops = sum(2.0 * p * m * k * n for p, m, k, n in shapes)
    for a, b in xs:  # warm-up
        torch.bmm(a, b)
    done, t = 0, time.perf_counter()
    while time.perf_counter() - t < seconds:
        for a, b in xs:
            torch.bmm(a, b)
        done += 1
    q.put(done * flops / (time.perf_counter() - t))


def matmul_ceiling(cfg, cores: int, seconds: float = 3.0, dtype_name: str = "float32") -> float:
    """GFLOP/s of plain batched matrix products of the update's layer shapes (forward only) in ``dtype_name``,
    one single-threaded process per core, all at once: the ceiling the update is measured against."""
    obs_dim, act_dim, _ = _dims(cfg.env)
    c = cfg.algo_config()
    hidden = list(c.hidden_sizes)
    batch = c.batch_size if cfg.algo != "ppo" else c.steps_per_iteration // c.num_minibatches
    ins = obs_dim + (act_dim if cfg.algo != "ppo" else 0)
    sizes = [ins, *hidden, 1]
    per = max(1, cfg.population // cores)
    shapes = [(per, batch, a, b) for a, b in zip(sizes[:-1], sizes[1:])]
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_bmm_worker, args=(shapes, dtype_name, seconds, q)) for _ in range(cores)]
    for p in procs:
        p.start()
    total = sum(q.get() for _ in procs)
    for p in procs:
        p.join()
    return total / 1e9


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
    ap.add_argument("--env", default=None, help=f"one of {', '.join(ENVS)} (default: LunarLander-v3 for ppo, "
                                                "FetchReach-v4 for ddpg and td3)")
    ap.add_argument("--algo", default="ppo", choices=("ppo", "ddpg", "td3"))
    ap.add_argument("--shards", type=int, nargs="+", default=[],
                    help="also measure (b) with these numbers of shard processes (assistrl train --shards K)")
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--alpha", type=float, default=0.0, help="assist level of every member during training")
    ap.add_argument("--sb3-steps", type=int, default=40_000)
    ap.add_argument("--workers", type=int, nargs="+", default=None,
                    help="environment worker counts to measure (b) with (default: one per core)")
    ap.add_argument("--no-sb3", action="store_true", help="skip (c), (c') and (c'')")
    args = ap.parse_args()
    args.env = args.env or ("LunarLander-v3" if args.algo == "ppo" else "FetchReach-v4")
    if args.algo != "ppo" and not args.env.startswith("Fetch"):
        ap.error(f"--algo {args.algo} runs on FetchReach-v4 (LunarLander-v3 is discrete), not {args.env}")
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
    arms = [(w, 1) for w in (args.workers or [cores])] + [(0, k) for k in args.shards if k > 1]
    for w, k in arms:
        cfg = experiment(args.env, args.algo, args.population, w)
        b, parts, steps, util, gflops = population(cfg, args.iterations, args.alpha, shards=k)
        best = max(best, b)
        where = f"{k} shard processes" if k > 1 else f"1 process, {w} env worker(s)"
        print(f"(b) assistrl population, P={args.population} {args.algo.upper()}, alpha={args.alpha}, "
              f"train+update+eval, {where} ({steps} steps): {b:10.0f} steps/s   b/a = {b / a:.2f}   "
              f"CPU {util / cores:.0%} of {cores} cores   update {gflops:.1f} GFLOP/s")
        print("    where its wall time goes: " + ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
              + f", other {1 - sum(parts.values()):.0%}")
        # b/a = u E / (E + O), E the raw environment's CPU time per step (a) and O everything else per
        # step (inference, update, bookkeeping, and the trainer's own stepping code), u the CPU share
        print(f"    O/E = u a / b - 1 = {util / cores * a / b - 1:.2f}   (O: CPU per step beyond the raw "
              f"environment step; at this CPU share b/a 0.55 needs O/E <= {util / cores / 0.55 - 1:.2f})")
    ceiling = matmul_ceiling(experiment(args.env, args.algo, args.population, 0), cores)
    print(f"(m) batched matrix products of the update's shapes, {cores} single-threaded processes: "
          f"{ceiling:.1f} GFLOP/s")
    if args.no_sb3 or args.env != "LunarLander-v3" or args.algo != "ppo":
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
