"""assistrl: assist curricula for deep reinforcement learning.

``assistrl.make(env_id, alpha=...)`` builds an environment whose dynamics are simplified by an assist
of strength ``alpha``; the trainer, schedules and PBT learn when to give how much of it.
"""

from __future__ import annotations

from .assist import (
    ActionAssist,
    Assist,
    AssistWrapper,
    FetchPushAssist,
    FetchReachAssist,
    LunarLanderAssist,
    MountainCarAssist,
    assisted_env_ids,
    check_alpha,
    make,
    register_assist,
)

__version__ = "0.1.0"

__all__ = [
    "ActionAssist",
    "Assist",
    "AssistWrapper",
    "FetchPushAssist",
    "FetchReachAssist",
    "LunarLanderAssist",
    "MountainCarAssist",
    "__version__",
    "assisted_env_ids",
    "check_alpha",
    "make",
    "register_assist",
]
