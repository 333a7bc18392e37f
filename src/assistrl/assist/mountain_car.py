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

Measured with a policy that never pushes (``python docs/measure_assist.py --only mountaincar``, table in
``docs/assist.md``).

Both ids take the same options, those of gymnasium's two car classes (``render_mode``,
``goal_velocity``) and of ``gymnasium.make`` (``max_episode_steps``, ``disable_env_checker``).
:func:`make_mountain_car` refuses any other in one line that names the allowed ones; ``continuous``
(LunarLander-v3's switch between its discrete and its continuous actions) is refused with the id of
each car, because here the two action spaces are two ids.
"""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator

from .base import Assist

__all__ = ["MountainCarAssist", "car_options", "make_mountain_car"]

#: what each car's actions are, for the message that refuses ``continuous``
CAR_ACTIONS = {"MountainCar-v0": "actions 0, 1, 2: push left, none, right",
               "MountainCarContinuous-v0": "a force in [-1, 1]"}
#: the keyword arguments of ``gymnasium.make`` itself
MAKE_OPTIONS = ("max_episode_steps", "disable_env_checker")


def car_options(env_id: str) -> tuple[str, ...]:
    """The keyword arguments ``assistrl.make(env_id, ...)`` passes on for a car: those of the car's class
    (read from its signature) and of ``gymnasium.make``, sorted.

    >>> car_options("MountainCar-v0")
    ('disable_env_checker', 'goal_velocity', 'max_episode_steps', 'render_mode')
    """
    entry = gym.spec(env_id).entry_point
    creator: Any = load_env_creator(entry) if isinstance(entry, str) else entry
    own = [name for name, p in inspect.signature(creator).parameters.items()
           if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return tuple(sorted({*own, *MAKE_OPTIONS}))


def make_mountain_car(env_id: str, **kwargs: Any) -> gym.Env:
    """``gymnasium.make(env_id, **kwargs)`` for ``MountainCar-v0`` or ``MountainCarContinuous-v0``, refusing
    in one line an option the car does not take (:func:`car_options`).

    :param env_id: ``"MountainCar-v0"`` or ``"MountainCarContinuous-v0"``
    :param kwargs: the car's options
    :raises ValueError: for an option outside :func:`car_options`

    >>> make_mountain_car("MountainCar-v0", continuous=True)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: MountainCar-v0 does not take continuous=True: the car's two action spaces are two ids, ...
    """
    allowed = car_options(env_id)
    if "continuous" in kwargs:
        ids = " and ".join(f"{i} ({a})" for i, a in CAR_ACTIONS.items())
        raise ValueError(f"{env_id} does not take continuous={kwargs['continuous']!r}: the car's two action "
                         f"spaces are two ids, {ids}; {env_id} takes {', '.join(allowed)}")
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(f"{env_id} does not take the option(s) {', '.join(unknown)}: "
                         f"it takes {', '.join(allowed)}")
    return gym.make(env_id, **kwargs)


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
