"""LunarLander assist (paper Eq. 4-5): a velocity toward the landing pad, applied through Box2D.

The goal is the lander's resting position on the pad, the point where the observation's x and y are
both 0. At each physics step the assist velocity is

    v_assist = (x_goal - x_curr) / dt,     dt = 1 / FPS,

and the lander moves with ``v_original + alpha * v_assist`` during the step (Eq. 4). Two readings of
"apply the assist velocity as an impulse" are offered:

``mode="transient"`` (default)
    The assist velocity is added to every body of the lander (hull and both legs, so the legs move
    with the hull) just before Box2D's ``world.Step`` and taken back out of their momentum right
    after it. The assist therefore *moves* the lander by ``alpha * (x_goal - x_curr)`` per step while
    the lander keeps its own velocity: the observation shows the lander's own velocity, the reward's
    shaping sees it, and a lander at rest can still fall asleep and end the episode with +100.

``mode="impulse"``
    A lasting kick: the assist velocity is added and stays in the lander's momentum. Kept for
    ablation; measured here it makes the task *harder* for every alpha >= 1e-3 (the lander
    accumulates assist velocity and is flung into the ground), which contradicts the paper's
    Figures 3-4. See ``docs/assist.md``.

Two engine facts shape the transient mode, both documented because they change numbers:

* Box2D clamps a body's translation to ``b2_maxTranslation`` (2 m) per step, by scaling the body's
  whole velocity down to 2 m per step (100 m/s at LunarLander's 50 FPS). An assist
  velocity beyond that would be silently clamped during the step and then removed in full
  afterwards, leaving the lander with a large spurious velocity away from the goal (the clamped
  velocity minus the full assist). The assist is therefore scaled down so that the lander's total
  velocity stays within 95% of the clamp (this only binds for alpha >~ 0.2, while the lander is far
  from the pad). This *clamp compensation* is on by default; ``clamp_compensation=False`` turns it
  off, for ablation: the assist velocity is then added in full, whatever its size, which is what a
  plain implementation of Eq. 4-5 does. In ``mode="transient"`` the clamped step is then followed by
  the removal of the full assist, and the spurious kick is left in the lander's momentum. In
  ``mode="impulse"`` nothing is removed, so turning the compensation off only changes who limits the
  speed: Box2D's clamp (the total velocity scaled to 100% of the limit, the lander's own velocity
  included) instead of the assist scaling (the assist alone scaled, to 95%).
* When a leg touches the ground and the assist pushes down, the ground absorbs that push; removing
  it afterwards would bounce the lander up. So the downward part of the assist is not removed while a
  leg is in ground contact.

At ``alpha = 0`` nothing is touched: trajectories are bit-identical to ``LunarLander-v3``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from .base import Assist

__all__ = ["LunarLanderAssist"]

_MODES = ("transient", "impulse")


class LunarLanderAssist(Assist):
    """Velocity assist toward the landing pad for ``LunarLander-v3`` (discrete or continuous).

    ``info["assist"]`` is ``alpha * v_assist`` in Box2D units (m/s), as applied in that step (after
    the clamp compensation's scaling; with ``clamp_compensation=False``, the full assist velocity that
    was added, before Box2D's clamp).

    :param mode: ``"transient"`` (default) or ``"impulse"``, see the module documentation
    :param clamp_compensation: scale the assist so the total velocity stays within Box2D's per-step
        translation clamp (default ``True``); ``False`` adds the full assist velocity (ablation, see
        the module documentation). Must be a ``bool``.
    """

    dim = 2
    #: alpha = 1 asks for the whole distance to the pad in one step; 10 is far past any useful assist
    max_alpha = 10.0

    def __init__(self, mode: str = "transient", clamp_compensation: bool = True):
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
        if not isinstance(clamp_compensation, bool):
            kind = type(clamp_compensation)
            kind_name = kind.__qualname__ if kind.__module__ == "builtins" else f"{kind.__module__}.{kind.__qualname__}"
            raise ValueError(f"clamp_compensation must be a bool (true or false), got {clamp_compensation!r} "
                             f"of type {kind_name}")
        super().__init__()
        self.mode = mode
        self.clamp_compensation = clamp_compensation
        self._alpha = 0.0
        self._env: Any = None

    # -- hooks -------------------------------------------------------------------------------------
    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        super().reset(env, obs, info)
        self._env = env
        lander: Any = env  # LunarLander itself: its Box2D bodies and world
        self._bodies = (lander.lander, *lander.legs)
        self._goal = self.goal(env)
        world = lander.world  # a new Box2D world is created on every reset
        real_step = world.Step

        def assisted_step(time_step: float, vel_iters: int, pos_iters: int) -> None:
            if self._alpha == 0.0:
                self.applied = _ZERO2
                return real_step(time_step, vel_iters, pos_iters)
            self._step(real_step, time_step, vel_iters, pos_iters)
            return None

        world.Step = assisted_step

    def before_step(self, env: gym.Env, action: Any, alpha: float) -> Any:
        self._alpha = alpha
        return action

    # -- physics -----------------------------------------------------------------------------------
    @staticmethod
    def goal(env: gym.Env) -> tuple[float, float]:
        """The hull position (Box2D units) at which the observation's x and y are 0."""
        from gymnasium.envs.box2d.lunar_lander import LEG_DOWN, SCALE, VIEWPORT_W

        lander: Any = env
        return VIEWPORT_W / SCALE / 2, lander.helipad_y + LEG_DOWN / SCALE

    def _step(self, real_step, dt: float, vel_iters: int, pos_iters: int) -> None:
        bodies = self._bodies
        hull = bodies[0]
        gx, gy = self._goal
        px, py = hull.position
        k = self._alpha / dt
        dvx = k * (gx - px)
        dvy = k * (gy - py)
        # keep the total velocity inside Box2D's per-step translation clamp (see module docs)
        vx, vy = hull.linearVelocity
        limit = _CLAMP_FRACTION * _MAX_TRANSLATION / dt
        if self.clamp_compensation and (vx + dvx) ** 2 + (vy + dvy) ** 2 > limit * limit:
            a = dvx * dvx + dvy * dvy
            b = 2.0 * (vx * dvx + vy * dvy)
            c = vx * vx + vy * vy - limit * limit
            s = (-b + math.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a)
            s = min(max(s, 0.0), 1.0)
            dvx, dvy = dvx * s, dvy * s
        for body in bodies:
            wx, wy = body.linearVelocity
            body.linearVelocity = (wx + dvx, wy + dvy)
        real_step(dt, vel_iters, pos_iters)
        if self.mode == "transient":
            rx, ry = dvx, dvy
            if ry < 0.0 and (bodies[1].ground_contact or bodies[2].ground_contact):
                ry = 0.0  # the ground absorbed the downward push
            for body in bodies:
                if body.awake:  # a body Box2D put to sleep has zero velocity: leave it asleep
                    wx, wy = body.linearVelocity
                    body.linearVelocity = (wx - rx, wy - ry)
        self.applied = np.array((dvx, dvy))


def _box2d_max_translation() -> float:
    import Box2D

    return float(Box2D.b2_maxTranslation)


_MAX_TRANSLATION = _box2d_max_translation()
_CLAMP_FRACTION = 0.95
_ZERO2 = np.zeros(2)
_ZERO2.flags.writeable = False
