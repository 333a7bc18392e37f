"""Assist schedules: alpha as a function of the training iteration (and of the member).

A :class:`Schedule` is called as ``schedule(iteration, member)`` with a 0-based iteration and returns
the alpha that ``member`` trains with during that iteration. The hand-made schedules here are the
paper's baselines and ablations:

* :class:`NoAssist`: plain training, alpha = 0;
* :class:`Constant`: alpha held constant, one value for everyone or several spread over the members
  (Figure 4 holds 0, 1e-4, 1e-3, 1e-2, 0.1 and 1 across 16 members);
* :class:`Step`: constant, then switched off (Figure 3 switches assist off at iteration 30 of 60);
* :class:`Linear` and :class:`Exponential`: annealing from a start to an end value;
* :class:`Replay`: replay a recorded trace, e.g. the schedule PBT found (:func:`assistrl.lineage.lineage_trace`).

Two learn from each member's own results (:attr:`Schedule.learns`): :class:`Adaptive` (from its alpha-0
evaluation) and :class:`Handover` (Jump-Start RL's curriculum: from the learner's own success at its
stage).

Everywhere a value may be a sequence, member ``i`` gets ``values[i % len(values)]``.

A spec names a schedule by its options model in :mod:`assistrl.spec` (the one registry of schedules,
:func:`assistrl.spec.register_schedule`); ``pbt`` and ``pbt-no-assist`` are learned by population based
training (:mod:`assistrl.pbt`) rather than set in advance. :mod:`assistrl.curriculum` drives a
:class:`Schedule` in a run.

:func:`assistrl.lineage.lineage_trace` recovers, from a PBT results table, the alpha schedule that a
final member's weights actually experienced, which :class:`Replay` replays.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, ClassVar

from .validation import check_alpha, check_int, check_real, is_real

__all__ = [
    "Adaptive",
    "Constant",
    "Exponential",
    "Handover",
    "Linear",
    "NoAssist",
    "Replay",
    "Schedule",
    "Step",

]


def _alphas(value: Any, name: str) -> tuple[float, ...]:
    """A scalar or a non-empty sequence of alphas as a tuple."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} = {value!r} is not allowed: must be a finite number >= 0 or a non-empty "
                         "sequence of them")
    if isinstance(value, Sequence) or (hasattr(value, "__len__") and hasattr(value, "__getitem__")):
        values = list(value)
        if not values:
            raise ValueError(f"{name} = {value!r} is not allowed: must be a finite number >= 0 or a non-empty "
                             "sequence of them")
        return tuple(check_alpha(v, f"{name}[{i}]") for i, v in enumerate(values))
    return (check_alpha(value, name),)


def _count(value: Any, name: str, minimum: int) -> int:
    return check_int(name, value, minimum=minimum)


def _spread(values: tuple[float, ...], member: int) -> float:
    return values[member % len(values)]


def _show(values: tuple[float, ...]) -> str:
    return repr(values[0]) if len(values) == 1 else repr(list(values))


