"""Fetch assist (paper Eq. 6-7): ``alpha * (goal - gripper)`` added to the position deltas.

The Fetch action is ``(dx, dy, dz, o)``: desired changes of the gripper position and the gripper
command. The assisted action is

    (dx, dy, dz, o) + alpha * (x_goal - x_grip, y_goal - y_grip, z_goal - z_grip, 0),

composed *before* the environment's own clip to [-1, 1] and its scaling of the deltas by 0.05, so the
environment treats the assisted action like any other; the gripper command ``o`` is never changed.
Goal and gripper position are read from the latest observation (``desired_goal`` and
``achieved_goal``, which for FetchReach is the gripper position).

Measured with random actions, sparse reward, 10 episodes (see ``docs/assist.md``): success rises from
0.0 at alpha 0 to near 1.0 at alpha 10 and beyond, which is why the paper lets PBT search alpha up to 10
for FetchReach.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from .base import ActionAssist

__all__ = ["FetchReachAssist", "make_robotics_env"]


class FetchReachAssist(ActionAssist):
    """Goal-directed nudge of the gripper's position deltas for ``FetchReach-v4``."""

    action_dims = (0, 1, 2)
    #: the nudge is added before the env's clip to [-1, 1], so beyond ~30 (random actions then succeed
    #: every time, docs/assist.md) more alpha changes nothing; 100 is the documented ceiling
    max_alpha = 100.0

    def goal(self, env: gym.Env, obs: Any) -> np.ndarray:
        return obs["desired_goal"]

    def position(self, env: gym.Env, obs: Any) -> np.ndarray:
        return obs["achieved_goal"]


_robotics_registered = False


def make_robotics_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gymnasium.make`` for a gymnasium-robotics id, registering that package's envs on first use."""
    global _robotics_registered
    if not _robotics_registered:
        # gymnasium-robotics prints a notice about Adroit envs (unrelated to Fetch) on import
        with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
            warnings.simplefilter("ignore")
            import gymnasium_robotics

            gym.register_envs(gymnasium_robotics)
        _robotics_registered = True
    return gym.make(env_id, **kwargs)
