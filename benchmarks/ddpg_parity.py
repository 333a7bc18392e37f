"""Learning parity: assistrl's DDPG and TD3 against Stable-Baselines3's, same hyperparameters and steps.

    python benchmarks/ddpg_parity.py [--seeds 3] [--steps 15000]

Pendulum-v1 (no assist: registered with assistrl's do-nothing ``Assist`` through the public route),
one environment per run, one gradient step per environment step, SB3's DDPG/TD3 defaults for both
sides (networks 400-300 ReLU, Adam 1e-3, batch 256, tau 0.005, gamma 0.99, Gaussian noise 0.1) and
1,000 random steps before learning. assistrl runs its seeds as the members of one population (members
are independent), SB3 one model per seed. Each final policy is evaluated over 10 deterministic
episodes; prints per-seed returns, mean, standard deviation and whether ours is no worse than SB3's
within the seeds' spread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import assistrl

assistrl.register_assist("Pendulum-v1", assistrl.Assist, overwrite=True)


def ours(algo: str, seeds: int, steps: int, episodes: int) -> tuple[np.ndarray, float]:
    from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation

    cfg = OffPolicyConfig(algo=algo, steps_per_iteration=1000, num_envs=1, learning_starts=1000)
    t = time.perf_counter()
    pop = OffPolicyPopulation("Pendulum-v1", seeds, cfg, seed=2024, num_workers=0, eval_episodes=episodes)
    pop.set_alphas([0.0] * seeds)
    for _ in range(steps // cfg.steps_per_iteration):
        pop.train_iteration()
    wall = time.perf_counter() - t
    out = pop.evaluate(seed_key=10**6).mean_return
    pop.close()
    return out, wall


def sb3(algo: str, seeds: int, steps: int, episodes: int) -> tuple[np.ndarray, float]:
    from stable_baselines3 import DDPG, TD3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.noise import NormalActionNoise

    cls = {"ddpg": DDPG, "td3": TD3}[algo]
    out, wall = [], 0.0
    for s in range(seeds):
        t = time.perf_counter()
        env = make_vec_env("Pendulum-v1", n_envs=1, seed=100 + s)
        noise = NormalActionNoise(np.zeros(1), 0.1 * 2.0 * np.ones(1))  # 0.1 of half the range (2)
        model = cls("MlpPolicy", env, learning_starts=1000, action_noise=noise, seed=100 + s, device="cpu",
                    verbose=0)
        model.learn(steps)
        wall += time.perf_counter() - t
        mean, _ = evaluate_policy(model, make_vec_env("Pendulum-v1", n_envs=1, seed=10**6 + s),
                                  n_eval_episodes=episodes, deterministic=True)
        out.append(mean)
    return np.array(out), wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=15_000)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--algos", nargs="+", default=["ddpg", "td3"])
    args = ap.parse_args()
    print(f"Pendulum-v1, {args.steps} steps per run, {args.seeds} seeds, "
          f"eval {args.eval_episodes} deterministic episodes")
    for algo in args.algos:
        a, wa = ours(algo, args.seeds, args.steps, args.eval_episodes)
        b, wb = sb3(algo, args.seeds, args.steps, args.eval_episodes)
        for name, r, w in ((f"assistrl {algo}", a, wa), (f"SB3 {algo}", b, wb)):
            print(f"{name:14} {' '.join(f'{x:8.1f}' for x in r)}   mean {r.mean():8.1f}  std {r.std(ddof=1):6.1f}  "
                  f"wall {w:6.1f} s")
        spread = max(a.std(ddof=1), b.std(ddof=1))
        print(f"{algo}: assistrl - SB3 = {a.mean() - b.mean():+.1f}; no worse within the seeds' spread "
              f"({spread:.1f}): {a.mean() >= b.mean() - spread}")


if __name__ == "__main__":
    main()
