"""The dynamics curriculum itself: what alpha does to each environment.

Importing this package registers the built-in assists (``assistrl/<id>`` with Gymnasium too).
"""

from __future__ import annotations

from functools import partial
from typing import Any

from .core import (
    ActionAssist,
    Assist,
    AssistWrapper,
    EnvFacts,
    GoalAssistWrapper,
    assisted_env_ids,
    check_alpha,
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
