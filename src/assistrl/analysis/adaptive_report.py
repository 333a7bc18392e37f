"""The adaptive section of ``REPORT.md``: the adaptive schedule against PBT at equal compute (not a claim).

When the inputs hold an adaptive-schedule figure (``assistrl reproduce adaptive``: a figure named
``adaptive`` or ``adaptive-<...>``), a section :data:`ADAPTIVE_SECTION` follows the claims: for each of
:data:`ADAPTIVE_VARIANTS` the speed and final value of the top half and of the population mean, and
sentences comparing ``adaptive``'s final CIs with ``pbt``'s and ``no-assist``'s (:func:`adaptive_figure`,
:func:`adaptive_sentences`). It changes no verdict.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .claims import NOT_RUN
from .fmt import fmt_ci, fmt_num, md_cell
from .groups import population_final, population_mean
from .io import RunData, is_goal_env
from .plots import PlotFile, is_adaptive_figure
from .stats import (
    FINAL_FRACTION,
    GOAL_SUCCESS_THRESHOLD,
    N_RESAMPLES,
    RANDOM_STATE,
    FinalStat,
    compare_ci,
    first_reach,
    threshold_for,
    top_half_final,
    top_half_mean,
)

__all__ = ["ADAPTIVE_SECTION", "ADAPTIVE_VARIANTS", "AdaptiveFigure", "AdaptiveRow", "adaptive_figure",
           "adaptive_metric", "adaptive_section", "adaptive_sentences"]

#: the loaded runs, ``{figure: {variant: RunData}}``
Figures = Mapping[str, Mapping[str, RunData]]

#: Title of the REPORT.md section written for an ``adaptive`` figure (``assistrl reproduce adaptive``).
ADAPTIVE_SECTION = "Adaptive schedule vs PBT at equal compute"
#: Rows of that section's table, in order (a figure's other variants follow them).
ADAPTIVE_VARIANTS = ("no-assist", "adaptive", "pbt-no-assist", "pbt")
#: The schedule of each variant of :data:`ADAPTIVE_VARIANTS`, used when no variant has that name.
_ADAPTIVE_SCHEDULES = {"no-assist": "none", "adaptive": "adaptive", "pbt-no-assist": "pbt-no-assist", "pbt": "pbt"}
#: The variants adaptive is compared with in the section's sentences.
_ADAPTIVE_RIVALS = ("pbt", "no-assist")


@dataclass(frozen=True)
class AdaptiveRow:
    """One variant of the adaptive section's table (``ran`` false: the variant is not in the inputs).

    Attributes:
        name: the variant.
        ran: whether its run folder is among the inputs (if not, every other field is ``None``).
        schedule: its schedule.
        top_reach, pop_reach: first iteration the top-half mean / the population mean of the metric
            reaches the threshold (``None``: never).
        top_final, pop_final: final top-half / population mean of the metric with its 95% CI.
    """

    name: str
    ran: bool
    schedule: str | None = None
    top_reach: int | None = None
    top_final: FinalStat | None = None
    pop_reach: int | None = None
    pop_final: FinalStat | None = None


@dataclass(frozen=True)
class AdaptiveFigure:
    """The numbers of the adaptive section for one figure: its metric, threshold and table rows."""

    figure: str
    env: str
    algo: str
    metric: str
    threshold: float
    rows: tuple[AdaptiveRow, ...]

    def row(self, name: str) -> AdaptiveRow | None:
        """The row of variant ``name`` (``None`` if the table has none)."""
        return next((r for r in self.rows if r.name == name), None)


def adaptive_metric(env: str, thresholds: Mapping[str, tuple[str, float]] | None = None) -> tuple[str, float]:
    """``(column, threshold)`` of the adaptive section for ``env``: the speed statistic of claim 1
    (:func:`~assistrl.analysis.stats.threshold_for`); an env without one gets ``eval_success >= 0.5``
    if it is a goal environment (:func:`~assistrl.analysis.io.is_goal_env`), else ``eval_return >=
    100``.

    >>> adaptive_metric("LunarLander-v3"), adaptive_metric("FetchReach-v4"), adaptive_metric("FetchPush-v4")
    (('eval_return', 100.0), ('eval_success', 0.5), ('eval_success', 0.5))
    """
    column, thr = threshold_for(env, thresholds)
    if thr is not None:
        return column, thr
    return GOAL_SUCCESS_THRESHOLD if is_goal_env(env) else ("eval_return", 100.0)


def _adaptive_run(variants: Mapping[str, RunData], name: str) -> RunData | None:
    if name in variants:
        return variants[name]
    schedule = _ADAPTIVE_SCHEDULES.get(name)
    taken = set(ADAPTIVE_VARIANTS)
    return next((r for n, r in variants.items() if n not in taken and r.schedule == schedule), None)


def adaptive_figure(
    figure: str,
    variants: Mapping[str, RunData],
    *,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    fraction: float = FINAL_FRACTION,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> AdaptiveFigure:
    """The adaptive section's numbers for one figure's variants (``{name: run}``).

    The metric is :func:`adaptive_metric` of the env of the ``adaptive`` variant (else of the first
    variant). Top half as in claim 1 (ranked by ``eval_return`` at every iteration); population mean:
    every member (:func:`~assistrl.analysis.groups.population_mean`,
    :func:`~assistrl.analysis.groups.population_final`). Final values: final window (last 10%), pooled
    over repeats, bootstrap 95% CI. A variant of :data:`ADAPTIVE_VARIANTS` absent from ``variants`` gets
    a row with ``ran=False``; other variants follow in their order.
    """
    chosen = {n: _adaptive_run(variants, n) for n in ADAPTIVE_VARIANTS}
    used = {id(r) for r in chosen.values() if r is not None}
    extra = {n: r for n, r in variants.items() if id(r) not in used}
    present = [r for r in (*chosen.values(), *extra.values()) if r is not None]
    ref = chosen["adaptive"] or (present[0] if present else None)
    env = ref.env if ref is not None else ""
    metric, thr = adaptive_metric(env, thresholds)
    rows = []
    for name, run in (*chosen.items(), *extra.items()):
        if run is None:
            rows.append(AdaptiveRow(name, False))
            continue
        values, ev, its = run.grid(metric), run.grid("eval_return"), run.iterations
        kw: dict[str, Any] = dict(iterations=its, fraction=fraction, n_resamples=n_resamples,
                                  random_state=random_state)
        rows.append(AdaptiveRow(
            name, True, run.schedule,
            top_reach=first_reach(top_half_mean(values, ev), thr, its),
            top_final=top_half_final(values, ev, **kw),
            pop_reach=first_reach(population_mean(values), thr, its),
            pop_final=population_final(values, **kw),
        ))
    return AdaptiveFigure(figure, env, ref.algo if ref is not None else "", metric, thr, tuple(rows))


def _metric_name(metric: str) -> str:
    return metric.replace("_", " ")


def _digits(metric: str) -> int:
    return 2 if metric == "eval_success" else 1


def adaptive_sentences(fig: AdaptiveFigure) -> list[str]:
    """One sentence per (top half / population mean) x (``pbt`` / ``no-assist``): how ``adaptive``'s
    final value compares with the other's, from their 95% CIs (:func:`~assistrl.analysis.stats.compare_ci`:
    worse iff adaptive's upper bound < the other's lower bound, better iff its lower bound > the other's
    upper bound, else not distinguishable)."""
    d, what = _digits(fig.metric), _metric_name(fig.metric)
    ad = fig.row("adaptive")
    out = []
    for label, field in (("Top half", "top_final"), ("Population mean", "pop_final")):
        for rival in _ADAPTIVE_RIVALS:
            other = fig.row(rival)
            head = f"{label}, final {what}: adaptive vs {rival}"
            missing = [n for n, r in (("adaptive", ad), (rival, other)) if r is None or not r.ran]
            if missing:
                out.append(f"{head}: not compared ({' and '.join(missing)} not run).")
                continue
            a, b = getattr(ad, field), getattr(other, field)
            if not all(math.isfinite(x) for x in (a.low, a.high, b.low, b.high)):
                out.append(f"{head}: not compared (no finite final values).")
                continue
            verdict = compare_ci(a, b)
            if verdict == "worse":
                out.append(f"{label}, final {what}: adaptive {fmt_ci(a, d)} is worse than {rival} {fmt_ci(b, d)}: "
                           f"its upper bound {fmt_num(a.high, d)} is below {rival}'s lower bound {fmt_num(b.low, d)}.")
            elif verdict == "better":
                out.append(f"{label}, final {what}: adaptive {fmt_ci(a, d)} is better than {rival} {fmt_ci(b, d)}: "
                           f"its lower bound {fmt_num(a.low, d)} is above {rival}'s upper bound {fmt_num(b.high, d)}.")
            else:
                out.append(f"{label}, final {what}: adaptive {fmt_ci(a, d)} and {rival} {fmt_ci(b, d)} are not "
                           "distinguishable: their 95% intervals overlap.")
    return out


def _adaptive_table(fig: AdaptiveFigure) -> list[str]:
    d, what = _digits(fig.metric), _metric_name(fig.metric)
    reach = f"first iteration with {what} >= {fig.threshold:g}"
    lines = [
        f"| variant | schedule | top half: {reach} | top half: final {what} [95% CI] | population mean: {reach} "
        f"| population mean: final {what} [95% CI] |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in fig.rows:
        if not r.ran:
            cells = [r.name] + [NOT_RUN] * 5
        else:
            assert r.top_final is not None and r.pop_final is not None
            cells = [r.name, r.schedule or "?",
                     "never" if r.top_reach is None else str(r.top_reach), fmt_ci(r.top_final, d),
                     "never" if r.pop_reach is None else str(r.pop_reach), fmt_ci(r.pop_final, d)]
        lines.append("| " + " | ".join(md_cell(c) for c in cells) + " |")
    return lines


def _windows(fig: AdaptiveFigure) -> str:
    spans: dict[tuple[int, int], list[str]] = {}
    for r in fig.rows:
        if r.ran and r.top_final is not None:
            spans.setdefault((r.top_final.first, r.top_final.last), []).append(r.name)
    def span(a: int, b: int) -> str:
        return f"iteration {a}" if a == b else f"iterations {a}-{b}"

    if len(spans) == 1:
        (a, b), = spans
        return span(a, b)
    return "; ".join(f"{span(a, b)} ({', '.join(names)})" for (a, b), names in spans.items()) or "no iterations"


def _compute_text(variants: Mapping[str, RunData]) -> str:
    """Whether the figure's variants ran at equal compute, from their configs and results."""
    def budget(run: RunData) -> tuple[str, ...]:
        c, (n_rep, n_it, n_mem) = run.config, run.shape
        return (str(c.get("population", n_mem)), str(c.get("iterations", n_it)), str(c.get("steps_per_iteration", "?")),
                str(c.get("repeats", n_rep)))

    sizes = {budget(r) for r in variants.values()}
    if len(sizes) == 1:
        pop, its, steps, reps = next(iter(sizes))
        return (f"Equal compute: every variant present ran {pop} members x {its} iterations x {steps} steps per "
                f"iteration, {reps} repeat(s).")
    each = "; ".join(f"{n}: {'/'.join(budget(r))}" for n, r in variants.items())
    return f"Not equal compute: members/iterations/steps per iteration/repeats differ ({each})."


