"""FetchPush assists: the paper's Eq. 6-7 carried from reaching a point to pushing a block.

FetchReach's assist nudges the gripper toward the goal. Pushing needs two things in order: the gripper
must get behind the block without knocking it, then push it onto the goal. Two readings, chosen with
``mode``:

``mode="waypoint"`` (default)
    The nudge ``alpha * (w - x_grip)`` is added to the action's position deltas (dx, dy, dz) *before*
    the environment's clip to [-1, 1] and its scaling by 0.05, exactly as FetchReach's assist, with a
    waypoint ``w`` that moves through four stages. With ``b`` the block's centre, ``g`` the goal,
    ``d = (g - b)_xy / |(g - b)_xy|`` the horizontal push direction (x and y; z = 0), and the pre-push
    point ``p = b - R_PRE * d`` (at the block's height):

    ===========  ==============================  ===============================================
    stage        waypoint ``w``                  leaves for the next stage when
    ===========  ==============================  ===============================================
    0 ``lift``   ``(x_grip, y_grip, b_z + LIFT)``  ``z_grip >= b_z + LIFT - TOL``
    1 ``over``   ``(p_x, p_y, b_z + LIFT)``      ``|(x_grip - p)_xy| < TOL``
    2 ``down``   ``p``                           ``|x_grip - p| < TOL``  (back to 0 if
                                                 ``|(x_grip - p)_xy| > 2 TOL``)
    3 ``push``   ``g - R_PUSH * d`` (at b_z)     back to 0 when the gripper leaves the push
                                                 corridor: ``|lateral offset| > 2 TOL`` or
                                                 ``(b - x_grip) . d < 0``
    ===========  ==============================  ===============================================

    with ``LIFT = 0.08`` m (travel height above the block's centre: clears its top at 0.025 m),
    ``R_PRE = 0.06`` m (behind the block: its half-width 0.025 m plus the finger and a margin),
    ``R_PUSH = 0.03`` m (the gripper stops where the block's centre, one contact distance ahead, is on
    the goal) and ``TOL = 0.015`` m. The stage is computed at every step from the latest observation,
    whatever alpha is (at ``alpha = 0`` it only reports where the assist would lead).

``mode="jumpstart"`` and ``mode="blend"``
    The waypoint controller as a guide (:data:`~assistrl.assist.base.GUIDE_MODES`, docs/assist.md): its
    action is the waypoint nudge on a zero action at :attr:`FetchPushAssist.guide_gain` (10), and alpha
    is its share in [0, 1]. One thing the guide adds to the waypoint controller: once the block is on the
    goal (within ``AT_GOAL`` = 0.04 m) it retreats, to ``R_RETREAT`` = 0.15 m from the block on the
    gripper's side and ``LIFT`` above it, so that a learner who takes over then does not knock the block
    off (against a policy of random signs after a hand-over at alpha 0.9 it keeps 1.00 of 20 episodes
    at the goal, 0.75 without it; docs/assist.md).

``mode="force"``
    A force on the block toward the goal, a critically damped spring of stiffness proportional to
    alpha:

        F_xy = alpha * m |g_z| * (g - b)_xy / L  -  2 m sqrt(alpha |g_z| / L) * v_xy,   F_z = 0,

    with ``m`` the block's mass, ``v`` its velocity and ``L = FORCE_LENGTH = 0.5`` m: at ``alpha = 1`` a
    block 0.5 m from the goal is pulled with its own weight. (Without the damping term the block
    overshoots and swings around the goal; with ``L`` below about 0.3 m the step's 0.04 s make the
    spring unstable at the top of the alpha range.) The force is set in MuJoCo's ``xfrc_applied`` of
    the block's body for the step (all its substeps) and taken off after. The gripper gets
    FetchReach's nudge toward the block, aimed at the pre-push point behind it,
    ``alpha * (p - x_grip)``, so that it follows the block instead of ramming it.

The reward (sparse ``FetchPush-v4`` or dense ``FetchPushDense-v4``) and ``info["is_success"]`` are the
environment's own. ``info["assist"]`` is the gripper nudge (3); ``info["stage"]`` the waypoint stage
(0-3; in force mode always 3, the push); ``info["block_force"]`` in force mode the force on the block
(N, 3). ``alpha = 0`` changes nothing in either mode: the same seed and actions give bit-identical
trajectories to gymnasium-robotics.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .base import GUIDE_MODES, Assist

__all__ = ["FetchPushAssist", "PUSH_MODES", "STAGES"]

#: the readings of the FetchPush assist (``mode=...``): the two additive ones and the waypoint controller as a
#: guide (:data:`~assistrl.assist.base.GUIDE_MODES`)
PUSH_MODES = ("waypoint", "force", *GUIDE_MODES)
#: the waypoint stages, in order (``info["stage"]`` is the index)
STAGES = ("lift", "over", "down", "push")

LIFT = 0.08
#: the guide's retreat (guide modes only): once the block is within ``AT_GOAL`` of the goal (the
#: environment's success distance, 0.05 m, less a margin) the guide draws the gripper away from the block,
#: to ``R_RETREAT`` from it horizontally on the gripper's side and ``LIFT`` above it, so that the
#: learner's first steps after a hand-over do not knock a pushed block off its goal
AT_GOAL = 0.04
R_RETREAT = 0.15
R_PRE = 0.06
R_PUSH = 0.03
TOL = 0.015
FORCE_LENGTH = 0.5


class FetchPushAssist(Assist):
    """Assist for ``FetchPush-v4`` and ``FetchPushDense-v4`` (see the module docstring).

    :param mode: ``"waypoint"`` (default) or ``"force"``

    >>> import assistrl, numpy as np
    >>> env = assistrl.make("FetchPush-v4", alpha=10.0)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    >>> info["stage"], info["assist"].shape
    (0, (3,))
    """

    dim = 3
    stages = STAGES
    #: at alpha = 20 the waypoint nudge closes the whole gap in one step (0.05 m per unit action);
    #: beyond it, it overshoots
    max_alpha = 20.0
    #: the guide (``mode="jumpstart"`` or ``"blend"``) is the waypoint controller at this gain: alone, it
    #: succeeds in 0.87 / 0.92 / 0.98 / 0.99 of 100 episodes at gains 5 / 6 / 8 / 10 (docs/assist.md, "Guide
    #: modes", ``python docs/measure_assist.py``)
    guide_gain = 10.0

    @classmethod
    def stages_for(cls, mode: str = "waypoint", **kwargs: Any) -> tuple[str, ...]:
        """The waypoint's stages (also the guide's); none for ``mode="force"``, whose ``info["stage"]`` is
        always 3."""
        return () if mode == "force" else STAGES

    def __init__(self, mode: str = "waypoint") -> None:
        super().__init__()
        if mode not in PUSH_MODES:
            raise ValueError(f"mode must be one of {PUSH_MODES}, got {mode!r}")
        if self._set_guide(mode):
            mode = "waypoint"  # the guide is the waypoint controller
        self.mode = mode
        self.stage = 0
        self._obs: Any = None
        self._body: int | None = None
        self._dof: int | None = None
        self.block_force = np.zeros(3, dtype=np.float64)

    # -- geometry ------------------------------------------------------------------------------------
    @staticmethod
    def _points(obs: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        grip = np.asarray(obs["observation"][:3], np.float64)
        block = np.asarray(obs["achieved_goal"], np.float64)
        goal = np.asarray(obs["desired_goal"], np.float64)
        return grip, block, goal

    @staticmethod
    def _direction(block: np.ndarray, goal: np.ndarray) -> np.ndarray:
        d = np.zeros(3)
        d[:2] = goal[:2] - block[:2]
        n = float(np.hypot(d[0], d[1]))
        return d / n if n > 1e-9 else d

    def _advance(self, grip: np.ndarray, block: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Update :attr:`stage` from the gripper's place and return the stage's waypoint."""
        d = self._direction(block, goal)
        pre = block - R_PRE * d
        travel = block[2] + LIFT
        if self.stage == 3:
            rel = block - grip
            lateral = rel[:2] - float(rel[:2] @ d[:2]) * d[:2]
            if float(np.hypot(*lateral)) > 2 * TOL or float(rel @ d) < 0:
                self.stage = 0
        if self.stage == 2 and float(np.hypot(*(grip - pre)[:2])) > 2 * TOL:
            self.stage = 0
        if self.stage == 0 and grip[2] >= travel - TOL:
            self.stage = 1
        if self.stage == 1 and float(np.hypot(*(grip - pre)[:2])) < TOL:
            self.stage = 2
        if self.stage == 2 and float(np.linalg.norm(grip - pre)) < TOL:
            self.stage = 3
        if self.stage == 0:
            return np.array([grip[0], grip[1], travel])
        if self.stage == 1:
            return np.array([pre[0], pre[1], travel])
        if self.stage == 2:
            return pre
        w = goal - R_PUSH * d
        w[2] = block[2]
        return w

    # -- hooks ---------------------------------------------------------------------------------------
    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        super().reset(env, obs, info)
        self._obs = obs
        self.stage = 0 if self.mode == "waypoint" else 3
        self.block_force = np.zeros(3, dtype=np.float64)
        if self.mode == "waypoint":
            self._advance(*self._points(obs))

    def before_step(self, env: gym.Env, action: Any, alpha: float) -> Any:
        grip, block, goal = self._points(self._obs)
        if self.mode == "waypoint":
            target = self._advance(grip, block, goal)
            if self.guide is not None and float(np.linalg.norm(block - goal)) < AT_GOAL:
                target = block - R_RETREAT * self._direction(grip, block)
                target[2] = block[2] + LIFT
        else:
            target = block - R_PRE * self._direction(block, goal)
        self.block_force = np.zeros(3, dtype=np.float64)
        if alpha == 0.0:
            self.applied = np.zeros(3, dtype=np.float64)
            return action
        nudge = alpha * (target - grip)
        out = np.array(action, dtype=np.float64, copy=True)
        out[:3] += nudge
        self.applied = nudge
        if self.mode == "force":
            self._push_block(env, alpha, block, goal)
        return out.astype(env.action_space.dtype)

    def _push_block(self, env: Any, alpha: float, block: np.ndarray, goal: np.ndarray) -> None:
        import mujoco

        model, data = env.model, env.data
        if self._body is None:
            self._body = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object0"))
        mass = float(model.body_mass[self._body])
        g = abs(float(model.opt.gravity[2]))
        if self._dof is None:
            jnt = int(model.body_jntadr[self._body])
            self._dof = int(model.jnt_dofadr[jnt])
        vel = np.asarray(data.qvel[self._dof:self._dof + 2], np.float64)
        force = np.zeros(3)
        force[:2] = (alpha * mass * g * (goal[:2] - block[:2]) / FORCE_LENGTH
                     - 2.0 * mass * np.sqrt(alpha * g / FORCE_LENGTH) * vel)
        data.xfrc_applied[self._body, :3] = force
        self.block_force = force

    def after_step(self, env: Any, obs: Any, info: dict[str, Any]) -> None:
        if self.mode == "force" and self._body is not None:
            env.data.xfrc_applied[self._body, :] = 0.0
        self._obs = obs

    def info(self) -> dict[str, Any]:
        extra: dict[str, Any] = {"stage": int(self.stage)}
        if self.mode == "force":
            extra["block_force"] = np.array(self.block_force)
        return extra
