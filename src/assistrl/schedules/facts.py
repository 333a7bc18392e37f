"""What the rest of the package needs to know of a schedule, kept with the schedule registry.

Each schedule (``assistrl.spec.config.register_schedule``; the built-ins are registered the same way) has
:class:`ScheduleFacts`: whether it learns from its members' results, whether PBT's exploit selects
its members, how its alpha is plotted, and whether the report groups its members by the alpha they
were given. The plots, the statistics, the selection signal and the spec read them here, so a new
schedule states its facts once, on its options class (``facts = ScheduleFacts(...)``), and is drawn
and reported as a built-in one with the same facts.

This module imports nothing else of the package: the analysis, which never imports the trainer or
the spec's models, reads the built-in facts from it, and a user's schedule's facts once its plugin is
imported (``assistrl.plugins``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["BUILTIN_FACTS", "ScheduleFacts", "register_facts", "schedule_facts"]


@dataclass(frozen=True)
class ScheduleFacts:
    """The facts of one schedule.

    :param learns: it learns each member's alpha from the members' results (PBT, the adaptive bandit)
    :param pbt: PBT's exploit selects its members (copies, ``lineage.csv``, the selection signal; ``replay``
        can replay its learned trace)
    :param alpha_plot: how its alpha is drawn: ``"top-half"`` (the median alpha of the top half, as PBT's
        learned schedule), ``"members"`` (the median over every member, each following its own), or None
        (not drawn: a fixed schedule is known from its options)
    :param grouped: its members keep the alpha they were assigned (no exploit), so each alpha is a group of
        independent runs, reported and plotted group by group (constant, step)
    """

    learns: bool = False
    pbt: bool = False
    alpha_plot: Literal["top-half", "members"] | None = None
    grouped: bool = False


#: the package's own schedules
BUILTIN_FACTS: dict[str, ScheduleFacts] = {
    "none": ScheduleFacts(),
    "constant": ScheduleFacts(grouped=True),
    "step": ScheduleFacts(grouped=True),
    "linear": ScheduleFacts(),
    "exponential": ScheduleFacts(),
    "pbt": ScheduleFacts(learns=True, pbt=True, alpha_plot="top-half"),
    "pbt-no-assist": ScheduleFacts(pbt=True),
    "replay": ScheduleFacts(),
    "adaptive": ScheduleFacts(learns=True, alpha_plot="members"),
    "handover": ScheduleFacts(learns=True, alpha_plot="members"),
}

_REGISTRY: dict[str, ScheduleFacts] = dict(BUILTIN_FACTS)


def register_facts(name: str, facts: ScheduleFacts) -> None:
    """Record the facts of schedule ``name`` (``register_schedule`` calls it)."""
    if not isinstance(facts, ScheduleFacts):
        raise ValueError(f"facts = {facts!r} is not allowed: must be an assistrl.schedules.facts.ScheduleFacts")
    _REGISTRY[str(name)] = facts


def schedule_facts(name: str | None) -> ScheduleFacts:
    """The facts of schedule ``name``; a schedule this process does not know (a run folder read without its
    plugin) has none: it learns nothing, is not PBT, its alpha is not drawn and its members are not grouped.

    >>> schedule_facts("pbt").alpha_plot, schedule_facts("constant").grouped, schedule_facts("nope").pbt
    ('top-half', True, False)
    """
    return _REGISTRY.get(str(name), ScheduleFacts())