class Schedule:
    """Base class: ``schedule(iteration, member=0) -> alpha``.

    Subclasses implement :meth:`value`; :meth:`__call__` validates the arguments first. A subclass
    sets :attr:`name`; a spec's ``schedule = "<name>"`` is an options model in :mod:`assistrl.spec` that
    builds it.
    """

    #: the schedule's name in a spec (set by each named schedule)
    name: ClassVar[str]
    #: whether it learns from each member's results (:meth:`observe`; :class:`Adaptive` does)
    learns: ClassVar[bool] = False

    def observe(self, iteration: int, member: int, alpha: float, eval_return: float, train_return: float | None = None,
                eval_success: float | None = None, learner_success: float | None = None) -> None:
        """Tell a schedule that :attr:`learns` how ``member``'s iteration went: its alpha, its evaluation at
        alpha 0, its training return and the learner's own success in training (``learner_success``: under a
        jump-start guide, over the episodes not already solved at the hand-over; else the training
        success); a fixed schedule has nothing to learn and ignores it."""

    def state_dict(self) -> dict:
        """What a schedule that learns must continue from (empty for a fixed one)."""
        return {}

    def load_state_dict(self, state: Mapping) -> None:
        """Continue from :meth:`state_dict` (nothing for a fixed schedule)."""

    def __call__(self, iteration: int, member: int = 0) -> float:
        """The alpha ``member`` trains with during (0-based) ``iteration``.

        :param iteration: the training iteration, an integer ``>= 0``
        :param member: the population member, an integer ``>= 0``
        """
        return self.value(_count(iteration, "iteration", 0), _count(member, "member", 0))

    def value(self, iteration: int, member: int) -> float:
        """The alpha for validated arguments; implemented by subclasses."""
        raise NotImplementedError

    def trace(self, iterations: int, member: int = 0) -> list[float]:
        """The alphas of iterations ``0 .. iterations - 1`` for ``member``.

        >>> Step(0.1, until=2).trace(4)
        [0.1, 0.1, 0.0, 0.0]

        :param iterations: how many iterations, an integer ``>= 0``
        :param member: the population member
        """
        return [self(i, member) for i in range(_count(iterations, "iterations", 0))]


class NoAssist(Schedule):
    """No assist: alpha = 0 at every iteration.

    >>> NoAssist()(10, member=3)
    0.0
    """

    name = "none"

    def __init__(self) -> None:
        pass

    def value(self, iteration: int, member: int) -> float:
        return 0.0

    def __repr__(self) -> str:
        return "NoAssist()"


class Constant(Schedule):
    """A constant alpha, the same for everyone or spread over the members.

    >>> Constant(0.01)(59)
    0.01
    >>> figure4 = Constant([0, 1e-4, 1e-3, 1e-2, 0.1, 1])
    >>> [figure4(0, member=m) for m in (0, 1, 5, 6, 7)]
    [0.0, 0.0001, 1.0, 0.0, 0.0001]

    :param alphas: a finite alpha ``>= 0``, or a non-empty sequence of them (member ``i`` gets
        ``alphas[i % len(alphas)]``)
    """

    name = "constant"

    def __init__(self, alphas: float | Sequence[float]) -> None:
        self.alphas = _alphas(alphas, "alphas")

    def value(self, iteration: int, member: int) -> float:
        return _spread(self.alphas, member)

    def __repr__(self) -> str:
        return f"Constant({_show(self.alphas)})"


class Step(Schedule):
    """Like :class:`Constant` before iteration ``until`` (exclusive), then 0.

    >>> figure3 = Step(0.1, until=30)
    >>> figure3(29), figure3(30)
    (0.1, 0.0)

    :param alphas: a finite alpha ``>= 0`` or a non-empty sequence of them, spread over members
    :param until: the first iteration without assist, an integer ``>= 0``
    """

    name = "step"

    def __init__(self, alphas: float | Sequence[float], until: int) -> None:
        self.alphas = _alphas(alphas, "alphas")
        self.until = _count(until, "until", 0)

    def value(self, iteration: int, member: int) -> float:
        return _spread(self.alphas, member) if iteration < self.until else 0.0

    def __repr__(self) -> str:
        return f"Step({_show(self.alphas)}, until={self.until})"


class Linear(Schedule):
    """Linear interpolation from ``start`` (iteration 0) to ``end`` (iteration ``iterations``), then ``end``.

    ``alpha(i) = start + (end - start) * min(i, iterations) / iterations``.

    >>> s = Linear(0.1, 0.0, iterations=10)
    >>> s(0), s(5), s(10), s(50)
    (0.1, 0.05, 0.0, 0.0)

    :param start: alpha at iteration 0: a finite number ``>= 0`` or a non-empty sequence spread over
        members
    :param end: alpha from iteration ``iterations`` on: same form as ``start``
    :param iterations: length of the ramp, an integer ``>= 1``
    """

    name = "linear"

    def __init__(self, start: float | Sequence[float], end: float | Sequence[float], iterations: int) -> None:
        self.start = _alphas(start, "start")
        self.end = _alphas(end, "end")
        self.iterations = _count(iterations, "iterations", 1)

    def value(self, iteration: int, member: int) -> float:
        a, b = _spread(self.start, member), _spread(self.end, member)
        t = min(iteration, self.iterations)
        if t == self.iterations:
            return b
        return max(0.0, a + (b - a) * t / self.iterations)

    def __repr__(self) -> str:
        return f"Linear({_show(self.start)}, {_show(self.end)}, iterations={self.iterations})"


