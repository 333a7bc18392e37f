"""What an assist is: the interface one environment family implements.

An *assist* simplifies an environment's dynamics by nudging the agent toward a known goal; a single
number ``alpha >= 0`` scales the nudge, and ``alpha = 0`` leaves the environment exactly as it was:

* :class:`Assist`, the interface one environment family implements (what alpha does to it);
* :class:`ActionAssist`, the common case where the nudge ``alpha * (goal - position)`` is added to
  some dimensions of the action before the environment sees it (FetchReach, Eq. 6-7);
* the guide modes (:data:`GUIDE_MODES`) of an assist that acts through the action: its controller, the
  *guide*, acts instead of nudging, for the first part of every episode (``"jumpstart"``) or blended
  with the learner's action (``"blend"``), with alpha its share in [0, 1] (:func:`handover_step`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["ActionAssist", "Assist", "GUIDE_MODES", "GUIDE_RESTARTS", "handover_step"]


#: the modes in which an action assist's own controller, its *guide*, acts instead of adding a nudge; alpha is
#: then the guide's share, in [0, 1] (docs/assist.md, "Guide modes"): ``"jumpstart"``, the guide alone acts
#: for the first ``ceil(alpha * T)`` steps of every episode (T its time limit) and the learner after;
#: ``"blend"``, the environment receives ``(1 - alpha) a + alpha g(s)``
GUIDE_MODES = ("jumpstart", "blend")


def handover_step(alpha: float, horizon: int) -> int:
    """The step at which a jump-start guide hands over: ``ceil(alpha * horizon)`` (rounded to 9 decimals
    first, so that ``0.9 * 50`` is 45, not 46), ``horizon`` the guide's horizon H (``guide_horizon``; by
    default the time limit T).

    >>> handover_step(0.9, 50), handover_step(0.95, 50), handover_step(0.0, 50), handover_step(1.0, 50)
    (45, 48, 0, 50)
    >>> handover_step(0.6, 25)
    15
    """
    return int(math.ceil(round(float(alpha) * int(horizon), 9)))


#: how many episodes in a row a hidden jump-start's guide may end before its hand-over inside one
#: :meth:`~assistrl.assist.wrapper.AssistWrapper.reset` (each is started afresh, the guide acting again); after that
#: many, the learner takes the next fresh episode from its first step, so that a reset always ends
GUIDE_RESTARTS = 10


class Assist:
    """What ``alpha`` does to one environment: the interface an environment family implements.

    The wrapper calls the hooks in this order: :meth:`reset` after every ``env.reset``, then for each
    step :meth:`before_step` (which may change the action or prepare the physics) and
    :meth:`after_step`. ``env`` is always the *unwrapped* environment. After each step,
    :attr:`applied` holds the assist vector applied during that step (zeros at ``alpha = 0``).

    Subclasses set :attr:`dim`, the length of the assist vector.
    """

    #: length of the assist vector reported in ``info["assist"]``
    dim: int = 0
    #: the names of the stages an assist moves through, when it has some (``info["stage"]`` is the index;
    #: the trainer reports the mean stage at the end of the training episodes, ``assist_stage``)
    stages: tuple[str, ...] = ()
    #: the largest alpha accepted: beyond it an assist no longer simplifies the task but breaks the
    #: simulation (e.g. alpha = 1e308 makes LunarLander's physics NaN); subclasses set their own
    max_alpha: float = 1000.0
    #: the guide's gain, for an assist that has a guide (one that adds its nudge to the action): the guide's
    #: action is what the assist makes of a zero action at ``alpha = guide_gain``, clipped to the action
    #: space; None: no guide (an assist on the physics)
    guide_gain: float | None = None
    #: the guide mode in force (one of :data:`GUIDE_MODES`), or None: the assist adds its nudge
    guide: str | None = None

    def _set_guide(self, mode: str) -> bool:
        """Put the assist in guide mode ``mode`` if it is one of :data:`GUIDE_MODES` (alpha is then a share,
        at most 1); whether it is."""
        if mode not in GUIDE_MODES:
            return False
        if self.guide_gain is None:
            raise ValueError(f"mode = {mode!r} is not allowed: {type(self).__name__} has no guide (guide_gain)")
        self.guide = mode
        self.max_alpha = 1.0
        return True

    def guide_action(self, env: gym.Env, action: Any) -> np.ndarray:
        """The action the guide takes in the current state: :meth:`before_step` of a zero action at
        ``alpha = guide_gain``, clipped to ``env``'s action space (it advances the assist's stage, as a
        step does; :attr:`applied` is then the guide's nudge). Call it once per step."""
        space: Any = env.action_space  # a Box: only an assist that acts through the action has a guide
        zero = np.zeros(np.shape(action), dtype=space.dtype)
        out = self.before_step(env, zero, float(self.guide_gain or 0.0))
        return np.clip(np.asarray(out, np.float64), space.low, space.high).astype(space.dtype)

    @classmethod
    def stages_for(cls, **kwargs: Any) -> tuple[str, ...]:
        """The stages this assist moves through when built with ``kwargs`` (:attr:`stages` unless a
        reading has none of its own, e.g. FetchPush's ``mode="force"``)."""
        return cls.stages

    def __init__(self) -> None:
        self.applied = np.zeros(self.dim, dtype=np.float64)

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        """Called after every reset with the unwrapped environment and the first observation."""
        self.applied = np.zeros(self.dim, dtype=np.float64)

    def before_step(self, env: gym.Env, action: Any, alpha: float) -> Any:
        """Called before every step; returns the action the environment receives."""
        return action

    def after_step(self, env: gym.Env, obs: Any, info: dict) -> None:
        """Called after every step with the observation the environment returned."""

    def info(self) -> dict:
        """Extra ``info`` entries of the assist after a reset or step (e.g. FetchPush's ``"stage"``)."""
        return {}


