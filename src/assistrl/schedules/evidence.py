"""What PBT's exploit decides on: the ranking of the members by score (:func:`rank_members`), the
members' per-episode alpha-0 evaluations (:class:`Evidence`, pooled over iterations by
:class:`EvidenceWindow`) and the one-sided tests that say whether a parent is better than a member
(:func:`parent_is_better`, :func:`better_on`: :func:`paired_p_greater` on the shared starting states or
:func:`welch_p_greater`). Pure functions of the numbers they are handed; :class:`~.pbt.PBT` calls them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..validation import is_int, is_real

__all__ = ["TESTS", "Evidence", "EvidenceWindow", "better_on", "paired_p_greater", "parent_is_better",
           "rank_members", "welch_p_greater"]


def _score_key(score: Any, index: int) -> float:
    """A score as a float where NaN, ``None`` and ``-inf`` become ``-inf``."""
    if score is None:
        return -math.inf
    if not is_real(score):
        raise ValueError(f"score of member {index} must be a number or None, got {score!r}")
    f = float(score)
    return -math.inf if math.isnan(f) else f


def rank_members(scores: Sequence[Any]) -> list[int]:
    """Member indices ordered best first (higher score is better).

    NaN, ``None`` and ``-inf`` rank below every real score; equal scores are ordered by member index,
    lower index first.

    >>> rank_members([1.0, float("nan"), 3.0, 1.0, None])
    [2, 0, 3, 1, 4]

    :param scores: one score per member
    """
    keys = [_score_key(s, i) for i, s in enumerate(scores)]
    return sorted(range(len(keys)), key=lambda i: (-keys[i], i))


def welch_p_greater(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """The one-sided p-value of Welch's t-test that the mean of ``a`` is greater than the mean of ``b``.

    Equal means are never evidence (p = 1, also when both samples are constant); a greater mean with no
    spread in either sample is certain (p = 0). Otherwise ``t = (mean(a) - mean(b)) / sqrt(var(a)/n_a +
    var(b)/n_b)`` (sample variances) with the Welch-Satterthwaite degrees of freedom, and
    ``p = P(T_df > t)``: the number :func:`scipy.stats.ttest_ind` gives with ``equal_var=False,
    alternative="greater"`` wherever that is defined (``tests/test_selection.py``).

    >>> welch_p_greater([1.0, 1.0], [1.0, 1.0]), welch_p_greater([2.0, 2.0], [1.0, 1.0])
    (1.0, 0.0)
    >>> round(welch_p_greater([3.0, 4.0, 5.0], [1.0, 2.0, 3.0]), 4)
    0.0352

    :param a: at least 2 finite values
    :param b: at least 2 finite values
    """
    from scipy.special import stdtr

    x, y = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if x.size < 2 or y.size < 2:
        raise ValueError(f"Welch's test needs at least 2 values per sample, got {x.size} and {y.size}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("Welch's test needs finite values")
    diff = float(x.mean() - y.mean())
    if not diff > 0:
        return 1.0
    vx, vy = float(x.var(ddof=1)) / x.size, float(y.var(ddof=1)) / y.size
    se2 = vx + vy
    if se2 <= 0.0:
        return 0.0
    df = se2 * se2 / (vx * vx / (x.size - 1) + vy * vy / (y.size - 1))
    return float(stdtr(df, -diff / math.sqrt(se2)))


def paired_p_greater(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """The one-sided p-value of the paired t-test that ``a`` is greater than ``b``, episode by episode.

    On the differences ``d = a - b``: equal means are never evidence (p = 1, also when every difference is
    0); a greater mean with no spread of the differences is certain (p = 0). Otherwise ``t = mean(d) /
    (std(d) / sqrt(n))`` with ``n - 1`` degrees of freedom and ``p = P(T > t)``: the number
    :func:`scipy.stats.ttest_rel` gives with ``alternative="greater"`` wherever that is defined
    (``tests/test_selection.py``).

    >>> paired_p_greater([1.0, 2.0], [1.0, 2.0]), paired_p_greater([1.5, 2.5], [1.0, 2.0])
    (1.0, 0.0)
    >>> round(paired_p_greater([3.0, 4.0, 6.0], [1.0, 2.0, 3.0]), 4)
    0.0099

    :param a: at least 2 finite values
    :param b: as many finite values as ``a``, ``b[e]`` paired with ``a[e]``
    """
    from scipy.special import stdtr

    x, y = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if x.size != y.size or x.size < 2:
        raise ValueError(f"the paired test needs two samples of one length >= 2, got {x.size} and {y.size}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("the paired test needs finite values")
    d = x - y
    mean = float(d.mean())
    if not mean > 0:
        return 1.0
    sd = float(d.std(ddof=1))
    if sd <= 0.0:
        return 0.0
    return float(stdtr(d.size - 1, -mean / (sd / math.sqrt(d.size))))


#: the one-sided tests of :class:`~assistrl.schedules.pbt_config.PBTConfig` ``test``
TESTS = {"paired": paired_p_greater, "welch": welch_p_greater}


@dataclass(frozen=True)
class Evidence:
    """Every member's per-episode evaluation at alpha 0: what ``selection = "evidence"`` tests.

    :param returns: ``(P, E)`` episode returns
    :param success: ``(P, E)`` episode successes (1 or 0), or None where the environment reports none
    :param distance: ``(P, E)`` the distance between achieved and desired goal at each episode's end
        (goal environments: Fetch), or None. On a goal environment the score is success first, then this
        distance (lower is better): the assist never acts at alpha 0, and a member that moves the block
        closer to the goal is told apart from one that does not touch it.
    """

    returns: np.ndarray
    success: np.ndarray | None = None
    distance: np.ndarray | None = None

    @classmethod
    def of(cls, returns: np.ndarray, success: np.ndarray | None = None,
           distance: np.ndarray | None = None) -> Evidence:
        """The evidence of an evaluation: a goal environment's (success and distance) when some member has a
        finite final distance, else the returns alone (another environment reports no distance)."""
        goal = distance is not None and bool(np.isfinite(distance).any())
        return cls(returns, success if goal else None, distance if goal else None)

    @property
    def goal_based(self) -> bool:
        """Whether the score is success, then final distance (a goal environment), rather than the return."""
        return self.distance is not None and self.success is not None

    @property
    def episodes(self) -> int:
        """Episodes per member."""
        return int(np.asarray(self.returns).shape[1])

    def halves(self) -> tuple[Evidence, Evidence]:
        """``(ranking, test)``: the first ``E // 2`` episodes, by which the evidence rule ranks the members,
        and the other ``E - E // 2``, on which it tests a drawn parent. Disjoint, so that picking the
        extremes of the population does not bias the test: tested on the episodes it was ranked by, the
        best of 16 equal members beats the worst far more often than the test's level."""
        h = self.episodes // 2

        def cut(a: np.ndarray | None, sl: slice) -> np.ndarray | None:
            return None if a is None else np.asarray(a)[:, sl]

        first, second = slice(0, h), slice(h, None)
        return (Evidence(np.asarray(self.returns)[:, first], cut(self.success, first), cut(self.distance, first)),
                Evidence(np.asarray(self.returns)[:, second], cut(self.success, second), cut(self.distance, second)))

    def row(self, member: int) -> Evidence:
        """Member ``member``'s episodes alone (one row)."""
        def one(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.asarray(a)[member:member + 1]

        return Evidence(np.asarray(self.returns)[member:member + 1], one(self.success), one(self.distance))

    def keys(self) -> list[tuple[float, float]]:
        """Each member's ranking key, higher is better: ``(success rate, -mean final distance)`` on a goal
        environment, ``(mean return, 0)`` elsewhere; ``(-inf, -inf)`` where a value is not finite."""
        out = []
        for m in range(np.asarray(self.returns).shape[0]):
            if self.goal_based:
                assert self.success is not None and self.distance is not None
                k = (float(np.mean(self.success[m])), -float(np.mean(self.distance[m])))
            else:
                k = (float(np.mean(self.returns[m])), 0.0)
            out.append(k if all(math.isfinite(v) for v in k) else (-math.inf, -math.inf))
        return out


def parent_is_better(ev: Evidence, parent: int, member: int, level: float,
                     test: str = "paired") -> tuple[bool, float, str]:
    """Whether member ``parent``'s evaluation is better than member ``member``'s on evidence at ``level``:
    ``(better, p, on)``, where ``p`` is the p-value that decided and ``on`` what it was computed on.

    Elsewhere than on a goal environment: the one-sided ``test`` (:data:`TESTS`: ``"paired"``,
    :func:`paired_p_greater`, or ``"welch"``, :func:`welch_p_greater`) of the episode returns, ``p <
    level``. On a goal environment (:attr:`Evidence.goal_based`) the parent is better when its success
    is greater by the test at ``level / 2``, or, with a success rate at least the member's, its final
    distance is lower by the test at ``level / 2`` (two tests, so each at half the level: the chance
    that equal members pass either stays below ``level``).

    >>> ev = Evidence(np.array([[10.0, 12.0, 11.0], [1.0, 2.0, 0.0]]))
    >>> better, p, on = parent_is_better(ev, 0, 1, 0.05)
    >>> better, on, p < 0.01
    (True, 'return', True)
    >>> parent_is_better(ev, 1, 0, 0.05)[0]
    False
    """
    return better_on(ev.row(parent), ev.row(member), level, test)


def better_on(a: Evidence, b: Evidence, level: float, test: str = "paired") -> tuple[bool, float, str]:
    """:func:`parent_is_better` on two one-member samples: whether ``a`` (the parent's episodes, one row)
    is better than ``b`` (the member's); ``(better, p, on)``. The paired test needs the two rows to pair
    episode by episode; Welch's takes rows of any lengths."""
    if test not in TESTS:
        raise ValueError(f"test = {test!r} is not allowed: must be one of {', '.join(TESTS)}")
    greater = TESTS[test]
    if not (a.goal_based and b.goal_based):
        p = greater(a.returns[0], b.returns[0])
        return p < level, p, "return"
    assert a.success is not None and a.distance is not None and b.success is not None and b.distance is not None
    half = level / 2.0
    p_s = greater(a.success[0], b.success[0])
    if p_s < half:
        return True, p_s, "success"
    if float(np.mean(a.success[0])) < float(np.mean(b.success[0])):
        return False, p_s, "success"
    p_d = greater(-np.asarray(a.distance[0]), -np.asarray(b.distance[0]))
    return p_d < half, p_d, "distance"


class EvidenceWindow:
    """What each member's evidence is under ``pbt.evidence_window = size``: its held-out evaluation
    episodes of the last ``size`` iterations since its weights last changed by a copy.

    The evaluations of every iteration are added (:meth:`add`), whether or not PBT is ready after it; a
    copy into a member (:meth:`copied`) starts that member's window afresh at the next iteration, since
    the weights the earlier episodes measured are gone. A member that was not copied trained on since
    its earlier evaluations: those measured the same lineage a few updates earlier, which is the bet the
    pooling makes (docs/training.md, "Evidence that accumulates").

    The test of a drawn parent against a member (:meth:`pooled`) compares, for each iteration of the
    window, that iteration's episodes: at the current iteration the test half only (the ranking half
    chose the member and the parent, :meth:`Evidence.halves`), at earlier ones every episode (they took
    no part in this ranking). Under the paired test the episodes pair by iteration and episode (every
    member of an iteration is evaluated from the same starting states), so it compares the iterations
    that both members' windows hold; Welch's test takes each member's own window. With ``size = 1``
    the test is the current iteration's test half alone, the rule without a window.
    """

    def __init__(self, size: int) -> None:
        if not is_int(size) or size < 1:
            raise ValueError(f"evidence_window = {size!r} is not allowed: must be an integer >= 1")
        self.size = int(size)
        self.rows: dict[int, Evidence] = {}  # iteration -> every member's evaluation of it
        self.since: dict[int, int] = {}  # member -> the first iteration of its window (after its last copy)

    def add(self, iteration: int, ev: Evidence) -> None:
        """The evaluation of ``iteration`` (every member's episodes); iterations that can no longer be in a
        window are dropped."""
        self.rows[int(iteration)] = ev
        for it in [k for k in self.rows if k <= int(iteration) - self.size]:
            del self.rows[it]

    def copied(self, member: int, iteration: int) -> None:
        """``member`` took another's weights after ``iteration``: its window restarts at ``iteration + 1``."""
        self.since[int(member)] = int(iteration) + 1

    def iterations(self, member: int, iteration: int) -> list[int]:
        """The iterations of ``member``'s window at ``iteration``, oldest first."""
        first = max(int(iteration) - self.size + 1, self.since.get(int(member), 0))
        return [it for it in sorted(self.rows) if first <= it <= int(iteration)]

    def pooled(self, parent: int, member: int, iteration: int, test: str) -> tuple[Evidence, Evidence]:
        """``(parent's, member's)`` pooled episodes for the test at ``iteration`` (see the class docstring)."""
        own_p, own_m = self.iterations(parent, iteration), self.iterations(member, iteration)
        if test == "paired":
            theirs = set(own_m)
            own_p = own_m = [it for it in own_p if it in theirs]
        return self._gather(parent, own_p, iteration), self._gather(member, own_m, iteration)

    def _gather(self, member: int, its: list[int], iteration: int) -> Evidence:
        parts = [self.rows[it].halves()[1] if it == int(iteration) else self.rows[it] for it in its]
        rows = [p.row(member) for p in parts]

        def cat(name: str) -> np.ndarray | None:
            got = [getattr(r, name) for r in rows]
            return None if any(g is None for g in got) else np.concatenate(got, axis=1)

        returns = cat("returns")
        assert returns is not None
        return Evidence(returns, cat("success"), cat("distance"))

    def state_dict(self) -> dict[str, Any]:
        """A JSON-serialisable snapshot (lists of floats, NaN as ``None``)."""
        def lists(a: np.ndarray | None) -> list | None:
            return None if a is None else [[None if not math.isfinite(x) else float(x) for x in r] for r in
                                            np.asarray(a, dtype=np.float64)]

        return {"size": self.size, "since": {str(k): v for k, v in self.since.items()},
                "rows": {str(it): {"returns": lists(e.returns), "success": lists(e.success),
                                   "distance": lists(e.distance)} for it, e in self.rows.items()}}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`."""
        def arr(v: Any) -> np.ndarray | None:
            return None if v is None else np.array([[np.nan if x is None else x for x in r] for r in v], dtype=float)

        self.since = {int(k): int(v) for k, v in dict(state.get("since", {})).items()}
        self.rows = {}
        for it, e in dict(state.get("rows", {})).items():
            returns = arr(e["returns"])
            assert returns is not None
            self.rows[int(it)] = Evidence(returns, arr(e.get("success")), arr(e.get("distance")))
