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


def _version() -> str:
    """The installed distribution's version (its metadata, what ``pip show assistrl`` prints)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("assistrl")
    except PackageNotFoundError:  # a source tree on sys.path without an install
        return "0+unknown"


__version__ = _version()

__all__ = [
    "ActionAssist",
    "Algorithm",
    "Curriculum",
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
    "ScheduleSpec",
    "register_algorithm",
    "register_assist",
    "register_schedule",
    "resume",
    "train",
]

#: what ``assistrl.<name>`` imports when first used, and from where (the trainer, pandas and the spec's
#: models stay unimported until a run is trained, read or extended)
_LAZY = {"Member": "api", "Run": "api", "load": "api", "resume": "api", "train": "api",
         "Curriculum": "schedules.curriculum", "ScheduleSpec": "spec.schedule", "register_schedule": "spec.config"}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'assistrl' has no attribute {name!r}")

# the plugins of installed packages (the entry-point group "assistrl.plugins"): in every process that
# imports assistrl, so a fresh shell, a spawn shard and a Ray actor all see their extensions
from .plugins import load_entry_points as _load_entry_points  # noqa: E402

_load_entry_points()
