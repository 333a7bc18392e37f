"""The adaptive schedule: each member learns its own alpha from its own alpha-0 evaluations
(``--schedule adaptive``, docs/adaptive.md); no population, no exploit."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from ..validation import check_alpha, check_real
from .fixed import Schedule, _count

__all__ = ["Adaptive"]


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
