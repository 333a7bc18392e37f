"""The registry of assists: :func:`register_assist` and :func:`make`, the public route to give an
environment an assist, and :func:`env_facts`, what the rest of the package knows of each registered
environment (the assist's options, the report's speed threshold, the memory of one instance, whether it
is a goal environment), all given at registration; and what the package reads of a registered
environment's assist (:func:`guide_mode_of`, :func:`max_alpha_of`, :func:`stages_of`).

The assist itself is :mod:`assistrl.assist.base`'s (what alpha does to one environment family), the
Gymnasium wrapper that owns alpha :mod:`assistrl.assist.wrapper`'s.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from ..validation import check_alpha, is_real
from .base import GUIDE_MODES, Assist
from .wrapper import AssistWrapper, _wrapper_for

__all__ = ["assisted_env_ids", "EnvFacts", "env_facts", "max_alpha_of", "stages_of", "make", "register_assist",
           "unregister_assist", "guide_mode_of", "mark_builtins", "is_builtin_env"]


def guide_mode_of(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> str | None:
    """The guide mode (one of :data:`~assistrl.assist.base.GUIDE_MODES`) that ``env_kwargs`` gives the assist
    registered for ``env_id``, or None: its ``mode`` option is not a guide mode, or the assist has no guide
    (:attr:`~assistrl.assist.base.Assist.guide_gain`), or takes no ``mode``.

    >>> guide_mode_of("FetchPush-v4", {"mode": "jumpstart"}), guide_mode_of("FetchPush-v4", {"mode": "force"})
    ('jumpstart', None)
    """
    facts = env_facts(env_id)
    mode = (env_kwargs or {}).get("mode")
    if mode not in GUIDE_MODES or "mode" not in facts.options:
        return None
    return mode if getattr(facts.assist, "guide_gain", None) is not None else None


def max_alpha_of(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> float:
    """The largest alpha the assist registered for ``env_id`` accepts (:attr:`~assistrl.assist.base.Assist.max_alpha`);
    1 under a guide mode (:func:`guide_mode_of`: alpha is then a share)."""
    if guide_mode_of(env_id, env_kwargs) is not None:
        return 1.0
    return float(getattr(env_facts(env_id).assist, "max_alpha", Assist.max_alpha))


def stages_of(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> tuple[str, ...]:
    """The names of the stages the assist registered for ``env_id`` moves through, reported in
    ``info["stage"]`` (:meth:`~assistrl.assist.base.Assist.stages_for`, given the assist's own keyword arguments among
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


# ---------------------------------------------------------------------------------------------------
# Registry


@dataclass(frozen=True)
class EnvFacts:
    """What the package knows of one registered environment, all of it given to :func:`register_assist`.

    :param env_id: the Gymnasium id of the base environment
    :param assist: the factory of its :class:`~assistrl.assist.base.Assist` (usually the subclass itself)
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
    :param assist: a callable (usually an :class:`~assistrl.assist.base.Assist` subclass) that takes the keyword
        arguments of ``make`` that belong to the assist (e.g. ``mode``) and returns an
        :class:`~assistrl.assist.base.Assist`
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
    """Build an assisted environment: the outer wrapper is an :class:`~assistrl.assist.wrapper.AssistWrapper`.

    :param env_id: an id from :func:`assisted_env_ids` (``"assistrl/"`` in front is accepted)
    :param alpha: the initial assist level (a finite number ``>= 0``)
    :param env_kwargs: passed to the environment, except the assist's own options (:attr:`EnvFacts.options`:
        ``mode`` and ``clamp_compensation`` for LunarLander, ``mode`` for FetchPush, ``mode`` and
        ``over_height`` for FetchPickAndPlace) and ``guide_horizon``, the wrapper's
        (:class:`~assistrl.assist.wrapper.AssistWrapper`)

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
