"""The assist wrapper and the registry of assists.

An *assist* simplifies an environment's dynamics by nudging the agent toward a known goal; a single
number ``alpha >= 0`` scales the nudge, and ``alpha = 0`` leaves the environment exactly as it was.
This module holds the pieces every environment shares:

* :class:`Assist`, the interface one environment family implements (what alpha does to it);
* :class:`ActionAssist`, the common case where the nudge ``alpha * (goal - position)`` is added to
  some dimensions of the action before the environment sees it (FetchReach, Eq. 6-7);
* the guide modes (:data:`GUIDE_MODES`) of an assist that acts through the action: its controller, the
  *guide*, acts instead of nudging, for the first part of every episode (``"jumpstart"``) or blended
  with the learner's action (``"blend"``), with alpha its share in [0, 1];
* :class:`AssistWrapper`, the Gymnasium wrapper that owns ``alpha`` and reports it in ``info``
  (:class:`GoalAssistWrapper` for a goal-based environment: it also exposes the goal interface);
* :func:`register_assist` and :func:`make`, the public route to give an environment an assist, and
  :func:`env_facts`, what the rest of the package knows of each registered environment (the assist's
  options, the report's speed threshold, the memory of one instance, whether it is a goal environment),
  all given at registration.

Design note: the assist is an object separate from the wrapper (instead of one wrapper subclass per
environment) so that a user adds an environment by writing the three facts that define an assist
(goal, current position, how the nudge is applied) without touching wrapper plumbing, and so that the
wrapper's contract (alpha validation, ``info`` keys, vector-env ``set_attr``) is identical everywhere.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ..validation import check_alpha, is_real

__all__ = [
    "ActionAssist",
    "Assist",
    "AssistWrapper",
    "GoalAssistWrapper",
    "assisted_env_ids",
    "EnvFacts",
    "check_alpha",
    "env_facts",
    "max_alpha_of",
    "stages_of",
    "make",
    "register_assist",
    "unregister_assist",
]


def guide_mode_of(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> str | None:
    """The guide mode (one of :data:`GUIDE_MODES`) that ``env_kwargs`` gives the assist registered for
    ``env_id``, or None: its ``mode`` option is not a guide mode, or the assist has no guide
    (:attr:`Assist.guide_gain`), or takes no ``mode``.

    >>> guide_mode_of("FetchPush-v4", {"mode": "jumpstart"}), guide_mode_of("FetchPush-v4", {"mode": "force"})
    ('jumpstart', None)
    """
    facts = env_facts(env_id)
    mode = (env_kwargs or {}).get("mode")
    if mode not in GUIDE_MODES or "mode" not in facts.options:
        return None
    return mode if getattr(facts.assist, "guide_gain", None) is not None else None


def max_alpha_of(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> float:
    """The largest alpha the assist registered for ``env_id`` accepts (:attr:`Assist.max_alpha`); 1 under a
    guide mode (:func:`guide_mode_of`: alpha is then a share)."""
    if guide_mode_of(env_id, env_kwargs) is not None:
        return 1.0
    return float(getattr(env_facts(env_id).assist, "max_alpha", Assist.max_alpha))


def stages_of(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> tuple[str, ...]:
    """The names of the stages the assist registered for ``env_id`` moves through, reported in
    ``info["stage"]`` (:meth:`Assist.stages_for`, given the assist's own keyword arguments among
    ``env_kwargs``, e.g. ``mode``); empty for an assist without stages, a reading without them or an id
    without an assist.

    >>> stages_of("FetchPush-v4")
    ('lift', 'over', 'down', 'push')
    >>> stages_of("FetchPush-v4", {"mode": "force", "max_episode_steps": 50})
    ()
    >>> stages_of("LunarLander-v3")
    ()
    """
    env_id = _bare(env_id)
    if env_id not in _REGISTRY:
        return ()
    facts = _REGISTRY[env_id]
    factory = facts.assist
    kwargs = {k: v for k, v in (env_kwargs or {}).items() if k in facts.options}
    stages_for = getattr(factory, "stages_for", None)
    return tuple(stages_for(**kwargs)) if callable(stages_for) else tuple(getattr(factory, "stages", ()))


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
#: :meth:`AssistWrapper.reset` (each is started afresh, the guide acting again); after that many, the
#: learner takes the next fresh episode from its first step, so that a reset always ends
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

    ``examples/point_maze_assist.py`` registers it with :func:`register_assist`.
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
    :param assist: what alpha does to this environment (an :class:`Assist`)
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
        again, at most :data:`GUIDE_RESTARTS` times, after which the learner takes the fresh episode from its
        first step: a learner never steps an ended episode. The returned ``info`` says what the learner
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
        """A step under a guide mode (:data:`GUIDE_MODES`); at ``alpha = 0`` the environment receives
        ``action`` itself."""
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
    :func:`make` returns one when the environment has ``compute_reward``.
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


# ---------------------------------------------------------------------------------------------------
# Registry

@dataclass(frozen=True)
class EnvFacts:
    """What the package knows of one registered environment, all of it given to :func:`register_assist`.

    :param env_id: the Gymnasium id of the base environment
    :param assist: the factory of its :class:`Assist` (usually the subclass itself)
    :param make_env: builds the base environment from the keyword arguments that are not the assist's
    :param options: the keyword arguments of :func:`make` that go to the assist (``mode``, ...)
    :param threshold: the report's speed threshold, ``(column, value)``: the first iteration at which the
        top half's mean of ``column`` reaches ``value`` (``("eval_return", 100.0)`` for LunarLander); None:
        none is defined (the report says ``never``, and a goal environment's table uses success 0.5)
    :param memory_mb: resident memory of one instance, by which a spec that cannot fit is refused
    :param goal: a goal environment (Dict observations with ``achieved_goal`` and ``desired_goal``, a
        success flag): the report reads its success rates, PBT's evidence rule its final distances
    """

    env_id: str
    assist: Callable[..., Assist]
    make_env: Callable[..., gym.Env]
    options: tuple[str, ...] = ()
    threshold: tuple[str, float] | None = None
    memory_mb: float = 10.0
    goal: bool = False


#: env id -> its facts
_REGISTRY: dict[str, EnvFacts] = {}
#: the package's own environments and their assists' options (:func:`mark_builtins`)
_BUILTIN_ENVS: frozenset[str] = frozenset()
_BUILTIN_OPTIONS: frozenset[str] = frozenset()


def mark_builtins() -> None:
    """Record the environments registered so far as the package's own (``assistrl.assist`` calls it once,
    after registering them): on those, :func:`make` refuses an option of another built-in assist in one
    line."""
    global _BUILTIN_ENVS, _BUILTIN_OPTIONS
    _BUILTIN_ENVS = frozenset(_REGISTRY)
    _BUILTIN_OPTIONS = frozenset(o for f in _REGISTRY.values() for o in f.options)


def is_builtin_env(env_id: str) -> bool:
    """Whether ``env_id``'s assist is the package's own."""
    return _bare(env_id) in _BUILTIN_ENVS


def _bare(env_id: str) -> str:
    """``env_id`` without the ``assistrl/`` of its Gymnasium registration."""
    return env_id[len("assistrl/"):] if isinstance(env_id, str) and env_id.startswith("assistrl/") else env_id


def env_facts(env_id: str) -> EnvFacts:
    """The :class:`EnvFacts` of a registered environment (``assistrl/`` in front is accepted).

    >>> env_facts("LunarLander-v3").threshold, env_facts("FetchPush-v4").goal
    (('eval_return', 100.0), True)

    :raises ValueError: no assist is registered for ``env_id`` (one line naming the registered ids)
    """
    bare = _bare(env_id)
    if bare not in _REGISTRY:
        raise ValueError(f"no assist is registered for environment {env_id!r}; supported ids: "
                         f"{', '.join(assisted_env_ids())}. Use assistrl.register_assist to add one.")
    return _REGISTRY[bare]


def _keyword_options(assist: Callable[..., Assist]) -> tuple[str, ...]:
    """The named keyword parameters of ``assist`` (its options)."""
    try:
        params = inspect.signature(assist).parameters.values()
    except (TypeError, ValueError):  # a callable without a signature: no options
        return ()
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return tuple(p.name for p in params if p.kind in kinds and p.name != "self")


def _gym_make(env_id: str) -> Callable[..., gym.Env]:
    def build(**kwargs: Any) -> gym.Env:
        return gym.make(env_id, **kwargs)

    return build


def register_assist(
    env_id: str,
    assist: Callable[..., Assist],
    make_env: Callable[..., gym.Env] | None = None,
    *,
    overwrite: bool = False,
    options: Sequence[str] | None = None,
    threshold: tuple[str, float] | None = None,
    memory_mb: float = 10.0,
    goal: bool = False,
) -> None:
    """Give the environment ``env_id`` an assist, so that ``assistrl.make(env_id, alpha=...)`` works.

    This is the public route for a new environment: the built-in LunarLander and Fetch assists are
    registered through it too. It also registers ``"assistrl/<env_id>"`` with Gymnasium, so that
    ``gymnasium.make("assistrl/<env_id>", alpha=...)`` builds the assisted environment.

    :param env_id: the Gymnasium id of the base environment, e.g. ``"MountainCarContinuous-v0"``
    :param assist: a callable (usually an :class:`Assist` subclass) that takes the keyword arguments
        of ``make`` that belong to the assist (e.g. ``mode``) and returns an :class:`Assist`
    :param make_env: builds the base environment from the remaining keyword arguments;
        defaults to ``gymnasium.make(env_id, **kwargs)``
    :param overwrite: replace an existing registration instead of raising ``ValueError``
    :param options: the keyword arguments of :func:`make` that go to the assist (default: the named
        keyword parameters of ``assist``, e.g. ``mode``); the others go to ``make_env``
    :param threshold: the report's speed threshold ``(column, value)``, e.g. ``("eval_return", 200.0)``
        (:class:`EnvFacts`); None: none
    :param memory_mb: resident memory of one instance in MB (for the spec's memory check)
    :param goal: whether it is a goal environment (Dict observations with ``achieved_goal`` and
        ``desired_goal``, and a success flag)
    """
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env_id must be a non-empty string, got {env_id!r}")
    if env_id in _BUILTIN_ENVS:
        raise ValueError(f"env_id = {env_id!r} has a built-in assist, which cannot be replaced; register yours "
                         "for an id of its own (gymnasium.register one that builds the same environment)")
    if env_id in _REGISTRY and not overwrite:
        raise ValueError(f"an assist is already registered for {env_id!r}; pass overwrite=True to replace it")
    if not callable(assist):
        raise ValueError(f"assist = {assist!r} is not allowed: must be a callable (an Assist subclass) that "
                         "returns an Assist")
    if make_env is not None and not callable(make_env):
        raise ValueError(f"make_env = {make_env!r} is not allowed: must be a callable that builds the environment")
    if make_env is None and env_id not in gym.registry:
        raise ValueError(f"env_id = {env_id!r} is not allowed: Gymnasium has no environment of that id (import the "
                         "package that registers it first, or give make_env)")
    threshold = _check_threshold(threshold)
    if not (is_real(memory_mb) and math.isfinite(float(memory_mb)) and float(memory_mb) > 0):
        raise ValueError(f"memory_mb = {memory_mb!r} is not allowed: must be a finite number > 0 (MB)")
    names = _keyword_options(assist) if options is None else tuple(str(o) for o in options)
    if "alpha" in names:
        raise ValueError(f"the assist for {env_id!r} takes an option named 'alpha': alpha is the level make() sets "
                         "(AssistWrapper.alpha); name the option otherwise")
    _REGISTRY[env_id] = EnvFacts(env_id, assist, make_env or _gym_make(env_id), names, threshold,
                                 float(memory_mb), bool(goal))
    gym_id = f"assistrl/{env_id}"
    if gym_id in gym.registry:
        del gym.registry[gym_id]
    # entry_point: gymnasium's EnvCreator protocol takes keywords only; env_id comes in kwargs
    gym.register(id=gym_id, entry_point=_make_from_gymnasium, kwargs={"env_id": env_id},  # type: ignore[arg-type]
                 disable_env_checker=True, order_enforce=False)


def _check_threshold(threshold: Any) -> tuple[str, float] | None:
    """``threshold`` as ``(column, value)``, or one ``ValueError`` line naming it."""
    if threshold is None:
        return None
    ok = (isinstance(threshold, tuple) and len(threshold) == 2 and threshold[0] in ("eval_return", "eval_success")
          and is_real(threshold[1]) and math.isfinite(float(threshold[1])))
    if not ok:
        raise ValueError(f"threshold = {threshold!r} is not allowed: must be (column, value) with column "
                         "'eval_return' or 'eval_success' and a finite number value")
    return str(threshold[0]), float(threshold[1])


def unregister_assist(env_id: str) -> None:
    """Remove the assist registered for ``env_id`` (a test's or a plugin's) and its ``assistrl/<env_id>``
    Gymnasium id; nothing happens for an id without one. The built-in assists stay."""
    if env_id in _BUILTIN_ENVS:
        raise ValueError(f"env_id = {env_id!r} has a built-in assist and cannot be unregistered")
    if _REGISTRY.pop(env_id, None) is not None and f"assistrl/{env_id}" in gym.registry:
        del gym.registry[f"assistrl/{env_id}"]


def _make_from_gymnasium(env_id: str, **kwargs: Any) -> gym.Env:
    return make(env_id, **kwargs)


def assisted_env_ids() -> list[str]:
    """The environment ids that have an assist, sorted."""
    return sorted(_REGISTRY)


def make(env_id: str, alpha: float = 0.0, **env_kwargs: Any) -> AssistWrapper:
    """Build an assisted environment: the outer wrapper is an :class:`AssistWrapper`.

    :param env_id: an id from :func:`assisted_env_ids` (``"assistrl/"`` in front is accepted)
    :param alpha: the initial assist level (a finite number ``>= 0``)
    :param env_kwargs: passed to the environment, except the assist's own options (:attr:`EnvFacts.options`:
        ``mode`` and ``clamp_compensation`` for LunarLander, ``mode`` for FetchPush, ``mode`` and
        ``over_height`` for FetchPickAndPlace) and ``guide_horizon``, the wrapper's (:class:`AssistWrapper`)

    >>> import assistrl
    >>> env = assistrl.make("LunarLander-v3", alpha=0.01, continuous=True)
    >>> env.alpha
    0.01
    """
    alpha = check_alpha(alpha)
    guide_horizon = env_kwargs.pop("guide_horizon", None)
    facts = env_facts(env_id)
    env_id, assist_factory, make_env = facts.env_id, facts.assist, facts.make_env
    # on a built-in environment, an option of another built-in assist is refused in one line rather than passed
    # on to the environment as an unknown keyword; a user's assist never takes an environment's keyword away
    theirs = (_BUILTIN_OPTIONS - set(facts.options)) if env_id in _BUILTIN_ENVS else set()
    assist_kwargs = {k: env_kwargs.pop(k) for k in (*facts.options, *sorted(theirs)) if k in env_kwargs}
    try:
        assist = assist_factory(**assist_kwargs)
    except TypeError as exc:
        raise ValueError(f"the assist for {env_id!r} does not take the options {sorted(assist_kwargs)}: "
                         f"{exc}") from None
    env = make_env(**env_kwargs)
    return _wrapper_for(env)(env, assist, alpha=alpha, guide_horizon=guide_horizon)
