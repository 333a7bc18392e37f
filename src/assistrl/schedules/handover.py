"""The handover schedule: Jump-Start RL's curriculum, each member moved down a ladder of stages by its
learner's own success at its stage."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..validation import check_real
from .fixed import Schedule, _count

__all__ = ["Handover"]


class Handover(Schedule):
    """Jump-Start RL's curriculum (Uchendu et al., 2022): each member's guide hands over later or sooner as
    the member's *learner* succeeds, not as an evaluation without the guide does.

    A member starts at stage ``stages`` and trains at ``alpha = start * stage / stages``; under a jump-start
    guide with ``start = 1`` that is the share of the guide's horizon H (``env_kwargs.guide_horizon``), so
    stage ``stages`` is the guide's whole horizon and each stage down hands over ``H / stages`` steps
    sooner; stage 0 (alpha 0) is the task itself, where a member stays. After each iteration the schedule
    is told the learner's success (``learner_success``: the success of the training episodes the guide left
    unsolved at the hand-over). Once a member has ``window`` iterations at its current stage, the moving
    average of its last ``window`` is compared with the threshold ``max(min_success, best * (1 -
    tolerance))``, ``best`` the highest such average the member has had at any stage (JSRL's rule, with
    an absolute floor that JSRL does not have, 0 by default); reaching it moves the member down one stage,
    and the window starts again. An iteration in which the guide left the learner nothing (every episode
    solved at the hand-over: no success to average) counts as reaching the threshold and does not change
    ``best``: the stage was too easy to measure.

    >>> h = Handover(stages=2, window=1)
    >>> h(0, 0)
    1.0
    >>> h.observe(0, 0, alpha=1.0, eval_return=-50.0, learner_success=0.4)
    >>> h(1, 0), h.stage(0)
    (0.5, 1)
    >>> h.observe(1, 0, alpha=0.5, eval_return=-50.0, learner_success=0.1)   # below 0.4 * 0.95: stays
    >>> h(2, 0)
    0.5

    :param stages: n, the number of stages above alpha 0, an integer ``>= 1``
    :param window: k, the iterations at a stage the moving average spans (and the least a stage lasts),
        an integer ``>= 1``
    :param tolerance: the threshold's share below the best average so far, in ``[0, 1)``
    :param min_success: the threshold's floor, in ``[0, 1]``
    :param start: the alpha of stage ``stages`` (1: a jump-start guide's whole horizon), a finite number ``> 0``
    """

    name = "handover"
    learns = True

    def __init__(self, stages: int = 5, window: int = 3, tolerance: float = 0.05, min_success: float = 0.0,
                 start: float = 1.0) -> None:
        self.stages = _count(stages, "handover.stages", 1)
        self.window = _count(window, "handover.window", 1)
        self.tolerance = check_real("handover.tolerance", tolerance, 0, 1, high_open=True)
        self.min_success = check_real("handover.min_success", min_success, 0, 1)
        self.start = check_real("handover.start", start, minimum=0, low_open=True)
        #: per member: its stage, the learner's successes at that stage so far, and its best average
        self.members: dict[int, dict[str, Any]] = {}
        #: per member: ``(iteration, stage, learner_success)`` of every iteration observed
        self.history: dict[int, list[tuple[int, int, float]]] = {}

    def _member(self, member: int) -> dict[str, Any]:
        if member not in self.members:
            self.members[member] = {"stage": self.stages, "at_stage": [], "best": None}
        return self.members[member]

    def stage(self, member: int) -> int:
        """``member``'s current stage (``stages`` at the start, 0 the task itself)."""
        return int(self._member(member)["stage"])

    def value(self, iteration: int, member: int) -> float:
        return self.start * self.stage(member) / self.stages

    def observe(self, iteration: int, member: int, alpha: float, eval_return: float, train_return: float | None = None,
                eval_success: float | None = None, learner_success: float | None = None) -> None:
        """The learner's success of ``member``'s iteration at its current stage; NaN or None: the guide left
        it nothing to do (see the class docstring)."""
        iteration, member = _count(iteration, "iteration", 0), _count(member, "member", 0)
        rows = self.history.setdefault(member, [])
        if rows and iteration <= rows[-1][0]:
            raise ValueError(f"member {member}: iteration {iteration} observed after iteration {rows[-1][0]}")
        success = float("nan") if learner_success is None else float(learner_success)
        if not (math.isnan(success) or 0.0 <= success <= 1.0):
            raise ValueError(f"learner_success = {learner_success!r} is not allowed: must be a number in [0, 1] "
                             "or NaN (no episode left to the learner)")
        state = self._member(member)
        rows.append((iteration, int(state["stage"]), success))
        if state["stage"] == 0:
            return
        state["at_stage"].append(success)
        recent = state["at_stage"][-self.window:]
        if len(recent) < self.window:
            return
        measured = [x for x in recent if not math.isnan(x)]
        if measured:
            average = sum(measured) / len(measured)
            best = average if state["best"] is None else max(float(state["best"]), average)
            state["best"] = best
            if average < max(self.min_success, best * (1.0 - self.tolerance)):
                return
        state["stage"] -= 1
        state["at_stage"] = []

    def copy_member(self, parent: int, member: int) -> None:
        """``member`` takes ``parent``'s stage, its successes at that stage and its best (a PBT copy)."""
        src = self._member(parent)
        self.members[member] = {"stage": src["stage"], "at_stage": list(src["at_stage"]), "best": src["best"]}

    def state_dict(self) -> dict:
        return {"members": {int(m): {"stage": int(s["stage"]), "at_stage": [float(x) for x in s["at_stage"]],
                                     "best": None if s["best"] is None else float(s["best"])}
                            for m, s in self.members.items()},
                "history": {int(m): [list(r) for r in rows] for m, rows in self.history.items()}}

    def load_state_dict(self, state: Mapping) -> None:
        self.members = {int(m): {"stage": int(s["stage"]), "at_stage": [float(x) for x in s["at_stage"]],
                                 "best": None if s["best"] is None else float(s["best"])}
                        for m, s in dict(state["members"]).items()}
        self.history = {int(m): [(int(r[0]), int(r[1]), float(r[2])) for r in rows]
                        for m, rows in dict(state["history"]).items()}

    def __repr__(self) -> str:
        return (f"Handover(stages={self.stages}, window={self.window}, tolerance={self.tolerance:g}, "
                f"min_success={self.min_success:g}, start={self.start:g})")
