"""An adaptive assist schedule in a training loop of your own: the three calls it makes.

1. ``alpha = schedule(iteration, member)`` before the iteration: set it on the training envs;
2. train as you always do (here: a few steps of a random policy stand in for your algorithm);
3. ``schedule.observe(iteration, member, alpha=alpha, eval_return=...)`` after evaluating the agent
   *without* assist (alpha = 0).

``member`` is 0 for a single agent; several independent agents each use their own number.

    python examples/adaptive_custom_loop.py
"""

from __future__ import annotations

import numpy as np

import assistrl
from assistrl.schedules.adaptive import Adaptive


def evaluate(env, policy, episodes: int, seed: int) -> float:
    """Mean return of ``policy`` over ``episodes`` episodes, with the env's alpha set to 0."""
    env.alpha = 0.0
    total = 0.0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
    return total / episodes


def main(iterations: int = 6, steps: int = 200) -> list[tuple[int, float, float]]:
    train_env = assistrl.make("LunarLander-v3")
    eval_env = assistrl.make("LunarLander-v3")
    rng = np.random.default_rng(0)
    policy = lambda obs: int(rng.integers(4))  # noqa: E731 - your agent's policy goes here
    schedule = Adaptive(grid=(0.0, 1e-3, 1e-2, 1e-1))
    log = []
    train_env.reset(seed=0)
    for it in range(iterations):
        alpha = schedule(it, 0)                                   # 1. the alpha for this iteration
        train_env.alpha = alpha
        for _ in range(steps):                                    # 2. your training iteration
            _, _, terminated, truncated, _ = train_env.step(policy(None))
            if terminated or truncated:
                train_env.reset()
        score = evaluate(eval_env, policy, episodes=2, seed=1000 * it)
        schedule.observe(it, 0, alpha=alpha, eval_return=score)  # 3. what the iteration achieved
        log.append((it, alpha, score))
        print(f"iteration {it}: alpha {alpha:g}, evaluation return without assist {score:.1f}")
    return log


if __name__ == "__main__":
    main()
