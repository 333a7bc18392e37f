"""Statistics behind every plot and every claim verdict.

Definitions (quoted by the report, :data:`STATISTIC_DEFINITIONS`):

* **Top half.** At each iteration and within each repeat, the members are ranked by that iteration's
  ``eval_return`` (the return with alpha 0 after the iteration's training); the top half is the best
  ``ceil(n / 2)`` of the ``n`` members with a finite ``eval_return`` (ties: lower member id first;
  NaN ranks last). The *same* members are used for every quantity at that iteration: their
  ``eval_return``, ``train_return``, ``eval_success`` and ``alpha``.
* **Curves.** The line at iteration ``t`` is the mean (for ``alpha``: the median) of the pooled sample
  of top-half members' values from all repeats at ``t`` (NaN values, e.g. ``train_return`` with no
  finished episode, are dropped). The band is a 95% bootstrap confidence interval of that statistic
  over the same pooled sample, from :func:`scipy.stats.bootstrap` (percentile method, 1000 resamples,
  fixed seed 0). A sample with one value, or all values equal, gives a band collapsed to the value; an
  empty sample gives NaN.
* **Assigned-alpha groups** (schedules ``constant`` and ``step``; paper Figures 3 and 4). Members are
  grouped by the alpha they were assigned: their alpha at the first iteration. There is no exploit in
  these runs, so every member is an independent run: a group's curve is the mean over *all* of its
  members pooled over repeats (no top-half selection), with the same bootstrap band.
* **Final performance.** The mean of the pooled sample of (top-half, or group) members' values over
  all repeats and the last 10% of iterations (``ceil(0.1 * T)``, at least 1), with a 95% bootstrap CI
  over that pooled sample. Values of one member at neighbouring iterations are correlated, so this CI
  is narrower than one over independent runs would be.
* **Speed.** The first iteration (0-based, as in ``results.csv``) at which the top-half mean curve
  reaches the threshold: ``eval_return >= 100`` for LunarLander, ``eval_success >= 0.5`` for
  FetchReach; "never" if it does not.
* **A beats B** iff A's final CI lower bound > B's final CI upper bound, OR (A reaches the threshold
  AND (B never does OR A reaches it at least 5 iterations earlier) AND A's final mean >= B's final
  mean).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import stats as _sps

from ..schedules.facts import BUILTIN_FACTS, schedule_facts
from .io import RunData, registered_facts

__all__ = ["CONFIDENCE", "GOAL_SUCCESS_THRESHOLD", "GROUPED_SCHEDULES", "is_grouped", "FINAL_FRACTION", "MIN_LEAD",
           "N_RESAMPLES", "RANDOM_STATE", "STATISTIC_DEFINITIONS", "Band", "FinalStat", "VariantSummary", "band",
           "beats", "compare_ci", "beats_reason", "bootstrap_ci", "final_stat", "final_window", "first_reach",
           "summarize_variant", "threshold_for", "top_half_band", "top_half_count", "top_half_final",
           "top_half_mask", "top_half_mean", "top_half_median", "Statistic"]

#: Bootstrap resamples used unless a caller passes ``n_resamples``.
N_RESAMPLES = 1000
#: Seed of the bootstrap's generator (results are reproducible).
RANDOM_STATE = 0
#: Confidence level of every interval.
CONFIDENCE = 0.95
#: Fraction of the last iterations averaged for final performance.
FINAL_FRACTION = 0.1
#: Iterations by which A must reach the threshold earlier than B to count as faster.
MIN_LEAD = 5
#: The built-in schedules whose members keep the alpha they were assigned (no exploit): each alpha is a
#: group of independent runs (:func:`~assistrl.analysis.groups.alpha_groups`), reported and plotted group by group; any
#: schedule whose facts say ``grouped`` (``assistrl.schedules.facts``, :func:`is_grouped`) is treated the same way.
GROUPED_SCHEDULES: tuple[str, ...] = tuple(n for n, f in BUILTIN_FACTS.items() if f.grouped)


def is_grouped(schedule: str | None) -> bool:
    """Whether a run of ``schedule`` is reported and plotted alpha group by alpha group."""
    return schedule_facts(schedule).grouped
#: The speed threshold of a goal environment that registers none: a success rate of 0.5 (FetchReach's).
GOAL_SUCCESS_THRESHOLD: tuple[str, float] = ("eval_success", 0.5)

_DEFINITIONS_HEADING = "Definitions (quoted by the report, :data:`STATISTIC_DEFINITIONS`):"
STATISTIC_DEFINITIONS = __doc__.split(_DEFINITIONS_HEADING, 1)[1].strip()

Statistic = Literal["mean", "median"]
_STATS: dict[str, Callable[..., np.ndarray]] = {"mean": np.mean, "median": np.median}


# --------------------------------------------------------------------------------------- top half
def top_half_count(n: int) -> int:
    """Size of the top half of ``n`` members: ``ceil(n / 2)`` (0 for ``n <= 0``).

    >>> [top_half_count(n) for n in (0, 1, 2, 3, 16)]
    [0, 1, 1, 2, 8]
    """
    return 0 if n <= 0 else (n + 1) // 2


def top_half_mask(rank_by: np.ndarray) -> np.ndarray:
    """Boolean mask of the top half along the last (member) axis of ``rank_by``.

    In every slice ``rank_by[..., :]`` the ``ceil(k / 2)`` largest of the ``k`` finite values are
    selected; NaN is never selected; ties go to the lower member index.

    >>> top_half_mask(np.array([3.0, 1.0, 2.0, np.nan])).tolist()
    [True, False, True, False]
    """
    x = np.asarray(rank_by, dtype=float)
    finite = np.isfinite(x)
    key = np.where(finite, -x, np.inf)  # ascending sort of -x: best first; NaN last
    order = np.argsort(key, axis=-1, kind="stable")
    ranks = np.argsort(order, axis=-1, kind="stable")  # rank of each member, 0 = best
    k = (finite.sum(axis=-1, keepdims=True) + 1) // 2
    return (ranks < k) & finite


def _as_rtm(a: np.ndarray) -> np.ndarray:
    """View a ``(T, M)`` or ``(R, T, M)`` array as ``(R, T, M)``."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 2:
        return a[None]
    if a.ndim != 3:
        raise ValueError("expected an array of shape (iterations, members) or (repeats, iterations, members), "
                         f"got {a.shape}")
    return a