class Exponential(Schedule):
    """Geometric interpolation from ``start`` (iteration 0) to ``end`` (iteration ``iterations``), then ``end``.

    With ``end > 0``: ``alpha(i) = start * (end / start) ** (min(i, iterations) / iterations)``, so
    alpha changes by the same factor every iteration (``start`` and ``end`` must be ``> 0``; growth is
    allowed too).

    A geometric path never reaches 0, so ``end == 0`` means: decay geometrically from ``start`` to
    ``start * zero_ratio`` (default ``1e-3``, three decades) over ``iterations``, and be exactly 0
    from iteration ``iterations`` on.

    >>> s = Exponential(1.0, 0.01, iterations=2)
    >>> s(0), round(s(1), 12), s(2), s(9)
    (1.0, 0.1, 0.01, 0.01)
    >>> z = Exponential(1.0, 0.0, iterations=3)
    >>> [round(z(i), 12) for i in range(5)]
    [1.0, 0.1, 0.01, 0.0, 0.0]

    :param start: alpha at iteration 0: a finite number ``> 0`` or a non-empty sequence of them,
        spread over members
    :param end: alpha from iteration ``iterations`` on: a finite number ``> 0``, or ``0``; or a
        sequence of them
    :param iterations: length of the decay, an integer ``>= 1``
    :param zero_ratio: when ``end == 0``, the ratio reached just before switching to 0, in ``(0, 1)``
    """

    name = "exponential"

    def __init__(
        self,
        start: float | Sequence[float],
        end: float | Sequence[float],
        iterations: int,
        *,
        zero_ratio: float = 1e-3,
    ) -> None:
        self.start = _alphas(start, "start")
        for i, a in enumerate(self.start):
            if a <= 0:
                name = "start" if len(self.start) == 1 else f"start[{i}]"
                raise ValueError(f"{name} = {a!r} is not allowed: must be a finite number > 0 for an exponential "
                                 "schedule")
        self.end = _alphas(end, "end")
        self.iterations = _count(iterations, "iterations", 1)
        self.zero_ratio: float = check_real("zero_ratio", zero_ratio, 0, 1, low_open=True, high_open=True)

    def value(self, iteration: int, member: int) -> float:
        a, b = _spread(self.start, member), _spread(self.end, member)
        t = min(iteration, self.iterations)
        if t == self.iterations:
            return b
        ratio = self.zero_ratio if b == 0.0 else b / a
        return a * ratio ** (t / self.iterations)

    def __repr__(self) -> str:
        extra = "" if self.zero_ratio == 1e-3 else f", zero_ratio={self.zero_ratio!r}"
        return f"Exponential({_show(self.start)}, {_show(self.end)}, iterations={self.iterations}{extra})"


class Replay(Schedule):
    """Replay a recorded trace: alpha at iteration ``i`` is ``trace[i]`` (the last value after the end).

    The same for every member.

    >>> r = Replay([0.0, 0.5, 0.25])
    >>> r(1), r(2), r(100)
    (0.5, 0.25, 0.25)

    :param trace: a non-empty sequence of finite alphas ``>= 0``
    """

    name = "replay"

    def __init__(self, trace: Sequence[float]) -> None:
        if is_real(trace):
            raise ValueError(f"trace = {trace!r} is not allowed: must be a non-empty sequence of finite numbers >= 0")
        self.trace_values = _alphas(trace, "trace")

    def value(self, iteration: int, member: int) -> float:
        return self.trace_values[min(iteration, len(self.trace_values) - 1)]

    def __repr__(self) -> str:
        return f"Replay({list(self.trace_values)!r})"


