"""The Gymnasium wrapper of an assisted environment: :class:`AssistWrapper` owns ``alpha`` and reports it
in ``info`` (:class:`GoalAssistWrapper` for a goal-based environment: it also exposes the goal interface).

Design note: the assist (:class:`~assistrl.assist.base.Assist`) is an object separate from the wrapper
(instead of one wrapper subclass per environment) so that a user adds an environment by writing the
three facts that define an assist (goal, current position, how the nudge is applied) without touching
wrapper plumbing, and so that the wrapper's contract (alpha validation, ``info`` keys, vector-env
``set_attr``) is identical everywhere.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ..validation import check_alpha
from .base import GUIDE_RESTARTS, Assist, handover_step

__all__ = ["AssistWrapper", "GoalAssistWrapper"]


class AssistWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Gives an environment an assist whose strength ``alpha`` can change between steps.

    ``alpha`` is a property: read it, set it between steps (a schedule or PBT does), or set it on a
    vector environment with ``envs.set_attr("alpha", values)``. Every ``info`` carries
    ``info["alpha"]`` (the level in force for that step) and ``info["assist"]`` (the assist vector
    applied during that step; zeros after a reset and whenever ``alpha = 0``).

    >>> import assistrl
    >>> env = assistrl.make("LunarLander-v3", alpha=0.1)
    >>> obs, info = env.reset(seed=0)
    >>> info["alpha"], info["assist"].shape
    (0.1, (2,))
    >>> env.alpha = 0.0          # e.g. for evaluation
    >>> env.alpha = -1.0
    Traceback (most recent call last):
    ...
    assistrl.validation.SpecError: alpha = -1.0 is not allowed: must be a finite number >= 0

    Under ``mode="jumpstart"`` the hand-over step is fixed for the episode by the alpha in force at its
    first step (at its reset when the guide's steps are hidden), so a schedule that changes alpha between
    iterations governs the episodes that begin after the change and never takes over one mid-way. Every
    step's ``info["handover_solved"]`` says whether the task was already solved when the guide handed
    over (``is_success`` at its last step; False before the hand-over, without a guide, or at alpha 0),
    so that a learner is credited only with the episodes it had left to solve.

    :param env: the environment to assist
    :param assist: what alpha does to this environment (an :class:`~assistrl.assist.base.Assist`)
    :param alpha: the initial assist level, a finite number ``>= 0``
    :param guide_horizon: under ``mode="jumpstart"``, the guide's horizon H that a share counts steps of:
        the guide acts for ``ceil(alpha * H)`` steps; an integer in ``[1, T]``, default the time limit T
    """

    def __init__(self, env: gym.Env, assist: Assist, alpha: float = 0.0, guide_horizon: int | None = None):
        gym.utils.RecordConstructorArgs.__init__(self, assist=assist, alpha=alpha, guide_horizon=guide_horizon)
        gym.Wrapper.__init__(self, env)
        if not isinstance(assist, Assist):
            raise TypeError(f"assist must be an assistrl.Assist instance, got {type(assist).__name__}")
        self.assist = assist
        self._alpha = check_alpha(alpha, maximum=assist.max_alpha)
        # the innermost environment, found once per wrapped env: gymnasium's ``unwrapped`` walks the wrapper
        # chain on every read, and the hooks get it twice a step
        self._wrapped, self._base = env, env.unwrapped
        space: Any = env.action_space
        # an assist that acts through the action (it has a guide) reports the action the environment acted on,
        # info["executed_action"]; under any other the environment acts on the learner's action itself
        box = isinstance(space, gym.spaces.Box)
        self._reports_action = box and assist.guide_gain is not None
        self._low: Any = space.low if box else None
        self._high: Any = space.high if box else None
        #: steps since the last reset (the guide modes count them: a jump-start hands over at a step)
        self.t = 0
        #: ``hide_guide`` (set by a learner that must not see the guide's steps, PPO): under ``mode="jumpstart"``
        #: the guide's steps run inside :meth:`reset`, which returns the state at the handover; the time limit
        #: still counts them, and the handover is at most the step before the limit
        self.hide_guide = False
        #: the episodes' time limit (the spec's ``max_episode_steps``), which a jump-start's hand-over is a share of
        self._limit: int | None = self._time_limit()
        if assist.guide == "jumpstart" and self._limit is None:
            raise ValueError("mode = 'jumpstart' needs the environment's time limit (its spec's max_episode_steps; "
                             "pass max_episode_steps)")
        #: the guide's horizon H, which a jump-start share counts steps of (``guide_horizon``; default T)
        self.guide_horizon: int | None = _check_horizon(guide_horizon, assist, self._limit)
        # the running episode's hand-over step (fixed at its first step) and whether it found the task solved
        self._handover = 0
        self._solved_at_handover = False

    def _time_limit(self) -> int | None:
        spec = getattr(self.env, "spec", None)
        limit = getattr(spec, "max_episode_steps", None)
        return None if limit is None else int(limit)

    @property
    def alpha(self) -> float:
        """The assist level: a finite number ``>= 0``; ``0`` is the original environment."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        self._alpha = check_alpha(value, maximum=self.assist.max_alpha)

    def _unwrapped(self) -> gym.Env:
        """``self.env.unwrapped``, looked up again only when ``self.env`` was replaced."""
        if self.env is not self._wrapped:
            self._wrapped, self._base = self.env, self.env.unwrapped
        return self._base

    def _annotate(self, info: dict, alpha: float | None = None) -> dict:
        """``info`` with ``alpha`` (the level in force for the step; default the current one), ``assist``
        and the assist's own entries."""
        alpha = self._alpha if alpha is None else alpha
        info["alpha"] = alpha
        info["assist"] = np.array(self.assist.applied, dtype=np.float64)
        extra = self.assist.info()
        if extra:
            info.update(extra)
            info["alpha"] = alpha  # the level in force, whatever the assist reports
        if self.assist.guide == "jumpstart":
            info["handover_solved"] = self._solved_at_handover
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.assist.reset(self._unwrapped(), obs, info)
        self.t = 0
        self._handover, self._solved_at_handover = 0, False
        if self.hide_guide and self.assist.guide == "jumpstart" and self._alpha > 0.0:
            return self._hidden_guide(obs, info)
        return obs, self._annotate(info)

    def _hidden_guide(self, obs: Any, info: dict):
        """The guide's steps of a hidden jump-start, inside :meth:`reset`: the guide alone acts (its nudge is
        the assist's) up to the hand-over, at most the step before the limit; the learner starts from the
        state there. An episode the guide ends before the hand-over is started afresh and the guide acts
        again, at most :data:`~assistrl.assist.base.GUIDE_RESTARTS` times, after which the learner takes the fresh
        episode from its first step: a learner never steps an ended episode. The returned ``info`` says what the learner
        did not see: ``hidden_steps`` and ``hidden_return`` (the guide's steps and rewards of this episode),
        ``guide_episodes`` (``(return, length, success)`` of each episode the guide ended) and
        ``handover_solved``."""
        assist, base = self.assist, self._unwrapped()
        limit = self._limit or 1
        handover = min(handover_step(self._alpha, self.guide_horizon or limit), limit - 1)
        space: Any = self.action_space
        zero = np.zeros(space.shape, space.dtype)
        ended: list[tuple[float, int, float]] = []
        steps, ret = 0, 0.0
        for attempt in range(GUIDE_RESTARTS + 1):
            if attempt == GUIDE_RESTARTS:  # the guide ended every try: the learner takes this one from step 0
                handover = 0
            steps, ret, finished = 0, 0.0, False
            for _ in range(handover):
                obs, r, terminated, truncated, info = self.env.step(assist.guide_action(base, zero))
                assist.after_step(base, obs, info)
                steps, ret = steps + 1, ret + float(r)
                if terminated or truncated:
                    finished = True
                    break
            if not finished:
                break
            s = info.get("is_success")
            ended.append((ret, steps, float(s) if s is not None else float("nan")))
            obs, info = self.env.reset()
            assist.reset(base, obs, info)
        self.t, self._handover = steps, steps
        self._solved_at_handover = steps > 0 and bool(info.get("is_success", False))
        info = self._annotate(info)
        info.update(hidden_steps=steps, hidden_return=ret, guide_episodes=ended)
        return obs, info

    def step(self, action):
        alpha, assist, base = self._alpha, self.assist, self._unwrapped()
        if assist.guide is not None:
            return self._guided_step(action, alpha, assist, base)
        action = assist.before_step(base, action, alpha)
        obs, reward, terminated, truncated, info = self.env.step(action)
        assist.after_step(base, obs, info)
        self.t += 1
        info = self._annotate(info, alpha)
        if self._reports_action:  # what the environment acts on: the assisted action after its clip
            info["executed_action"] = np.clip(np.asarray(action, np.float64), self._low, self._high)
        # a Python float, as Gymnasium's API and SB3's check_env ask (Gymnasium-Robotics returns float32)
        return obs, float(reward), terminated, truncated, info

    def _guided_step(self, action: Any, alpha: float, assist: Assist, base: gym.Env):
        """A step under a guide mode (:data:`~assistrl.assist.base.GUIDE_MODES`); at ``alpha = 0`` the environment
        receives ``action`` itself."""
        guide = assist.guide_action(base, action)
        nudge = np.array(assist.applied, dtype=np.float64)
        if assist.guide == "blend" and alpha == 0.0:
            guided, executed, share = False, action, 0.0
        elif assist.guide == "jumpstart":
            if self.t == 0:  # the hand-over is fixed for the episode by the alpha in force at its first step
                self._handover = handover_step(alpha, self.guide_horizon or self._limit or 0)
            guided = self.t < self._handover
            executed, share = (guide, 1.0) if guided else (action, 0.0)
        else:
            guided, share = True, alpha
            executed = ((1.0 - alpha) * np.asarray(action, np.float64)
                        + alpha * np.asarray(guide, np.float64)).astype(self.action_space.dtype)
        assist.applied = share * nudge
        obs, reward, terminated, truncated, info = self.env.step(executed)
        assist.after_step(base, obs, info)
        self.t += 1
        if guided and assist.guide == "jumpstart" and (self.t == self._handover or terminated or truncated):
            self._solved_at_handover = bool(info.get("is_success", False))  # the task as the guide hands it over
        info = self._annotate(info, alpha)
        info["guide_action"] = np.asarray(guide, np.float64)
        info["executed_action"] = np.clip(np.asarray(executed, np.float64), self._low, self._high)
        info["guided"] = bool(guided)
        return obs, float(reward), terminated, truncated, info


