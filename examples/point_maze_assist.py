"""A user-defined assist: PointMaze (open arena) through assistrl's public route.

Nothing in the package knows this environment; the facts that define an assist are all it takes:
the goal (``desired_goal``), the current position (``achieved_goal``, the ball) and the action
dimensions that receive the nudge (the ball's x and y force).

    python examples/point_maze_assist.py
"""

from __future__ import annotations

from functools import partial

import numpy as np

import assistrl
from assistrl.assist import make_robotics_env


class PointMazeAssist(assistrl.ActionAssist):
    """``force + alpha * (goal - ball)`` on both force dimensions, before the environment's clip."""

    action_dims = (0, 1)

    def goal(self, env, obs):
        return obs["desired_goal"]

    def position(self, env, obs):
        return obs["achieved_goal"]


assistrl.register_assist(
    "PointMaze_Open-v3",
    PointMazeAssist,
    partial(make_robotics_env, "PointMaze_Open-v3", continuing_task=False),
    overwrite=True,
)


if __name__ == "__main__":
    for alpha in (0.0, 0.3, 1.0):
        env = assistrl.make("PointMaze_Open-v3", alpha=alpha)
        reached = 0
        for seed in range(10):
            env.reset(seed=seed)
            term = trunc = False
            while not (term or trunc):
                _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
            reached += bool(term)
        print(f"alpha={alpha:<4} zero policy reached the goal in {reached}/10 episodes")
