"""Assist schedules for Stable-Baselines3 users: a callback that sets alpha on the training envs.

>>> from stable_baselines3 import PPO                                       # doctest: +SKIP
>>> from stable_baselines3.common.env_util import make_vec_env              # doctest: +SKIP
>>> import assistrl
>>> from assistrl.schedules.fixed import Step
>>> from assistrl.sb3 import AlphaScheduleCallback
>>> env = make_vec_env(lambda: assistrl.make("LunarLander-v3"), n_envs=4)   # doctest: +SKIP
>>> model = PPO("MlpPolicy", env, n_steps=1000)                             # doctest: +SKIP
>>> model.learn(240_000, callback=AlphaScheduleCallback(Step(0.01, until=30)))  # doctest: +SKIP

Any schedule of :mod:`assistrl.schedules` works (``Constant``, ``Step``, ``Linear``, ``Exponential``,
``Replay`` of a trace learned by a PBT run, and ``Adaptive``, which learns the agent's own schedule:
give the callback an ``eval_env`` and it evaluates the model without assist after every rollout and
tells the schedule, as ``assistrl train --schedule adaptive`` does for each member). The *iteration* is
SB3's rollout (one ``collect_rollouts``, ``n_steps * n_envs`` steps for PPO) by default, or every
``steps_per_iteration`` environment steps. Alpha is set through ``env_method("set_wrapper_attr")``, so
it reaches the :class:`~assistrl.AssistWrapper` beneath SB3's ``Monitor`` in Dummy and Subproc vector
environments alike, and it is logged as ``assist/alpha``.

The guide modes of an action assist (``mode="jumpstart"`` or ``"blend"``, docs/assist.md) are refused
before the first rollout (ValueError, one line): under them the environment acts on the guide's action,
or on a blend of it, while SB3 stores the policy's own action with every transition, and learns from
a jump-start guide's steps as if the policy had taken them. ``assistrl train`` stores the action that
ran (``td3.replay_action``) and hides the guide's steps from PPO (docs/training.md).
"""

from __future__ import annotations

from typing import cast

try:
    from stable_baselines3.common.callbacks import BaseCallback
except ImportError as exc:  # pragma: no cover - exercised only without SB3
    raise ImportError("assistrl.sb3 needs Stable-Baselines3: pip install 'assistrl[sb3]'") from exc

from .assist.base import GUIDE_MODES
from .schedules.fixed import Schedule
from .validation import check_int

__all__ = ["AlphaScheduleCallback"]