def _check_horizon(value: Any, assist: Assist, limit: int | None) -> int | None:
    """``guide_horizon`` as an integer in ``[1, T]`` (None: the time limit T), or one ``ValueError`` line
    naming it; only a jump-start guide has a horizon."""
    guide = assist.guide
    if value is None:
        return limit if guide == "jumpstart" else None
    if guide != "jumpstart":
        mode = guide or getattr(assist, "mode", None)
        raise ValueError(f"guide_horizon = {value!r} is not allowed: only mode = 'jumpstart' has a guide horizon "
                         f"(this assist's mode is {mode!r})" if mode else
                         f"guide_horizon = {value!r} is not allowed: only mode = 'jumpstart' has a guide horizon")
    top = limit or 0
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= int(value) <= top:
        raise ValueError(f"guide_horizon = {value!r} is not allowed: must be an integer in [1, {top}] (steps of the "
                         f"time limit T = {top})")
    return int(value)


class GoalAssistWrapper(AssistWrapper):
    """An :class:`AssistWrapper` around a goal-based environment (Gymnasium-Robotics' ``GoalEnv``: Dict
    observations with ``achieved_goal`` and ``desired_goal``, and ``compute_reward``).

    The goal interface is the wrapped environment's own: :meth:`compute_reward`,
    :meth:`compute_terminated` and :meth:`compute_truncated` delegate to ``env.unwrapped``, so that
    tools which relabel goals (Stable-Baselines3's ``HerReplayBuffer``, its ``check_env``) see the
    environment's reward. The assist changes the actions only, never how a goal is scored.
    :func:`~assistrl.assist.core.make` returns one when the environment has ``compute_reward``.
    """

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """The reward of reaching ``achieved_goal`` when ``desired_goal`` is asked (batched or not)."""
        return self._unwrapped().compute_reward(achieved_goal, desired_goal, info)  # type: ignore[attr-defined]

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Whether the episode ends there (the environment's rule)."""
        return self._unwrapped().compute_terminated(achieved_goal, desired_goal, info)  # type: ignore[attr-defined]

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Whether the episode is cut there (the environment's rule)."""
        return self._unwrapped().compute_truncated(achieved_goal, desired_goal, info)  # type: ignore[attr-defined]


def _wrapper_for(env: gym.Env) -> type[AssistWrapper]:
    """:class:`GoalAssistWrapper` for an environment with the goal interface, else :class:`AssistWrapper`."""
    base = env.unwrapped
    goal = all(callable(getattr(base, name, None))
               for name in ("compute_reward", "compute_terminated", "compute_truncated"))
    return GoalAssistWrapper if goal else AssistWrapper
