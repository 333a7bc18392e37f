"""Tiny experiment specs shared by the tests that compare executors (one process, shards, Ray actors):
seconds per run, and PBT exploits every iteration so that member states move between shards."""

from __future__ import annotations

#: PPO on LunarLander-v3 (60-step episodes), 4 members x 3 iterations of 64 steps
PPO = dict(population=4, iterations=3, steps_per_iteration=64, eval_episodes=1, num_workers=0,
           env_kwargs={"max_episode_steps": 60}, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1},
           pbt={"resample_probability": 0.25})
#: DDPG + HER on FetchReach-v4, 4 members x 3 iterations of 50 steps
DDPG = dict(population=4, iterations=3, algo="ddpg", env="FetchReach-v4", steps_per_iteration=50, eval_episodes=1,
            num_workers=0, ddpg={"num_envs": 1, "learning_starts": 25, "batch_size": 16, "buffer_size": 400,
                                 "her": True, "hidden_sizes": [32]}, pbt={"high": 10.0})
