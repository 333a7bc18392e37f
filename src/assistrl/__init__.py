"""assistrl: assist curricula for deep reinforcement learning.

``assistrl.make(env_id, alpha=...)`` builds an environment whose dynamics are simplified by an assist
of strength ``alpha``; the trainer, schedules and PBT learn when to give how much of it.
``assistrl.train(...)`` runs an experiment as ``assistrl train`` does and returns its :class:`~assistrl.api.Run`;
``assistrl.load(path)`` opens a run folder (:mod:`assistrl.api`).
"""

from __future__ import annotations

from .algorithms import Algorithm, register_algorithm
from .assist import (
    ActionAssist,
    Assist,
    AssistWrapper,
    FetchPickAndPlaceAssist,
    FetchPushAssist,
    FetchReachAssist,
    GoalAssistWrapper,
    LunarLanderAssist,
    MountainCarAssist,
    assisted_env_ids,
    check_alpha,
    make,
    register_assist,
)
from .errors import AssistRLError

__version__ = "0.1.0"

__all__ = [
    "ActionAssist",
    "Algorithm",
    "Assist",
    "AssistRLError",
    "AssistWrapper",
    "FetchPickAndPlaceAssist",
    "FetchPushAssist",
    "FetchReachAssist",
    "GoalAssistWrapper",
    "LunarLanderAssist",
    "Member",
    "MountainCarAssist",
    "__version__",
    "assisted_env_ids",
    "check_alpha",
    "load",
    "make",
    "Run",
    "register_algorithm",
    "register_assist",
    "train",
]

#: what ``assistrl.<name>`` imports from :mod:`assistrl.api` when first used (the trainer and pandas stay
#: unimported until a run is trained or read)
_API = ("Member", "Run", "load", "train")


def __getattr__(name: str) -> object:
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'assistrl' has no attribute {name!r}")
