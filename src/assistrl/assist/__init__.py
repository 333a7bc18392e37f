"""The dynamics curriculum itself: what alpha does to each environment.

Importing this package registers the built-in assists (``assistrl/<id>`` with Gymnasium too).

==================  ===============================================================================
``base``            what an assist is (:class:`~.base.Assist`, :class:`~.base.ActionAssist`), the guide modes
``wrapper``         the Gymnasium wrapper that owns alpha (:class:`~.wrapper.AssistWrapper`)
``core``            the registry (:func:`~.core.register_assist`, :func:`~.core.make`, :func:`~.core.env_facts`)
``lunar_lander``,   each built-in environment family's assist
``mountain_car``,
``fetch``,
``fetch_push``,
``fetch_pick``
==================  ===============================================================================

An assist knows its environment and nothing of training: the package imports only
:mod:`assistrl.validation` (and Gymnasium, MuJoCo, Box2D), so the trainer, the spec, the run folder
and the analysis can all ask it what an environment is. Inside, ``wrapper`` imports ``base``, ``core``
imports both, and each environment's module imports those three.
"""

from __future__ import annotations

from functools import partial
from typing import Any

from ..validation import check_alpha
from .base import ActionAssist, Assist
from .core import (
    EnvFacts,
    assisted_env_ids,
    env_facts,
    make,
    mark_builtins,
    register_assist,
    stages_of,
    unregister_assist,
)
from .fetch import FetchReachAssist, make_robotics_env
from .fetch_pick import FetchPickAndPlaceAssist
from .fetch_push import FetchPushAssist
from .lunar_lander import LunarLanderAssist
from .mountain_car import MountainCarAssist, make_mountain_car
from .wrapper import AssistWrapper, GoalAssistWrapper

__all__ = [
    "ActionAssist",
    "Assist",
    "AssistWrapper",
    "EnvFacts",
    "FetchPickAndPlaceAssist",
    "FetchPushAssist",
    "FetchReachAssist",
    "GoalAssistWrapper",
    "LunarLanderAssist",
    "MountainCarAssist",
    "assisted_env_ids",
    "check_alpha",
    "env_facts",
    "make",
    "make_robotics_env",
    "register_assist",
    "stages_of",
    "unregister_assist",
]


def _register_builtins() -> None:
    """The package's own environments, with their facts: LunarLander's speed threshold is a return of
    100 and FetchReach's a success rate of 0.5 (the report's claims 1 and 6); one Fetch instance holds a
    MuJoCo model and data, 9 MB measured, one LunarLander 0.1 MB."""
    register_assist("LunarLander-v3", LunarLanderAssist, overwrite=True, threshold=("eval_return", 100.0),
                    memory_mb=0.1)
    fetch: dict[str, Any] = dict(overwrite=True, memory_mb=9.0, goal=True)
    for env_id in ("FetchReach-v4", "FetchReachDense-v4"):
        register_assist(env_id, FetchReachAssist, partial(make_robotics_env, env_id),
                        threshold=("eval_success", 0.5), **fetch)
    for env_id in ("FetchPush-v4", "FetchPushDense-v4"):
        register_assist(env_id, FetchPushAssist, partial(make_robotics_env, env_id), **fetch)
    for env_id in ("FetchPickAndPlace-v4", "FetchPickAndPlaceDense-v4"):
        register_assist(env_id, FetchPickAndPlaceAssist, partial(make_robotics_env, env_id), **fetch)
    for env_id in ("MountainCar-v0", "MountainCarContinuous-v0"):
        register_assist(env_id, MountainCarAssist, partial(make_mountain_car, env_id), overwrite=True)


_register_builtins()
mark_builtins()
