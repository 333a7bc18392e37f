"""The dynamics curriculum itself: what alpha does to each environment.

Importing this package registers the built-in assists (``assistrl/<id>`` with Gymnasium too).
"""

from __future__ import annotations

from functools import partial

from .core import (
    ActionAssist,
    Assist,
    AssistWrapper,
    GoalAssistWrapper,
    assisted_env_ids,
    check_alpha,
    make,
    register_assist,
    stages_of,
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
    "FetchPickAndPlaceAssist",
    "FetchPushAssist",
    "FetchReachAssist",
    "GoalAssistWrapper",
    "LunarLanderAssist",
    "MountainCarAssist",
    "assisted_env_ids",
    "check_alpha",
    "make",
    "make_robotics_env",
    "register_assist",
    "stages_of",
]


def _register_builtins() -> None:
    register_assist("LunarLander-v3", LunarLanderAssist, overwrite=True)
    for env_id in ("FetchReach-v4", "FetchReachDense-v4"):
        register_assist(env_id, FetchReachAssist, partial(make_robotics_env, env_id), overwrite=True)
    for env_id in ("FetchPush-v4", "FetchPushDense-v4"):
        register_assist(env_id, FetchPushAssist, partial(make_robotics_env, env_id), overwrite=True)
    for env_id in ("FetchPickAndPlace-v4", "FetchPickAndPlaceDense-v4"):
        register_assist(env_id, FetchPickAndPlaceAssist, partial(make_robotics_env, env_id), overwrite=True)
    for env_id in ("MountainCar-v0", "MountainCarContinuous-v0"):
        register_assist(env_id, MountainCarAssist, partial(make_mountain_car, env_id), overwrite=True)


_register_builtins()
