"""FetchPickAndPlace assist: the paper's Eq. 6-7 carried from reaching a point to picking up a block.

FetchReach's assist nudges the gripper toward the goal. Picking and placing needs four things in
order: the gripper must get above the block, come down to it with its fingers open, close them on the
block, then carry the grasped block to the goal, which half of the episodes put in the air (up to
0.45 m above the table). The assist's reading is ``mode="waypoint"`` (``"jumpstart"`` and ``"blend"``
make the same staged controller a guide, :data:`~assistrl.assist.base.GUIDE_MODES`): the nudge

    alpha * (w - x_grip)        on the action's position deltas (dx, dy, dz), and
    alpha * (f - f_grip)        on the finger command (action dimension 3),

is added to the action *before* the environment's clip to [-1, 1] (and its scaling of the deltas by
0.05), exactly as FetchReach's assist, with a waypoint ``w`` and a finger opening ``f`` that move
through four stages. ``x_grip`` is the gripper (``observation[0:3]``), ``b`` the block's centre
(``achieved_goal``), ``g`` the goal (``desired_goal``), ``f_grip`` the mean opening of the two
fingers (``observation[9:11]``, each 0 closed to 0.05 m open) and ``H = over_height`` (default 0.08 m):

===========  ==========================  ==========  ================================================
stage        waypoint ``w``              ``f``       leaves for
===========  ==========================  ==========  ================================================
0 ``over``   ``(b_x, b_y, b_z + H)``     ``F_OPEN``  1 when ``|(x_grip - b)_xy| < TOL`` and
                                                     ``f_grip >= F_READY``
1 ``down``   ``b``                       ``F_OPEN``  2 when ``|x_grip - b| < TOL``; 0 when
                                                     ``|(x_grip - b)_xy| > 2 TOL``
2 ``close``  ``b``                       0           3 when ``f_grip <= F_HELD`` and the fingers have
                                                     stopped (``|finger speed| < F_STILL``); 0 when
                                                     ``|x_grip - b| > 2 TOL`` or ``f_grip < F_EMPTY``
3 ``carry``  ``x_grip + (g - b)``        0           0 when the block is dropped:
                                                     ``|x_grip - b| > DROP`` or ``f_grip < F_EMPTY``
===========  ==========================  ==========  ================================================

so in the carry stage the position nudge is ``alpha * (g - b)``: the gripper moves the block's centre
onto the goal and holds it there. The constants: ``F_OPEN = 0.05`` m (the finger joints' upper limit),
``F_READY = 0.04`` m (open enough to pass either side of the 0.05 m block), ``F_HELD = 0.03`` m (the
block's half-width 0.025 m plus a margin: the fingers rest on the block), ``F_EMPTY = 0.01`` m (the
fingers closed past the block: nothing is between them), ``F_STILL = 0.001`` m per step,
``TOL = 0.01`` m and ``DROP = 0.03`` m. The fingertips reach 0.0185 m below the gripper point, so
``over_height`` below 0.05 m would bring them onto the block's top (0.025 m above its centre):
``0.05 <= over_height <= 0.25`` is accepted. The finger opens in the ``over`` and ``down`` stages too
because the fingers start closed (and a dropped block leaves them closed): without it the gripper
would come down on the block with closed fingers.

The stage is computed at every step from the latest observation, whatever alpha is (at ``alpha = 0``
it only reports where the assist would lead). The reward (sparse ``FetchPickAndPlace-v4`` or dense
``FetchPickAndPlaceDense-v4``) and ``info["is_success"]`` are the environment's own.
``info["assist"]`` is the nudge (4: dx, dy, dz, finger); ``info["stage"]`` the stage (0-3).
``alpha = 0`` changes nothing: the same seed and actions give bit-identical trajectories to
gymnasium-robotics.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from .base import GUIDE_MODES, Assist

__all__ = ["FetchPickAndPlaceAssist", "OVER_HEIGHT_RANGE", "PICK_MODES", "STAGES"]

#: the readings of the FetchPickAndPlace assist (``mode=...``): the additive staged nudge and the staged
#: controller as a guide (:data:`~assistrl.assist.base.GUIDE_MODES`)
PICK_MODES = ("waypoint", *GUIDE_MODES)
#: the stages, in order (``info["stage"]`` is the index)
STAGES = ("over", "down", "close", "carry")
#: the accepted ``over_height`` (m above the block's centre), inclusive
OVER_HEIGHT_RANGE = (0.05, 0.25)

OVER_HEIGHT = 0.08
TOL = 0.01
DROP = 0.03
F_OPEN = 0.05
F_READY = 0.04
F_HELD = 0.03
F_EMPTY = 0.01
F_STILL = 0.001


class FetchPickAndPlaceAssist(Assist):
    """Assist for ``FetchPickAndPlace-v4`` and ``FetchPickAndPlaceDense-v4`` (see the module docstring).

    :param mode: ``"waypoint"`` (default: the staged nudge added to the action), or ``"jumpstart"`` or
        ``"blend"``: the staged controller as a guide, at :attr:`guide_gain`, with alpha its share in [0, 1]
    :param over_height: the height of stage 0's waypoint above the block's centre, in m,
        ``0.05 <= over_height <= 0.25`` (default 0.08)

    >>> import assistrl, numpy as np
    >>> env = assistrl.make("FetchPickAndPlace-v4", alpha=10.0)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    >>> info["stage"], info["assist"].shape
    (0, (4,))
    """

    dim = 4
    stages = STAGES
    #: at alpha = 20 the position nudge closes the whole gap in one step (0.05 m per unit action);
    #: beyond it, it overshoots
    max_alpha = 20.0
    #: the guide's gain: alone, the staged controller succeeds in 1.00 of 100 episodes at gains 5, 6, 8 and
    #: 10 (docs/assist.md, "Guide modes", ``python docs/measure_assist.py``); 10, as FetchPush's
    guide_gain = 10.0

    def __init__(self, mode: str = "waypoint", over_height: float = OVER_HEIGHT) -> None:
        super().__init__()
        if mode not in PICK_MODES:
            raise ValueError(f"mode must be one of {PICK_MODES}, got {mode!r}")
        if self._set_guide(mode):
            mode = "waypoint"  # the guide is the staged controller
        low, high = OVER_HEIGHT_RANGE
        if (isinstance(over_height, bool) or not isinstance(over_height, (int, float))
                or not math.isfinite(over_height) or not low <= over_height <= high):
            raise ValueError(f"over_height = {over_height!r} is not allowed: must be a number in [{low}, {high}] (m)")
        self.mode = mode
        self.over_height = float(over_height)
        self.stage = 0
        self._obs: Any = None

    # -- geometry ------------------------------------------------------------------------------------
    @staticmethod
    def _points(obs: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """Gripper, block, goal, the fingers' mean opening and its change over the last step."""
        o = np.asarray(obs["observation"], np.float64)
        grip, fingers = o[:3], o[9:11]
        block = np.asarray(obs["achieved_goal"], np.float64)
        goal = np.asarray(obs["desired_goal"], np.float64)
        return grip, block, goal, float(np.mean(fingers)), float(np.mean(o[-2:]))

    def _advance(self, grip: np.ndarray, block: np.ndarray, goal: np.ndarray, opening: float,
                 speed: float) -> tuple[np.ndarray, float]:
        """Update :attr:`stage` from the latest observation and return the stage's waypoint and finger
        opening."""
        xy = float(np.hypot(*(grip - block)[:2]))
        dist = float(np.linalg.norm(grip - block))
        if self.stage == 3 and (dist > DROP or opening < F_EMPTY):
            self.stage = 0
        if self.stage == 2 and (dist > 2 * TOL or opening < F_EMPTY):
            self.stage = 0
        if self.stage == 1 and xy > 2 * TOL:
            self.stage = 0
        if self.stage == 0 and xy < TOL and opening >= F_READY:
            self.stage = 1
        if self.stage == 1 and dist < TOL:
            self.stage = 2
        if self.stage == 2 and opening <= F_HELD and abs(speed) < F_STILL:
            self.stage = 3
        if self.stage == 0:
            return np.array([block[0], block[1], block[2] + self.over_height]), F_OPEN
        if self.stage == 1:
            return block.copy(), F_OPEN
        if self.stage == 2:
            return block.copy(), 0.0
        return grip + (goal - block), 0.0

    # -- hooks ---------------------------------------------------------------------------------------
    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        super().reset(env, obs, info)
        self._obs = obs
        self.stage = 0
        self._advance(*self._points(obs))

    def before_step(self, env: gym.Env, action: Any, alpha: float) -> Any:
        grip, block, goal, opening, speed = self._points(self._obs)
        target, fingers = self._advance(grip, block, goal, opening, speed)
        if alpha == 0.0:
            self.applied = np.zeros(4, dtype=np.float64)
            return action
        nudge = alpha * np.r_[target - grip, fingers - opening]
        out = np.array(action, dtype=np.float64, copy=True)
        out[:4] += nudge
        self.applied = nudge
        return out.astype(env.action_space.dtype)

    def after_step(self, env: gym.Env, obs: Any, info: dict[str, Any]) -> None:
        self._obs = obs

    def info(self) -> dict[str, Any]:
        return {"stage": int(self.stage)}
