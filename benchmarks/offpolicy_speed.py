"""What a TD3 + HER member-step costs, in fp32 and bf16, against the raw environment and SB3, in one run.

    python benchmarks/offpolicy_speed.py [--env FetchPush-v4] [--population 16] [--shards 2]
                                         [--iterations 1] [--sb3-steps 1500] [--precision fp32 bf16]

Prints, measured side by side in one run on an otherwise idle machine:

* (a) the raw environment step: ``gymnasium.make(env)`` with random actions, one process, in ms;
* (s) Stable-Baselines3's TD3 + HER per environment step on one core (one model, ``torch`` on one
  thread, ``MultiInputPolicy`` with 400-300 networks, batch 256, one gradient step per environment step,
  HER "future" with 4 goals, Gaussian noise 0.1): the mean over ``--sb3-steps`` steps after its 1,000
  random steps;
* (b) the population, her-push's no-assist spec (``--population`` members, 2 environments each, the
  same networks, batch and updates) on every core (``--shards``), once per ``--precision``: core-ms per
  member-step = wall time of ``--iterations`` training iterations (after one untimed iteration that
  fills replay with ``learning_starts`` random steps and warms up) x cores / member-steps;
* the ratio of each (b) to (s) (targets: fp32 <= 0.7x, bf16 <= 0.4x);
* the achieved GFLOP/s of each (b)'s update (the FLOPs of its matrix products, counted from the layer
  shapes as ``benchmarks/throughput.py`` counts them, over the update's wall time) against the ceiling
  of its dtype (m): plain batched matrix products of the critic's layer shapes in that dtype, one
  single-threaded process per core, all at once (target: >= 60% of the ceiling).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from throughput import _dims, matmul_ceiling, raw, update_flops


def spec(env: str, population: int, precision: str):
    from assistrl.reproduce import preset_configs
    from assistrl.spec.config import ExperimentConfig

    cfg = next(c for c in preset_configs("her-push", "paper") if c.name == "no-assist")
    d = cfg.to_dict()
    d["td3"] = {**d["td3"], "precision": precision}
    d.update(env=env, population=population, iterations=1000, name=f"speed-{precision}")
    return ExperimentConfig.from_dict(d)


def ours(cfg, iterations: int, shards: int) -> tuple[float, float]:
    """(wall seconds per member-step of training, seconds in the update per iteration)."""
    from assistrl.executors import ExecutorSpec, make_executor

    P = cfg.population
    ex = make_executor(cfg, 0, ExecutorSpec(shards=shards if shards > 1 else None))
    ex.set_alphas([0.0] * P)
    ex.train_iteration()  # learning_starts random steps, worker start-up: not timed
    before = dict(ex.timings)
    t = time.perf_counter()
    for _ in range(iterations):
        ex.train_iteration()
    wall = time.perf_counter() - t
    update = (ex.timings["update"] - before["update"]) / iterations
    ex.close()
    return wall / (iterations * P * cfg.steps_per_iteration), update


def _sb3_worker(env_id: str, steps: int, q) -> None:
    import gymnasium as gym
    import gymnasium_robotics  # noqa: F401  (registers the Fetch tasks)
    import numpy as np
    import torch
    from stable_baselines3 import TD3, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    env = gym.make(env_id)
    n = env.action_space.shape[0]
    starts = 1000

    class Clock(BaseCallback):
        t0 = None

        def _on_step(self) -> bool:
            if self.num_timesteps == starts + 1:
                self.t0 = time.perf_counter()
            return True

    clock = Clock()
    model = TD3("MultiInputPolicy", env, learning_starts=starts, batch_size=256, train_freq=1, gradient_steps=1,
                policy_kwargs={"net_arch": [400, 300]}, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)), device="cpu", seed=0, verbose=0)
    model.learn(starts + steps, callback=clock)
    q.put((time.perf_counter() - clock.t0) / (steps - 1))


def sb3(env_id: str, steps: int) -> float:
    """SB3's seconds per step (after learning starts), one model in its own single-threaded process."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_sb3_worker, args=(env_id, steps, q))
    p.start()
    out = q.get()
    p.join()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="FetchPush-v4", choices=["FetchPush-v4", "FetchPickAndPlace-v4", "FetchReach-v4"])
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--shards", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=1, help="timed iterations of 1,000 steps per member")
    ap.add_argument("--sb3-steps", type=int, default=1500)
    ap.add_argument("--precision", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    ap.add_argument("--no-sb3", action="store_true", help="leave out (s) and the ratios")
    args = ap.parse_args()
    for name in ("population", "shards", "iterations", "sb3_steps"):
        if getattr(args, name) < (2 if name == "sb3_steps" else 1):
            ap.error(f"--{name.replace('_', '-')} {getattr(args, name)}: must be a positive integer")
    from assistrl.trainer.device import check_precision

    if "bf16" in args.precision:
        try:
            check_precision("bf16", "cpu")
        except ValueError as exc:
            ap.exit(2, f"offpolicy_speed.py: {exc} (run with --precision fp32)\n")
    cores = os.cpu_count() or 1
    print(f"{args.env}, {cores} cores; {args.population} TD3 + HER members on {args.shards} shard(s)")
    a = 1.0 / raw(1, 3000, args.env)
    print(f"(a) raw environment step, one process: {a * 1e3:.3f} ms")
    s = None
    if not args.no_sb3:
        s = sb3(args.env, args.sb3_steps)
        print(f"(s) SB3 TD3 + HER, one core: {s * 1e3:.2f} ms per step ({s / a:.1f}x the raw step)")
    for precision in args.precision:
        cfg = spec(args.env, args.population, precision)
        per, update = ours(cfg, args.iterations, args.shards)
        core_ms = per * cores * 1e3
        flops = update_flops(cfg, *_dims(cfg.env))
        achieved = flops / max(update, 1e-9) / 1e9
        top = matmul_ceiling(cfg, cores, dtype_name="float32" if precision == "fp32" else "bfloat16")
        ratio = f", {core_ms / (s * 1e3):.2f}x SB3" if s is not None else ""
        print(f"(b) ours, {precision}: {core_ms:.2f} core-ms per member-step{ratio}; update {update:.1f} s per "
              f"iteration, {achieved:.1f} GFLOP/s = {achieved / top:.0%} of the {precision} ceiling (m) "
              f"{top:.1f} GFLOP/s")


if __name__ == "__main__":
    main()