class ActionAssist(Assist):
    """An assist that adds ``alpha * (goal - position)`` to some dimensions of the action.

    This is Eq. 6-7 of the paper, written once for any environment whose action moves a point toward
    a goal. A subclass names the goal and the current position (both read from the latest
    observation, or from the unwrapped environment), and :attr:`action_dims`, the action dimensions
    the nudge is added to (one per coordinate of the goal). The nudge is composed *before* the
    environment's own clipping and scaling, so the environment treats it like any other action.

    Example: a user-defined assist for PointMaze, pushing the ball's force toward the goal

    >>> import numpy as np
    >>> class PointMazeAssist(ActionAssist):
    ...     action_dims = (0, 1)
    ...     def goal(self, env, obs):
    ...         return obs["desired_goal"]
    ...     def position(self, env, obs):
    ...         return obs["achieved_goal"]

    ``examples/point_maze_assist.py`` registers it with :func:`~assistrl.assist.core.register_assist`.
    """

    #: the action dimensions that receive the nudge, one per coordinate of the goal
    action_dims: Sequence[int] = ()
    #: the guide's gain under ``mode="jumpstart"`` or ``"blend"`` (:data:`GUIDE_MODES`): the guide's action
    #: is ``clip(10 (goal - position))`` on :attr:`action_dims`; docs/assist.md measures FetchReach's guide
    guide_gain: float | None = 10.0

    def __init__(self, mode: str = "additive") -> None:
        self.dim = len(self.action_dims)
        super().__init__()
        if mode != "additive" and not self._set_guide(mode):
            raise ValueError(f"mode = {mode!r} is not allowed: must be one of additive, {', '.join(GUIDE_MODES)}")
        self.mode = mode
        self._obs: Any = None

    def goal(self, env: gym.Env, obs: Any) -> np.ndarray:
        """The goal point, in the same coordinates as :meth:`position`."""
        raise NotImplementedError

    def position(self, env: gym.Env, obs: Any) -> np.ndarray:
        """The agent's current point."""
        raise NotImplementedError

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        super().reset(env, obs, info)
        self._obs = obs

    def before_step(self, env: gym.Env, action: Any, alpha: float) -> Any:
        if alpha == 0.0:
            self.applied = np.zeros(self.dim, dtype=np.float64)
            return action
        goal = np.asarray(self.goal(env, self._obs), np.float64)
        nudge = alpha * (goal - np.asarray(self.position(env, self._obs), np.float64))
        out = np.array(action, dtype=np.float64, copy=True)
        out[list(self.action_dims)] += nudge
        self.applied = nudge
        dtype = getattr(env.action_space, "dtype", None)
        return out.astype(dtype) if dtype is not None else out

    def after_step(self, env: gym.Env, obs: Any, info: dict) -> None:
        self._obs = obs