class AlphaScheduleCallback(BaseCallback):
    """Set ``alpha`` on every training environment from ``schedule`` before each rollout.

    :param schedule: an :class:`assistrl.schedules.fixed.Schedule` (``schedule(iteration, member)``)
    :param steps_per_iteration: if given, the iteration is ``num_timesteps // steps_per_iteration``
        instead of the number of rollouts so far
    :param per_env: pass each environment's index as the schedule's ``member`` (spreads the values of
        a ``Constant([...])`` over the environments); by default every environment gets member 0's alpha
    :param eval_env: for a schedule that learns (``Adaptive``): an environment (or SB3 VecEnv) to
        evaluate the model in after each rollout; its alpha is set to 0 for the evaluation
    :param eval_episodes: evaluation episodes per rollout (with ``eval_env``)
    :param deterministic: evaluate with the policy's most likely action
    :param verbose: SB3 verbosity

    A training environment whose assist is in a guide mode (``assist.guide`` is ``"jumpstart"`` or
    ``"blend"``) is refused when learning starts (see the module docstring).
    """

    def __init__(self, schedule: Schedule, steps_per_iteration: int | None = None, per_env: bool = False,
                 eval_env=None, eval_episodes: int = 10, deterministic: bool = True, verbose: int = 0):
        super().__init__(verbose)
        if not callable(schedule):
            raise TypeError(f"schedule must be an assistrl Schedule, got {type(schedule).__name__}")
        if steps_per_iteration is not None:
            steps_per_iteration = check_int("steps_per_iteration", steps_per_iteration, minimum=1)
        eval_episodes = check_int("eval_episodes", eval_episodes, minimum=1)
        learns = bool(getattr(schedule, "learns", False))  # a Schedule that learns (schedules.adaptive.Adaptive)
        if learns and eval_env is None:
            raise ValueError(f"{type(schedule).__name__} learns from evaluations without assist: pass eval_env= "
                             "(e.g. assistrl.make(env_id)) so the callback can evaluate after every rollout")
        if learns and steps_per_iteration is not None:
            raise ValueError("a learning schedule is told one evaluation per rollout; leave steps_per_iteration out")
        self.schedule = schedule
        self.steps_per_iteration = steps_per_iteration
        self.per_env = per_env
        self.eval_env = eval_env
        self.eval_episodes = eval_episodes
        self.deterministic = deterministic
        self.rollouts = 0
        self.alphas: list[float] = []
        #: with a learning schedule: ``(rollout, alpha, mean evaluation return)`` after each rollout
        self.evaluations: list[tuple[int, float, float]] = []

    def _init_callback(self) -> None:
        """Refuse, before the first rollout, environments that have no assist: setting ``alpha`` on them
        would set an attribute nothing reads, and ``assist/alpha`` would log an assist that is not there;
        and training environments whose assist is in a guide mode (the module docstring)."""
        _require_assist(self.training_env, "the training environment")
        _refuse_guide_modes(self.training_env)
        if self.eval_env is not None:
            _require_assist(self.eval_env, "eval_env")

    def _iteration(self) -> int:
        if self.steps_per_iteration is not None:
            return self.num_timesteps // self.steps_per_iteration
        return self.rollouts

    def _on_rollout_start(self) -> None:
        i = self._iteration()
        env = self.training_env
        for j in range(env.num_envs):
            alpha = float(self.schedule(i, j if self.per_env else 0))
            env.env_method("set_wrapper_attr", "alpha", alpha, indices=[j])
        self.alphas = [float(a) for a in env.env_method("get_wrapper_attr", "alpha")]
        self.logger.record("assist/alpha", sum(self.alphas) / len(self.alphas))
        if self.verbose:
            print(f"assist: iteration {i}, alpha {self.alphas}")

    def _on_rollout_end(self) -> None:
        if self.eval_env is not None and getattr(self.schedule, "learns", False):
            from stable_baselines3.common.evaluation import evaluate_policy

            _set_alpha(self.eval_env, 0.0)
            result, _ = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.eval_episodes,
                                        deterministic=self.deterministic)
            mean = cast(float, result)  # a float: return_episode_rewards is False
            alpha = self.alphas[0] if self.alphas else 0.0
            self.schedule.observe(self.rollouts, 0, alpha=alpha, eval_return=float(mean))
            self.evaluations.append((self.rollouts, alpha, float(mean)))
            self.logger.record("assist/eval_return", float(mean))
        self.rollouts += 1

    def _on_step(self) -> bool:
        return True


def _require_assist(env, what: str) -> None:
    """Raise ValueError unless every environment of ``env`` (a Gymnasium env or an SB3 VecEnv) has an
    assist (an ``alpha`` through its wrappers)."""
    if hasattr(env, "env_method"):
        has = all(env.env_method("has_wrapper_attr", "alpha"))
    elif hasattr(env, "has_wrapper_attr"):
        has = bool(env.has_wrapper_attr("alpha"))
    else:
        has = hasattr(env, "alpha")
    if not has:
        raise ValueError(f"AlphaScheduleCallback: {what} has no assist (no alpha to set); build it with "
                         "assistrl.make(env_id), e.g. make_vec_env(lambda: assistrl.make('LunarLander-v3'))")


def _refuse_guide_modes(env) -> None:
    """Raise ValueError (one line) if an environment of ``env`` (an SB3 VecEnv, or a Gymnasium env) has an
    assist in a guide mode (:data:`~assistrl.assist.base.GUIDE_MODES`)."""
    if hasattr(env, "env_method"):
        has = env.env_method("has_wrapper_attr", "assist")
        assists = [env.env_method("get_wrapper_attr", "assist", indices=[i])[0] for i, h in enumerate(has) if h]
    elif hasattr(env, "get_wrapper_attr"):
        assists = [env.get_wrapper_attr("assist")] if env.has_wrapper_attr("assist") else []
    else:
        assists = [getattr(env, "assist", None)]
    for mode in (getattr(a, "guide", None) for a in assists):
        if mode in GUIDE_MODES:
            raise ValueError(f"AlphaScheduleCallback: mode = {mode!r} is not supported by the SB3 callback: SB3 stores "
                             "the policy's action, not the action that ran, and learns from a jump-start guide's "
                             "steps; use assistrl train, or a mode that adds the assist's nudge (the default: "
                             "'additive', or 'waypoint' for FetchPush and FetchPickAndPlace)")


def _set_alpha(env, alpha: float) -> None:
    """Set alpha on a Gymnasium env (through its wrappers) or on every env of an SB3 VecEnv."""
    if hasattr(env, "env_method"):
        env.env_method("set_wrapper_attr", "alpha", alpha)
    elif hasattr(env, "set_wrapper_attr"):
        env.set_wrapper_attr("alpha", alpha)
    else:
        env.alpha = alpha