def _pooled(values: np.ndarray, mask: np.ndarray, t: int | slice) -> np.ndarray:
    """Finite values selected by ``mask`` at iteration(s) ``t``, pooled over repeats (and iterations)."""
    v = values[:, t, :]
    m = mask[:, t, :]
    s = v[m]
    return s[np.isfinite(s)]


def _top_half_stat(values_by_member: np.ndarray, rank_by: np.ndarray | None, statistic: Statistic) -> np.ndarray:
    v = _as_rtm(values_by_member)
    r = v if rank_by is None else _as_rtm(rank_by)
    if r.shape != v.shape:
        raise ValueError(f"rank_by has shape {r.shape}, values have {v.shape}")
    mask = top_half_mask(r)
    fn = _STATS[statistic]
    out = np.full(v.shape[1], np.nan)
    for t in range(v.shape[1]):
        s = _pooled(v, mask, t)
        if s.size:
            out[t] = float(fn(s))
    return out


def top_half_mean(values_by_member: np.ndarray, rank_by: np.ndarray | None = None) -> np.ndarray:
    """Per iteration, the mean of the top half of the population.

    Args:
        values_by_member: ``(iterations, members)`` or ``(repeats, iterations, members)``.
        rank_by: the array (same shape) whose values pick the top half, normally ``eval_return``;
            ``None`` ranks by ``values_by_member`` itself. Pass ``eval_return`` here when averaging
            ``train_return``, ``eval_success`` or ``alpha`` so the members are those with the best
            evaluation return at that iteration.

    Returns:
        ``(iterations,)``: the mean of the top-half members' finite values at each iteration, pooled
        over repeats (NaN where there is none).
    """
    return _top_half_stat(values_by_member, rank_by, "mean")


