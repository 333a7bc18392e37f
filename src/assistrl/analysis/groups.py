"""Statistics over groups of members rather than the top half: the members of each assigned alpha
(schedules ``constant`` and ``step``, paper Figures 3 and 4: :func:`alpha_groups`, :func:`group_mean`,
:func:`group_band`, :func:`group_final`) and every member of a population (:func:`population_mean`,
:func:`population_quantiles`, :func:`population_final`). What each statistic means is defined in
:mod:`assistrl.analysis.stats` ("Definitions", quoted by the report), whose bootstrap these use.
"""

from __future__ import annotations

import math

import numpy as np

from .io import RunData
from .stats import (
    FINAL_FRACTION,
    N_RESAMPLES,
    RANDOM_STATE,
    Band,
    FinalStat,
    Statistic,
    _as_rtm,
    _pooled,
    band,
    final_stat,
)

__all__ = ["alpha_groups", "assigned_alpha", "group_band", "group_final", "group_mean", "population_final",
           "population_mean", "population_quantiles", "step_switch_iteration"]


def group_band(
    values: np.ndarray,
    members: np.ndarray,
    statistic: Statistic = "mean",
    *,
    iterations: np.ndarray | None = None,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> Band:
    """:func:`~assistrl.analysis.stats.band` over a fixed group of members: ``members`` is a ``(repeats, members)``
    boolean mask."""
    v, mask = _group_mask(values, members)
    return band(v, mask, statistic, iterations=iterations, n_resamples=n_resamples, random_state=random_state)


def _group_mask(values: np.ndarray, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``values`` as ``(repeats, iterations, members)`` and a fixed group mask broadcast to that shape."""
    v = _as_rtm(values)
    g = np.asarray(members, dtype=bool)
    g = g[None] if g.ndim == 1 else g
    return v, np.broadcast_to(g[:, None, :], v.shape)


def group_mean(values: np.ndarray, members: np.ndarray) -> np.ndarray:
    """Per iteration, the mean of a fixed ``(repeats, members)`` group's finite values pooled over repeats."""
    v, mask = _group_mask(values, members)
    out = np.full(v.shape[1], np.nan)
    for t in range(v.shape[1]):
        s = _pooled(v, mask, t)
        if s.size:
            out[t] = float(np.mean(s))
    return out


def group_final(
    values: np.ndarray,
    members: np.ndarray,
    *,
    iterations: np.ndarray | None = None,
    fraction: float = FINAL_FRACTION,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> FinalStat:
    """:func:`~assistrl.analysis.stats.final_stat` over a fixed ``(repeats, members)`` group mask."""
    v, mask = _group_mask(values, members)
    return final_stat(v, mask, iterations=iterations, fraction=fraction, n_resamples=n_resamples,
                      random_state=random_state)


# -------------------------------------------------------------------------- assigned-alpha groups
def assigned_alpha(run: RunData) -> np.ndarray:
    """``(repeats, members)``: each member's alpha at the first iteration (its assigned alpha)."""
    return run.grid("alpha")[:, 0, :]


def _alpha_key(a: float) -> float:
    return float(f"{a:.6g}")


def alpha_groups(run: RunData) -> dict[float, np.ndarray]:
    """``{assigned alpha: (repeats, members) mask}``, alphas ascending (rounded to 6 significant digits)."""
    a = assigned_alpha(run)
    keys = sorted({_alpha_key(x) for x in a[np.isfinite(a)].tolist()})
    rounded = np.vectorize(lambda x: _alpha_key(x) if np.isfinite(x) else math.nan)(a) if a.size else a
    return {k: (rounded == k) for k in keys}


def step_switch_iteration(run: RunData) -> int | None:
    """The iteration at which a step schedule switches assist off.

    ``config["step_until"]`` if set; else inferred as the first iteration from which every member's
    alpha is 0 to the end, provided some earlier alpha was > 0; else ``None``.
    """
    s = run.config.get("step_until")
    if s is not None:
        return int(s)
    alpha = run.grid("alpha")
    per_it = np.nanmax(np.where(np.isfinite(alpha), alpha, -np.inf), axis=(0, 2))
    zero = per_it <= 0
    if not zero.any() or zero.all():
        return None
    # last nonzero index + 1
    last_nonzero = int(np.flatnonzero(~zero)[-1])
    if last_nonzero + 1 >= len(per_it):
        return None
    return int(run.iterations[last_nonzero + 1])


# ------------------------------------------------------------------------ population (all members)
def population_mean(values: np.ndarray) -> np.ndarray:
    """Per iteration, the mean of every member's finite value, pooled over repeats (no selection).

    >>> population_mean(np.array([[[1.0, 3.0], [np.nan, 4.0]], [[5.0, 7.0], [2.0, 2.0]]])).tolist()
    [4.0, 2.6666666666666665]
    """
    v = _as_rtm(values)
    return group_mean(v, np.ones((v.shape[0], v.shape[2]), dtype=bool))


def population_quantiles(values: np.ndarray, quantiles: tuple[float, ...] = (0.25, 0.5, 0.75)) -> np.ndarray:
    """``(iterations, len(quantiles))``: quantiles of every member's finite value pooled over repeats
    at each iteration (linear interpolation, :func:`numpy.quantile`; NaN where there is none).

    >>> population_quantiles(np.array([[0.0, 1.0, 2.0, 3.0, 4.0]]))[0].tolist()
    [1.0, 2.0, 3.0]
    """
    v = _as_rtm(values)
    out = np.full((v.shape[1], len(quantiles)), np.nan)
    for t in range(v.shape[1]):
        s = v[:, t, :].ravel()
        s = s[np.isfinite(s)]
        if s.size:
            out[t] = np.quantile(s, quantiles)
    return out


def population_final(
    values: np.ndarray,
    *,
    iterations: np.ndarray | None = None,
    fraction: float = FINAL_FRACTION,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> FinalStat:
    """:func:`~assistrl.analysis.stats.final_stat` over every member (no top-half selection): the mean of all members'
    finite values over all repeats and the final window, with its bootstrap 95% CI."""
    v = _as_rtm(values)
    return final_stat(v, np.ones(v.shape, dtype=bool), iterations=iterations, fraction=fraction,
                      n_resamples=n_resamples, random_state=random_state)
