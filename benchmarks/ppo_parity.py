"""Learning parity: assistrl's PPO against Stable-Baselines3's PPO, same hyperparameters and steps.

    python benchmarks/ppo_parity.py [--seeds 5] [--steps 240000]
    python benchmarks/ppo_parity.py --against REV [--no-sb3]


Both learn LunarLander-v3 (no assist) for the same number of environment steps with the same
hyperparameters (assistrl's PPOConfig defaults, mapped onto SB3's names; SB3 gets half our vf_coef,
since its value loss is the MSE and ours half of it, so that both minimise the same loss); each final
policy is then evaluated over 10 deterministic episodes. assistrl runs its seeds as the members of one
population (members are independent: tests/test_trainer.py checks that a member's training is
bit-identical whatever the other members do), SB3 runs one model per seed. Prints each side's
per-seed returns, mean and standard deviation, and whether ours is no worse than SB3's within the
seeds' spread.

``--against REV`` also trains the trainer of git revision ``REV`` (checked out in a temporary
worktree and imported from there, in a subprocess) with the same seeds, in the same run: the
comparison a change to the trainer's floating-point numbers has to pass (the new trainer no worse
than the previous one within the seeds' spread). The seeds are the same on both sides, so the two
start from the same weights and draw the same random numbers; they differ only by the rounding of
the changed kernels, which grows over training.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from revision import REPO, worktree


def ours(seeds: int, steps: int, eval_episodes: int) -> tuple[np.ndarray, float]:
    from assistrl.trainer import PPOConfig, PPOPopulation

    cfg = PPOConfig()
    iterations = steps // cfg.steps_per_iteration
    t = time.perf_counter()
    pop = PPOPopulation("LunarLander-v3", seeds, cfg, seed=12345, num_workers=2, eval_episodes=eval_episodes)
    pop.set_alphas([0.0] * seeds)
    for _ in range(iterations):
        pop.train_iteration()
    wall = time.perf_counter() - t
    returns = pop.evaluate(seed_key=10**6).mean_return
    pop.close()
    return returns, wall


def sb3(seeds: int, steps: int, eval_episodes: int) -> tuple[np.ndarray, float]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    from assistrl.trainer import PPOConfig

    # one torch thread, as our trainer's rollouts and updates use: with torch's default of one thread per
    # core, SB3's idle OpenMP threads spin against anything else on the machine (on the 2-core machine,
    # 2026-12-16: a run beside an experiment had not finished its three seeds after 100 minutes)
    torch.set_num_threads(1)
    c = PPOConfig()
    # Our value loss is 0.5 * MSE (CleanRL's convention), SB3's is MSE: SB3's vf_coef must be half of
    # ours for the value term to weigh the same in the loss (0.5 * MSE * vf_coef == MSE * vf_coef / 2).
    sb3_vf_coef = 0.5 * c.vf_coef
    out, wall = [], 0.0
    for s in range(seeds):
        t = time.perf_counter()
        env = make_vec_env("LunarLander-v3", n_envs=c.num_envs, seed=1000 + s)
        model = PPO("MlpPolicy", env, n_steps=c.steps_per_iteration // c.num_envs,
                    batch_size=c.steps_per_iteration // c.num_minibatches, n_epochs=c.update_epochs,
                    learning_rate=c.learning_rate, gamma=c.gamma, gae_lambda=c.gae_lambda, clip_range=c.clip_coef,
                    ent_coef=c.ent_coef, vf_coef=sb3_vf_coef, max_grad_norm=c.max_grad_norm,
                    policy_kwargs={"net_arch": {"pi": list(c.hidden_sizes), "vf": list(c.hidden_sizes)},
                                   "activation_fn": torch.nn.Tanh},
                    seed=1000 + s, device="cpu", verbose=0)
        model.learn(total_timesteps=steps)
        wall += time.perf_counter() - t
        eval_env = make_vec_env("LunarLander-v3", n_envs=1, seed=10**6 + s)
        mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=eval_episodes, deterministic=True)
        out.append(mean)
    return np.array(out), wall


def at_revision(rev: str, seeds: int, steps: int, eval_episodes: int) -> tuple[np.ndarray, float]:
    """:func:`ours` run by the trainer of git revision ``rev``, imported from a temporary worktree."""
    with worktree(rev) as wt:
        code = ("import json, sys, assistrl; sys.path.insert(0, sys.argv[1]); import ppo_parity as b; "
                "r, w = b.ours(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])); "
                "print(json.dumps({'file': assistrl.__file__, 'returns': r.tolist(), 'wall': w}))")
        env = {**os.environ, "PYTHONPATH": str(wt / "src")}
        out = subprocess.run([sys.executable, "-c", code, str(REPO / "benchmarks"), str(seeds), str(steps),
                              str(eval_episodes)], env=env, check=True, capture_output=True, text=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    if not Path(res["file"]).resolve().is_relative_to(wt.resolve()):
        raise SystemExit(f"the subprocess imported assistrl from {res['file']}, not from the worktree of {rev}")
    return np.array(res["returns"]), float(res["wall"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=240_000, help="environment steps per run (paper: 60 x 4000)")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--against", metavar="REV", help="also run the trainer of this git revision, side by side")
    ap.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    args = ap.parse_args()
    if args.seeds < 2:
        raise SystemExit(f"--seeds must be at least 2 (a spread needs two), got {args.seeds}")
    if args.no_sb3 and not args.against:
        raise SystemExit("--no-sb3 leaves nothing to compare with: give --against REV too")
    sides = {"assistrl": ours(args.seeds, args.steps, args.eval_episodes)}
    if args.against:
        sides[f"at {args.against}"] = at_revision(args.against, args.seeds, args.steps, args.eval_episodes)
    if not args.no_sb3:
        sides["SB3"] = sb3(args.seeds, args.steps, args.eval_episodes)
    print(f"LunarLander-v3, {args.steps} steps per run, {args.seeds} seeds, "
          f"eval {args.eval_episodes} deterministic episodes")
    print(f"{'':14} {'per-seed mean eval return':>50}  {'mean':>8} {'std':>7} {'wall s':>7}")
    for name, (r, w) in sides.items():
        print(f"{name:14} {' '.join(f'{x:8.1f}' for x in r):>50}  {r.mean():8.1f} {r.std(ddof=1):7.1f} {w:7.1f}")
    a = sides["assistrl"][0]
    for name, (b, _) in sides.items():
        if name == "assistrl":
            continue
        spread = max(a.std(ddof=1), b.std(ddof=1))
        ok = a.mean() >= b.mean() - spread
        print(f"assistrl - {name} = {a.mean() - b.mean():+.1f}; no worse within the seeds' spread ({spread:.1f}): {ok}")


if __name__ == "__main__":
    main()