class Adaptive(Schedule):
    """A schedule each member learns from its own history alone: no population, no exploit.

    Every iteration the member trains with an alpha from ``grid``, is evaluated *without* assist, and
    the schedule is told the result (:meth:`observe`). Two rules (``rule``):

    * ``"bandit"`` (default): a discounted-UCB bandit (Garivier and Moulines, 2011) over ``grid``, rewarded by
      the *learning progress* the arm produced: the change of the member's alpha-0 evaluation return over the
      iteration trained with it, divided by the mean absolute change per iteration of the member's evaluation
      return so far (so rewards are about +-1 on any task). An arm's index is its discounted mean reward plus
      ``exploration * sqrt(log(total) / count)``, with counts and rewards discounted by ``discount`` per
      iteration, so an alpha that helped early can be dropped when it stops helping. Untried arms are tried
      first, smallest alpha first.
    * ``"progress"``: a multiplicative controller: alpha is multiplied by ``up`` when the evaluation
      return has not set a new best for ``patience`` iterations (the member is stuck: more help), and
      by ``down`` when it sets a new best (it is learning: less help); it starts at ``start`` and stays
      in ``[min(grid > 0), max(grid)]``, falling to 0 below the smallest.

    Evaluation returns are what the schedule optimises; training returns and success are recorded
    (:attr:`history`) but unused by both rules. Each member's state is its own, so members (or single
    agents in an SB3 loop, see :class:`assistrl.sb3.AlphaScheduleCallback`) never influence each other.

    >>> sched = Adaptive(grid=(0.0, 0.01, 0.1))
    >>> [sched(0, 0), sched(0, 1)]                 # untried arms first, smallest alpha first
    [0.0, 0.0]
    >>> sched.observe(0, 0, alpha=0.0, eval_return=-100.0)
    >>> sched(1, 0)
    0.01

    :param grid: the alphas to choose from (finite, >= 0, at least one; sorted here)
    :param rule: ``"bandit"`` or ``"progress"``
    :param discount: per-iteration discount of the bandit's counts and rewards, in (0, 1]
    :param exploration: the bandit's UCB coefficient, >= 0
    :param start: the progress rule's first alpha (default: the grid's geometric middle)
    :param up: the progress rule's factor when stuck, > 1
    :param down: the progress rule's factor after a new best, in (0, 1)
    :param patience: iterations without a new best before the progress rule raises alpha, >= 1
    """

    name = "adaptive"
    learns = True

    RULES = ("bandit", "progress")

    def __init__(self, grid: Sequence[float] = (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0), rule: str = "bandit",
                 discount: float = 0.9, exploration: float = 0.5, start: float | None = None, up: float = 2.0,
                 down: float = 0.5, patience: int = 3) -> None:
        if isinstance(grid, (str, bytes)) or not isinstance(grid, Iterable):
            raise ValueError(f"adaptive grid must be a non-empty list of alphas, got {grid!r}")
        values = sorted(check_alpha(a, "adaptive.grid value") for a in grid)
        if not values:
            raise ValueError("adaptive grid must list at least one alpha, got an empty list")
        if len(set(values)) != len(values):
            raise ValueError(f"adaptive grid has repeated values: {values}")
        if rule not in self.RULES:
            raise ValueError(f"adaptive rule must be one of {', '.join(self.RULES)}, got {rule!r}")

        self.grid = tuple(values)
        self.rule = rule
        self.discount = check_real("adaptive.discount", discount, 0, 1, low_open=True)
        self.exploration = check_real("adaptive.exploration", exploration, minimum=0)
        self.up = check_real("adaptive.up", up, minimum=1, low_open=True)
        self.down = check_real("adaptive.down", down, 0, 1, low_open=True, high_open=True)
        self.patience = _count(patience, "adaptive.patience", 1)
        positive = [a for a in self.grid if a > 0]
        if start is None:
            start = math.sqrt(positive[0] * positive[-1]) if positive else 0.0
        self.start = check_real("adaptive.start", start, minimum=0)
        #: per member: the rows it observed, ``(iteration, alpha, eval_return, train_return, eval_success)``
        self.history: dict[int, list[tuple]] = {}
        self._next: dict[int, float] = {}

    # -- choosing ----------------------------------------------------------------------------------
    def value(self, iteration: int, member: int) -> float:
        if member not in self._next:
            self._next[member] = self._choose(member)
        return self._next[member]

    def _choose(self, member: int) -> float:
        rows = self.history.get(member, [])
        if self.rule == "progress":
            return self._progress_alpha(rows)
        return self._bandit_alpha(rows)

    def _bandit_alpha(self, rows: list[tuple]) -> float:
        counts = [0.0] * len(self.grid)
        sums = [0.0] * len(self.grid)
        tried = [False] * len(self.grid)
        steps = [abs(rows[t][2] - rows[t - 1][2]) for t in range(1, len(rows))]
        typical = sum(steps) / len(steps) if steps else 0.0
        scale = typical if typical > 0 else 1.0  # rewards in units of the member's typical change
        for t, row in enumerate(rows):
            k = self.grid.index(row[1]) if row[1] in self.grid else None
            if k is None:
                continue
            tried[k] = True
            if t == 0:
                continue  # no evaluation before the first iteration: its progress is unknown
            w = self.discount ** (len(rows) - 1 - t)
            counts[k] += w
            sums[k] += w * (row[2] - rows[t - 1][2]) / scale
        for k, done in enumerate(tried):
            if not done:
                return self.grid[k]
        total = sum(counts)
        best, best_index = self.grid[0], -math.inf
        for k, a in enumerate(self.grid):
            if counts[k] <= 0:
                return a  # tried only at iteration 0: its progress is still unmeasured
            index = sums[k] / counts[k] + self.exploration * math.sqrt(max(math.log(total), 0.0) / counts[k])
            if index > best_index:
                best, best_index = a, index
        return best

    def _progress_alpha(self, rows: list[tuple]) -> float:
        positive = [a for a in self.grid if a > 0]
        if not positive:
            return 0.0
        low, high = positive[0], positive[-1]
        alpha = self.start
        best, since = -math.inf, 0
        for row in rows:
            if row[2] > best:
                best, since = row[2], 0
                alpha *= self.down
            else:
                since += 1
                if since >= self.patience:
                    alpha = low if alpha == 0 else alpha * self.up
                    since = 0
            alpha = min(alpha, high)
            if alpha < low:
                alpha = 0.0
        return alpha

    # -- feedback ----------------------------------------------------------------------------------
    def observe(self, iteration: int, member: int, alpha: float, eval_return: float, train_return: float | None = None,
                eval_success: float | None = None, learner_success: float | None = None) -> None:
        """Tell the schedule how ``member``'s iteration went: the alpha it trained with and its
        evaluation return without assist afterwards (training return and success are recorded; the
        learner's success is not read).

        :raises ValueError: a value that is not a finite number (a NaN evaluation has nothing to learn
            from: the caller leaves a failed member's iteration out, as ``assistrl train`` does)
        """
        iteration, member = _count(iteration, "iteration", 0), _count(member, "member", 0)
        alpha = check_alpha(alpha, "alpha")
        ev = check_real("eval_return", eval_return)
        rows = self.history.setdefault(member, [])
        if rows and iteration <= rows[-1][0]:
            raise ValueError(f"member {member}: iteration {iteration} observed after iteration {rows[-1][0]}")
        rows.append((iteration, alpha, ev, None if train_return is None else float(train_return),
                     None if eval_success is None else float(eval_success)))
        self._next.pop(member, None)

    # -- state (for exact resume) ------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"history": {int(m): [list(r) for r in rows] for m, rows in self.history.items()}}

    def load_state_dict(self, state: Mapping) -> None:
        self.history = {int(m): [tuple(r) for r in rows] for m, rows in dict(state["history"]).items()}
        self._next = {}

    def __repr__(self) -> str:
        return (f"Adaptive(grid={list(self.grid)}, rule={self.rule!r}, discount={self.discount:g}, "
                f"exploration={self.exploration:g})")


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
