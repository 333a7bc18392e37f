"""An assisted ``Pendulum-v1``, registered when this module is imported (an assistrl plugin).

The assist adds ``alpha * (0 - theta)`` to the torque, theta the pendulum's angle from upright (read
from the observation ``(cos theta, sin theta, theta_dot)``): an :class:`assistrl.ActionAssist` whose
goal is angle 0. ``alpha = 0`` is the environment itself. The report's speed threshold is a return of
-300 (a swing-up that holds the pendulum upright for most of its 200 steps).
"""

from __future__ import annotations

from typing import Any

import numpy as np

import assistrl

__all__ = ["PendulumAssist"]


class PendulumAssist(assistrl.ActionAssist):
    """Nudges the torque toward the upright angle."""

    action_dims = (0,)
    max_alpha = 10.0

    def goal(self, env: Any, obs: Any) -> np.ndarray:
        return np.zeros(1)

    def position(self, env: Any, obs: Any) -> np.ndarray:
        return np.array([np.arctan2(obs[1], obs[0])])


if "Pendulum-v1" not in assistrl.assisted_env_ids():
    assistrl.register_assist("Pendulum-v1", PendulumAssist, threshold=("eval_return", -300.0), memory_mb=0.1)