def top_half_median(values_by_member: np.ndarray, rank_by: np.ndarray | None = None) -> np.ndarray:
    """Like :func:`top_half_mean` but the median (used for alpha, as in the paper's Figure 1)."""
    return _top_half_stat(values_by_member, rank_by, "median")


# -------------------------------------------------------------------------------------- bootstrap
def bootstrap_ci(
    sample: np.ndarray,
    statistic: Statistic = "mean",
    *,
    n_resamples: int = N_RESAMPLES,
    confidence: float = CONFIDENCE,
    random_state: int = RANDOM_STATE,
) -> tuple[float, float]:
    """Bootstrap confidence interval of ``statistic`` over ``sample`` via :func:`scipy.stats.bootstrap`.

    Percentile method, ``n_resamples`` resamples, generator seeded with ``random_state``. NaNs are
    dropped. Degenerate samples do not raise: an empty sample gives ``(nan, nan)``; one value or all
    values equal gives ``(v, v)``; if scipy still returns a non-finite bound, that bound collapses to
    the statistic.
    """
    x = np.asarray(sample, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan)
    fn = _STATS[statistic]
    point = float(fn(x))
    if x.size == 1 or np.all(x == x[0]):
        return (point, point)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = _sps.bootstrap(
            (x,),
            fn,
            n_resamples=n_resamples,
            confidence_level=confidence,
            method="percentile",
            vectorized=True,
            rng=np.random.default_rng(random_state),
        )
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not math.isfinite(lo):
        lo = point
    if not math.isfinite(hi):
        hi = point
    return (lo, hi)


@dataclass(frozen=True)
class Band:
    """A curve with its confidence band.

    Attributes:
        iterations: x values (the ``iteration`` column's distinct values).
        center: the statistic at each iteration (NaN where the sample is empty).
        low, high: bootstrap CI bounds.
        n: sample size at each iteration.
    """

    iterations: np.ndarray
    center: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: np.ndarray


def band(
    values: np.ndarray,
    mask: np.ndarray,
    statistic: Statistic = "mean",
    *,
    iterations: np.ndarray | None = None,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
    confidence: float = CONFIDENCE,
) -> Band:
    """Statistic and bootstrap band at each iteration of the values selected by ``mask``, pooled over repeats.

    ``values`` and ``mask`` have shape ``(iterations, members)`` or ``(repeats, iterations, members)``.
    """
    v = _as_rtm(values)
    m = np.asarray(mask, dtype=bool)
    m = m[None] if m.ndim == 2 else m
    if m.shape != v.shape:
        raise ValueError(f"mask has shape {m.shape}, values have {v.shape}")
    n_t = v.shape[1]
    its = np.arange(n_t, dtype=float) if iterations is None else np.asarray(iterations, dtype=float)
    center, low, high, n = (np.full(n_t, np.nan) for _ in range(4))
    fn = _STATS[statistic]
    for t in range(n_t):
        s = _pooled(v, m, t)
        n[t] = s.size
        if s.size:
            center[t] = float(fn(s))
            low[t], high[t] = bootstrap_ci(s, statistic, n_resamples=n_resamples, random_state=random_state,
                                           confidence=confidence)
    return Band(iterations=its, center=center, low=low, high=high, n=n.astype(int))