def adaptive_section(
    figs: Figures,
    *,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
    plots: Sequence[PlotFile] = (),
    base: Path | None = None,
) -> list[str]:
    """Markdown lines of the :data:`ADAPTIVE_SECTION` section, one subsection per adaptive figure
    (``adaptive``, ``adaptive-<...>``) in ``figs``; ``[]`` if there is none. Not one of the claims."""
    labels = [f for f in figs if is_adaptive_figure(f)]
    if not labels:
        return []
    lines = [f"## {ADAPTIVE_SECTION}", "",
             "Not one of the paper's claims (the claims above do not use these runs): the population-free adaptive "
             "schedule (`adaptive`: each member learns its own alpha from its own alpha-0 evaluations; no selection, "
             "no exploit) against PBT with and without assist and plain training without assist.", ""]
    for label in labels:
        fig = adaptive_figure(label, figs[label], thresholds=thresholds, n_resamples=n_resamples,
                              random_state=random_state)
        what = _metric_name(fig.metric)
        env = ", ".join(x for x in (fig.env, fig.algo.upper()) if x) or "env unknown"
        lines += [f"### {label} ({env})", ""]
        lines.append(
            f"First iteration: the first iteration (0-based) at which the curve reaches {what} >= {fig.threshold:g} "
            '("never" if it does not). '
            f"Final: the mean {what} over {_windows(fig)} (the last {FINAL_FRACTION:.0%} of iterations), "
            f"pooled over repeats, with a bootstrap 95% CI ({n_resamples} resamples), as in claim 1. Top half: at each "
            "iteration the best half of the members ranked by eval return, as in claim 1. Population mean: every "
            "member, so no variant is credited for PBT's selection."
        )
        lines += ["", _compute_text(figs[label]), "", *_adaptive_table(fig), ""]
        lines.append("Comparisons of the final values' 95% CIs (worse: adaptive's upper bound is below the "
                     "other's lower bound; better: adaptive's lower bound is above the other's upper bound; "
                     "otherwise not distinguishable):")
        lines += ["", *(f"- {t}" for t in adaptive_sentences(fig)), ""]
        alpha = [p for p in plots if p.figure == label and p.kind == "alpha"]
        if alpha and base is not None:
            rel = Path(os.path.relpath(alpha[0].path, base)).as_posix()
            lines += [f"Assist schedules: [{Path(rel).name}]({rel}) (under Figures below).", ""]
    return lines
