"""MountainCar assist: a velocity toward the hilltop, applied inside the environment's own update.

Both ``MountainCar-v0`` (discrete push left / none / right) and ``MountainCarContinuous-v0`` (a force
in [-1, 1]) integrate one step as

    v' = clip(v + push - g(x)),   x' = clip(x + v'),

with ``g(x) = 0.0025 cos(3x)`` the slope's pull. The assist is the paper's Eq. 4-5 written for this
car: an assist velocity ``v_a = alpha * (x_top - x)`` (position units per step, so no ``1/dt``) that
moves the car during the step and is not part of its momentum. The wrapper shifts the car's position
by ``v_a`` right before the environment's own step, so the step becomes

    v' = clip(v + push - g(x + v_a)),   x' = clip(x + v_a + v'),

and the environment computes the termination, the reward and the observation from that state itself.
The car keeps, and observes, its own velocity ``v'``: the assist never enters it (the only trace of
the assist in ``v'`` is the slope's pull being read at the shifted position).

The target ``x_top`` is the right end of the track (``max_position``, 0.6), not the flag (0.45): the
flag counts only when the car reaches it with velocity >= 0, and a nudge that faded out at the flag
would leave the car just short of it with the slope pulling it back. ``alpha = 1`` puts the car on
the hilltop in one step; larger values would overshoot the track's end, so ``max_alpha = 1``.
``alpha = 0`` leaves the state untouched: the same seed and actions give bit-identical trajectories.

Measured with a policy that never pushes (``python docs/measure_assist.py --env MountainCar``, table in
``docs/assist.md``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .core import Assist

__all__ = ["MountainCarAssist"]


class MountainCarAssist(Assist):
    """Assist velocity ``alpha * (x_top - x)`` for ``MountainCar-v0`` and ``MountainCarContinuous-v0``.

    ``info["assist"]`` is ``[v_a]``, the position shift of that step (zero at ``alpha = 0``).

    >>> import assistrl
    >>> env = assistrl.make("MountainCarContinuous-v0", alpha=0.5)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step([0.0])
    >>> bool(info["assist"][0] > 0), bool(obs[0] > -0.4)
    (True, True)
    """

    dim = 1
    #: alpha = 1 moves the car onto the hilltop in one step; beyond it the shift overshoots the track
    max_alpha = 1.0

    def before_step(self, env: Any, action: Any, alpha: float) -> Any:
        if alpha == 0.0:
            self.applied = np.zeros(1, dtype=np.float64)
            return action
        state = env.state
        x, v = float(state[0]), state[1]
        shift = alpha * (float(env.max_position) - x)
        moved = min(max(x + shift, float(env.min_position)), float(env.max_position))
        self.applied = np.array([moved - x], dtype=np.float64)
        if isinstance(state, np.ndarray):
            env.state = np.array([moved, v], dtype=state.dtype)
        else:  # MountainCar-v0 keeps its state as a tuple of numpy floats after the first step
            env.state = (type(state[0])(moved), v)
        return action