def top_half_band(
    values: np.ndarray,
    rank_by: np.ndarray,
    statistic: Statistic = "mean",
    *,
    iterations: np.ndarray | None = None,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> Band:
    """:func:`band` over the top half of members ranked by ``rank_by`` (normally ``eval_return``)."""
    return band(values, top_half_mask(_as_rtm(rank_by)), statistic, iterations=iterations, n_resamples=n_resamples,
                random_state=random_state)


# ------------------------------------------------------------------------------ decision statistics
@dataclass(frozen=True)
class FinalStat:
    """Final performance: the mean over the final window with its bootstrap CI.

    Attributes:
        mean: mean of the pooled sample (NaN if empty).
        low, high: bootstrap 95% CI bounds.
        n: pooled sample size.
        first, last: first and last iteration of the final window (inclusive).
    """

    mean: float
    low: float
    high: float
    n: int = 0
    first: int = 0
    last: int = 0


def final_window(n_iterations: int, fraction: float = FINAL_FRACTION) -> slice:
    """Index slice of the last ``fraction`` of ``n_iterations``: ``ceil(fraction * n)``, at least 1.

    >>> final_window(60), final_window(20), final_window(5)
    (slice(54, 60, None), slice(18, 20, None), slice(4, 5, None))
    """
    if n_iterations <= 0:
        return slice(0, 0)
    k = max(1, math.ceil(round(fraction * n_iterations, 9)))
    k = min(k, n_iterations)
    return slice(n_iterations - k, n_iterations)


def final_stat(
    values: np.ndarray,
    mask: np.ndarray,
    *,
    iterations: np.ndarray | None = None,
    fraction: float = FINAL_FRACTION,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> FinalStat:
    """:class:`FinalStat` of the values selected by ``mask`` over the final window, pooled over repeats."""
    v = _as_rtm(values)
    m = np.asarray(mask, dtype=bool)
    m = m[None] if m.ndim == 2 else m
    w = final_window(v.shape[1], fraction)
    its = np.arange(v.shape[1]) if iterations is None else np.asarray(iterations)
    s = _pooled(v, m, w)
    first, last = (int(its[w][0]), int(its[w][-1])) if v.shape[1] else (0, 0)
    if s.size == 0:
        return FinalStat(math.nan, math.nan, math.nan, 0, first, last)
    lo, hi = bootstrap_ci(s, "mean", n_resamples=n_resamples, random_state=random_state)
    return FinalStat(float(np.mean(s)), lo, hi, int(s.size), first, last)


def top_half_final(
    values: np.ndarray,
    rank_by: np.ndarray,
    *,
    iterations: np.ndarray | None = None,
    fraction: float = FINAL_FRACTION,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> FinalStat:
    """:func:`final_stat` over the top half by ``rank_by`` at each iteration of the window."""
    return final_stat(values, top_half_mask(_as_rtm(rank_by)), iterations=iterations, fraction=fraction,
                      n_resamples=n_resamples, random_state=random_state)


def first_reach(curve: np.ndarray, threshold: float | None, iterations: np.ndarray | None = None) -> int | None:
    """First iteration at which ``curve >= threshold`` (``None``: never, or no threshold).

    ``iterations`` gives the iteration number of each entry (default ``0, 1, ...``). NaN never reaches.

    >>> first_reach(np.array([0.0, 50.0, 120.0, 90.0]), 100.0)
    2
    >>> first_reach(np.array([0.0, np.nan]), 100.0) is None
    True
    """
    if threshold is None:
        return None
    c = np.asarray(curve, dtype=float)
    hit = np.flatnonzero(np.isfinite(c) & (c >= threshold))
    if hit.size == 0:
        return None
    its = np.arange(c.size) if iterations is None else np.asarray(iterations)
    return int(its[hit[0]])


def threshold_for(env: str, thresholds: Mapping[str, tuple[str, float]] | None = None) -> tuple[str, float | None]:
    """``(column, threshold)`` of the speed statistic for ``env``.

    With ``thresholds`` (substring of the env id -> ``(column, threshold)``), the first key contained in
    ``env`` (case-insensitive) wins. Without, the threshold ``env`` was registered with
    (:attr:`assistrl.assist.EnvFacts.threshold`: a return of 100 for LunarLander, a success rate of 0.5
    for FetchReach). An env without one gives ``("eval_return", None)`` (speed: never).

    >>> threshold_for("LunarLander-v3"), threshold_for("FetchPush-v4")
    (('eval_return', 100.0), ('eval_return', None))
    """
    if thresholds is not None:
        for key, (column, value) in thresholds.items():
            if key.lower() in env.lower():
                return column, float(value)
        return "eval_return", None
    facts = registered_facts(env)
    if facts is None or facts.threshold is None:
        return "eval_return", None
    column, value = facts.threshold
    return column, float(value)


@dataclass(frozen=True)
class VariantSummary:
    """The decision statistics of one variant.

    Attributes:
        name: variant label.
        final: final performance of the top-half mean ``eval_return``.
        reach: speed: first iteration the top-half mean of ``speed_metric`` reaches ``threshold``
            (``None``: never).
        speed_metric: ``"eval_return"`` or ``"eval_success"``.
        threshold: the speed threshold (``None``: none defined).
        n_iterations: iterations in the run.
        final_success: final performance of the top-half mean ``eval_success`` (goal envs only).
    """

    name: str
    final: FinalStat
    reach: int | None
    speed_metric: str = "eval_return"
    threshold: float | None = None
    n_iterations: int = 0
    final_success: FinalStat | None = None


def beats_reason(a: VariantSummary, b: VariantSummary, min_lead: int = MIN_LEAD) -> str | None:
    """Why ``a`` beats ``b`` (``"final CI"`` or ``"speed"``), or ``None`` if it does not.

    ``a`` beats ``b`` iff ``a.final.low > b.final.high`` (final CIs separate), or ``a`` reaches the
    threshold and (``b`` never does or ``a`` reaches it at least ``min_lead`` iterations earlier) and
    ``a.final.mean >= b.final.mean``. NaN comparisons are false.
    """
    if a.final.low > b.final.high:
        return "final CI"
    if a.reach is not None and (b.reach is None or b.reach - a.reach >= min_lead) and a.final.mean >= b.final.mean:
        return "speed"
    return None


def beats(a: VariantSummary, b: VariantSummary, min_lead: int = MIN_LEAD) -> bool:
    """True iff ``a`` beats ``b`` (see :func:`beats_reason`)."""
    return beats_reason(a, b, min_lead) is not None


def summarize_variant(
    run: RunData,
    *,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    fraction: float = FINAL_FRACTION,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> VariantSummary:
    """Compute a run's :class:`VariantSummary` (top half by ``eval_return`` at every iteration)."""
    ev = run.grid("eval_return")
    its = run.iterations
    metric, thr = threshold_for(run.env, thresholds)
    final = top_half_final(ev, ev, iterations=its, fraction=fraction, n_resamples=n_resamples,
                           random_state=random_state)
    reach = first_reach(top_half_mean(run.grid(metric), ev), thr, its)
    succ = None
    if run.is_goal_env:
        succ = top_half_final(run.grid("eval_success"), ev, iterations=its, fraction=fraction, n_resamples=n_resamples,
                              random_state=random_state)
    return VariantSummary(run.name, final, reach, metric, thr, len(its), succ)


def compare_ci(a: FinalStat, b: FinalStat) -> str:
    """``"better"`` iff ``a.low > b.high``, ``"worse"`` iff ``a.high < b.low``, else ``"not distinguishable"``
    (overlapping intervals, or a NaN bound).

    >>> hi, lo = FinalStat(5.0, 4.0, 6.0), FinalStat(1.0, 0.0, 2.0)
    >>> compare_ci(hi, lo), compare_ci(lo, hi)
    ('better', 'worse')
    >>> compare_ci(FinalStat(1.0, 0.0, 2.0), FinalStat(2.0, 1.5, 3.0))
    'not distinguishable'
    """
    if a.low > b.high:
        return "better"
    if a.high < b.low:
        return "worse"
    return "not distinguishable"
