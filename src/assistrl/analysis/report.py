"""``REPORT.md``: what was run, the plots, and a verdict on each of the paper's claims.

Every verdict is ``held``, ``not held`` or ``not run`` and comes from a *pure* function of the
measured numbers (``claim_1`` ... ``claim_8``), so it can be checked on synthetic numbers;
:func:`evaluate_claims` only extracts those numbers from run folders. The decision statistics are
those of :mod:`assistrl.analysis.stats` (see :data:`~assistrl.analysis.stats.STATISTIC_DEFINITIONS`);
the claim-specific definitions are in :data:`CLAIM_DEFINITIONS`.

When the inputs hold an adaptive-schedule figure (``assistrl reproduce adaptive``: a figure named
``adaptive`` or ``adaptive-<...>``), a section :data:`ADAPTIVE_SECTION` follows the claims: for each of
:data:`ADAPTIVE_VARIANTS` the speed and final value of the top half and of the population mean, and
sentences comparing ``adaptive``'s final CIs with ``pbt``'s and ``no-assist``'s (:func:`adaptive_figure`,
:func:`adaptive_sentences`). It is not a claim and changes no verdict.

When the inputs hold an ablation of fig1, fig3 or fig4 (another reading of the assist, docs/assist.md), a
section :data:`READINGS_SECTION` puts the claim's sub-parts side by side, one column per reading
(:func:`readings_section`), including the paper figure restricted to the ablations' repeats when it has
more of them; every cell uses the claims table's rule.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .io import PathArg, RunData, base_figure, group_by_figure, load_figure_meta, load_runs
from .plots import PlotFile, is_adaptive_figure, plot_figures
from .stats import (
    DEFAULT_THRESHOLDS,
    FINAL_FRACTION,
    MIN_LEAD,
    N_RESAMPLES,
    RANDOM_STATE,
    STATISTIC_DEFINITIONS,
    FinalStat,
    VariantSummary,
    alpha_groups,
    beats_reason,
    compare_ci,
    final_window,
    first_reach,
    group_final,
    group_mean,
    population_final,
    population_mean,
    step_switch_iteration,
    summarize_variant,
    threshold_for,
    top_half_final,
    top_half_mean,
    top_half_median,
)

__all__ = [
    "ADAPTIVE_SECTION",
    "ADAPTIVE_VARIANTS",
    "AdaptiveFigure",
    "AdaptiveRow",
    "CLAIMS",
    "CLAIM_DEFINITIONS",
    "HELD",
    "NOT_HELD",
    "NOT_RUN",
    "RETURN_MARGIN",
    "CLAIM_4_PARTS",
    "CLAIM_5_PARTS",
    "ClaimPart",
    "ClaimResult",
    "GroupFinal",
    "READINGS",
    "READINGS_SECTION",
    "StepGroup",
    "adaptive_figure",
    "adaptive_metric",
    "adaptive_section",
    "adaptive_sentences",
    "claim_1",
    "claim_2",
    "claim_3",
    "claim_4",
    "claim_5",
    "claim_6",
    "claim_7",
    "claim_8",
    "check_claims_1_2",
    "check_claim_4",
    "check_claim_5",
    "evaluate_claims",
    "readings_section",
    "write_report",
]

HELD = "held"
NOT_HELD = "not held"
NOT_RUN = "not run"

#: Margin, in return units (LunarLander), used by claims 4 and 5.
RETURN_MARGIN = 50.0
#: Claim 6: the success threshold must be reached at an iteration index below this (0-based).
FETCH_WITHIN = 60
#: Claim 8: the agent "starts to succeed" when the top-half mean eval_success first reaches this
#: (rule v1), or the population mean eval_success (rule v2, see CLAIM_DEFINITIONS).
SUCCESS_ONSET = 0.1
#: Claim 5: iterations averaged just before / just after the switch.
SWITCH_WINDOW = 3
#: Title of the REPORT.md section that puts a figure and its ablations side by side.
READINGS_SECTION = "Claims by reading of the assist"

#: The paper's claims: number -> (figure(s), statement).
CLAIMS: dict[int, tuple[str, str]] = {
    1: ("fig1", "PBT with assist (pbt) learns LunarLander faster and ends higher than PPO without assist (no-assist)."),
    2: ("fig1", "The learned schedule starts with a small alpha, rises around iterations 10-20, then falls near the end."),
    3: ("fig2 (+fig1)", "PBT without assist (pbt-no-assist) already beats plain PPO (no-assist), and PBT with assist (pbt) still beats pbt-no-assist."),
    4: ("fig4", "Constant alpha >= 0.1 gives high training return but transfers badly to alpha 0; alpha 1 does worse than 0.1 even with assist on; a tiny constant alpha 1e-4 modestly helps."),
    5: ("fig3", "With assist switched off halfway, high-assist policies (alpha >= 0.1) collapse, while small-assist ones (alpha <= 1e-3) carry on."),
    6: ("fig5", "On sparse FetchReach, PPO with assist (pbt) learns to reach within 60 iterations; without assist (no-assist) it fails."),
    7: ("fig6", "DDPG with assist (pbt) learns sparse FetchReach (compared with no-assist)."),
    8: ("fig5", "The FetchReach schedule starts small, rises as the agent starts to succeed, then falls."),
}

CLAIM_DEFINITIONS = f"""\
* **Claim 1** held iff `pbt` beats `no-assist` (fig1).
* **Claim 2** on the fig1 `pbt` curve `a(t)` = median alpha of the top half (pooled over repeats):
  `early` = mean of `a` over iterations 0-4, `rise` = mean over iterations 10-20 (inclusive), `late` =
  mean over the final window (last 10%). Held iff `rise > early` and `late < max(a over 10-20)`.
  `not run` if the run is too short for the final window to start after iteration 20.
* **Claim 3** held iff `pbt-no-assist` beats `no-assist` AND `pbt` beats `pbt-no-assist`. Variants are
  taken from fig2, falling back to fig1 for `no-assist` and `pbt`; `not run` without `pbt-no-assist`
  and `no-assist`.
* **Claim 4** (fig4, schedule `constant`, groups by assigned alpha, all members, final = final-window
  mean): (a) every group with alpha >= 0.1 has train final - eval final > {RETURN_MARGIN:g} and eval final <
  eval final of the alpha 0 group; (b) train final of alpha 1 < train final of alpha 0.1; (c) eval final of
  alpha 1e-4 > eval final of alpha 0. Held iff all sub-parts hold; `not held` if any fails; `not run` if
  none fails but a needed group is absent.
* **Claim 5** (fig3, schedule `step`, switch iteration `s` = `step_until`, groups by assigned alpha, curves
  = group means): `train_before` / `eval_before` = mean over iterations s-{SWITCH_WINDOW}..s-1, `eval_after` =
  mean eval return over iterations s..s+{SWITCH_WINDOW - 1}. A group with alpha >= 0.1 *collapses* iff
  `eval_after < train_before - {RETURN_MARGIN:g}`; a group with alpha <= 1e-3 (alpha 0 included) *carries on* iff
  `eval_after >= eval_before - {RETURN_MARGIN:g}`. Held iff every high group collapses and every small group
  carries on; `not run` without at least one group of each kind.
* **Claim 6** held iff fig5 `pbt` reaches top-half mean eval_success >= 0.5 at an iteration < {FETCH_WITHIN}
  (0-based, i.e. within {FETCH_WITHIN} iterations) and `no-assist` never does.
* **Claim 7** held iff fig6 `pbt` reaches top-half mean eval_success >= 0.5; `no-assist` is reported for
  comparison, not required.
* **Claim 8** on the fig5 `pbt` curves (and, with the same rules, on fig6's): `early` = mean median-alpha
  over iterations 0-4; `peak` = max median-alpha over iterations max(5, t_on-5)..t_on+5; `late` = mean over
  the final window. Held iff the agent starts to succeed, `peak > early` and `late < peak`. Two rules for
  the onset `t_on`, both reported:
  * **rule v1** (the first rule): the first iteration at which the *top-half* mean eval_success reaches
    {SUCCESS_ONSET:g}. Selection alone can meet it: the top half of 16 untrained FetchReach policies, ranked
    by their own 10 evaluation episodes, already succeeds 14% of the time, so v1 put fig5's onset at 0.
  * **rule v2** (written down on 2026-12-14, before fig6 had any result and without new fig5 runs): the
    first iteration at which the *population mean* eval_success (every member, pooled over repeats)
    reaches {SUCCESS_ONSET:g}. Ranking cannot lift a mean over all members, so an onset under v2 means that
    the population as a whole has started to succeed. The population mean of the same variant at
    iteration 0 (untrained policies) is reported beside it.
* **Ablations** (`fig1-<reading>`, `fig4-<reading>`, `fig3-<reading>`, e.g. `fig4-impulse`: the figure's
  experiment with another reading of the assist, docs/assist.md): claims 1 and 2 are checked on every
  `fig1-*` figure, claim 4 on every `fig4-*` figure and claim 5 on every `fig3-*` figure with the
  definitions above, each in a row of its own (its figure column names the ablation) right after the
  claim's row for the paper's figure; the section "{READINGS_SECTION}" puts them side by side.
* Margins are in return units: {RETURN_MARGIN:g} for LunarLander, a quarter of the 200 points at which LunarLander counts as solved.
"""


@dataclass(frozen=True)
class ClaimResult:
    """One row of the claims table.

    Attributes:
        number: claim number (1-8, see :data:`CLAIMS`).
        claim: the statement tested.
        figures: which figure(s) it needs (for a claim checked on an ablation, the ablation's label).
        verdict: ``held``, ``not held`` or ``not run``.
        measured: the numbers the verdict follows from (one line).
        details: extra lines (sub-parts, reasons).
        parts: the claim's sub-parts with their own verdicts (claims 4 and 5; empty for the others).
    """

    number: int
    claim: str
    figures: str
    verdict: str
    measured: str
    details: tuple[str, ...] = ()
    parts: tuple[ClaimPart, ...] = ()


@dataclass(frozen=True)
class ClaimPart:
    """One sub-part of a claim that has several (claim 4: (a), (b), (c); claim 5: (i), (ii)).

    Attributes:
        name: ``"(a)"``, ...; statement: what the part asserts; verdict: its own verdict;
        numbers: the numbers it follows from, short enough for a table cell.
    """

    name: str
    statement: str
    verdict: str
    numbers: str


@dataclass(frozen=True)
class GroupFinal:
    """Final performance of one assigned-alpha group (claim 4)."""

    alpha: float
    eval_final: FinalStat
    train_final: FinalStat


@dataclass(frozen=True)
class StepGroup:
    """Returns of one assigned-alpha group around the switch of a step schedule (claim 5)."""

    alpha: float
    train_before: float
    eval_before: float
    eval_after: float


def _result(n: int, verdict: str, measured: str, details: Iterable[str] = (), figure: str | None = None,
            parts: Iterable[ClaimPart] = ()) -> ClaimResult:
    fig, text = CLAIMS[n]
    return ClaimResult(n, text, figure or fig, verdict, measured, tuple(details), tuple(parts))


def _f(x: float | None, digits: int = 1) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    if x != 0 and abs(x) < 10 ** (-digits):
        return f"{x:.2g}"
    return f"{x:.{digits}f}"


def _ci(s: FinalStat, digits: int = 1) -> str:
    return f"{_f(s.mean, digits)} [{_f(s.low, digits)}, {_f(s.high, digits)}]"


def _reach(v: VariantSummary) -> str:
    what = "success" if v.speed_metric == "eval_success" else "return"
    thr = "no threshold" if v.threshold is None else f"{what} >= {v.threshold:g}"
    return f"{thr} at iteration {v.reach}" if v.reach is not None else f"{thr} never"


def _summary_text(v: VariantSummary) -> str:
    text = f"{v.name}: final eval return {_ci(v.final)} (iterations {v.final.first}-{v.final.last}), {_reach(v)}"
    if v.final_success is not None:
        text += f", final success {_ci(v.final_success, 2)}"
    return text


def _beats_text(a: VariantSummary, b: VariantSummary, min_lead: int) -> tuple[bool, str]:
    why = beats_reason(a, b, min_lead)
    return why is not None, (f"{a.name} beats {b.name} ({why})" if why else f"{a.name} does not beat {b.name}")


# ------------------------------------------------------------------------------- pure verdicts
def claim_1(pbt: VariantSummary | None, no_assist: VariantSummary | None, min_lead: int = MIN_LEAD,
            figure: str = "fig1") -> ClaimResult:
    """Claim 1: held iff ``pbt`` beats ``no_assist``; ``not run`` if either is missing.
    ``figure``: the figure the variants come from, ``fig1`` or an ablation of it (``fig1-impulse``)."""
    if pbt is None or no_assist is None:
        missing = [n for n, v in (("pbt", pbt), ("no-assist", no_assist)) if v is None]
        return _result(1, NOT_RUN, f"{figure} variant(s) absent: {', '.join(missing)}", figure=figure)
    ok, text = _beats_text(pbt, no_assist, min_lead)
    return _result(1, HELD if ok else NOT_HELD, f"{_summary_text(pbt)}; {_summary_text(no_assist)}; {text}", figure=figure)


def _window_mean(curve: np.ndarray, its: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """Mean and max of ``curve`` over iterations ``lo..hi`` inclusive (NaN if empty)."""
    sel = (its >= lo) & (its <= hi) & np.isfinite(curve)
    if not sel.any():
        return math.nan, math.nan
    return float(np.mean(curve[sel])), float(np.max(curve[sel]))


def claim_2(
    alpha_curve: np.ndarray | None,
    iterations: np.ndarray | None = None,
    *,
    early: tuple[int, int] = (0, 4),
    rise: tuple[int, int] = (10, 20),
    fraction: float = FINAL_FRACTION,
    figure: str = "fig1",
) -> ClaimResult:
    """Claim 2 on the median top-half alpha curve: ``rise mean > early mean`` and ``late mean < rise max``.

    Windows are inclusive iteration ranges; ``late`` is the final window. ``not run`` if there is no
    curve or the final window does not start after ``rise``. ``figure``: as for :func:`claim_1`.
    """
    if alpha_curve is None:
        return _result(2, NOT_RUN, f"{figure} variant pbt absent", figure=figure)
    c = np.asarray(alpha_curve, dtype=float)
    its = np.arange(c.size) if iterations is None else np.asarray(iterations, dtype=float)
    w = final_window(c.size, fraction)
    if c.size == 0 or its[w][0] <= rise[1]:
        return _result(2, NOT_RUN, f"run has {c.size} iterations; the final window must start after iteration {rise[1]}",
                       figure=figure)
    e_mean, _ = _window_mean(c, its, *early)
    r_mean, r_max = _window_mean(c, its, *rise)
    late = float(np.nanmean(c[w])) if np.isfinite(c[w]).any() else math.nan
    rises, falls = r_mean > e_mean, late < r_max
    measured = (
        f"median top-half alpha: iterations {early[0]}-{early[1]} mean {_f(e_mean, 4)}; {rise[0]}-{rise[1]} mean {_f(r_mean, 4)}, "
        f"max {_f(r_max, 4)}; last {w.stop - w.start} iterations mean {_f(late, 4)}"
    )
    details = [f"rises (window mean > early mean): {rises}", f"falls (late mean < window max): {falls}"]
    return _result(2, HELD if rises and falls else NOT_HELD, measured, details, figure=figure)


def claim_3(
    pbt_no_assist: VariantSummary | None,
    no_assist: VariantSummary | None,
    pbt: VariantSummary | None,
    min_lead: int = MIN_LEAD,
) -> ClaimResult:
    """Claim 3: held iff ``pbt_no_assist`` beats ``no_assist`` and ``pbt`` beats ``pbt_no_assist``."""
    if pbt_no_assist is None or no_assist is None:
        missing = [n for n, v in (("pbt-no-assist (fig2)", pbt_no_assist), ("no-assist (fig2 or fig1)", no_assist)) if v is None]
        return _result(3, NOT_RUN, f"absent: {', '.join(missing)}")
    ok1, t1 = _beats_text(pbt_no_assist, no_assist, min_lead)
    parts = [_summary_text(pbt_no_assist), _summary_text(no_assist), t1]
    if pbt is None:
        return _result(3, NOT_HELD if not ok1 else NOT_RUN, "; ".join(parts + ["pbt absent"]))
    ok2, t2 = _beats_text(pbt, pbt_no_assist, min_lead)
    parts[2:2] = [_summary_text(pbt)]
    return _result(3, HELD if ok1 and ok2 else NOT_HELD, "; ".join(parts + [t2]), [f"part 1: {t1}", f"part 2: {t2}"])


def _find(groups: Mapping[float, object], alpha: float) -> object | None:
    for k, g in groups.items():
        if math.isclose(k, alpha, rel_tol=1e-3, abs_tol=1e-12):
            return g
    return None


def _combine(verdicts: Sequence[str]) -> str:
    if NOT_HELD in verdicts:
        return NOT_HELD
    if NOT_RUN in verdicts:
        return NOT_RUN
    return HELD


#: Claim 4's sub-parts, as :class:`ClaimPart` statements.
CLAIM_4_PARTS = {
    "(a)": "alpha >= 0.1 trains well and transfers badly",
    "(b)": "alpha 1 trains worse than alpha 0.1",
    "(c)": "alpha 1e-4 evaluates above alpha 0",
}
#: Claim 5's sub-parts.
CLAIM_5_PARTS = {
    "(i)": "alpha >= 0.1 collapses when the assist is switched off",
    "(ii)": "alpha <= 1e-3 carries on",
}


def claim_4(groups: Mapping[float, GroupFinal] | None, margin: float = RETURN_MARGIN, figure: str = "fig4") -> ClaimResult:
    """Claim 4 (constant assist) from each assigned-alpha group's final eval and train returns.

    Sub-parts: (a) alpha >= 0.1 groups: ``train - eval > margin`` and ``eval < eval(alpha 0)``;
    (b) ``train(1) < train(0.1)``; (c) ``eval(1e-4) > eval(0)``. Held iff all hold; ``not held`` if
    one fails (the details say which); ``not run`` if none fails but a needed group is absent.
    ``figure``: the figure the groups come from, ``fig4`` or an ablation of it (``fig4-impulse``).
    """
    if not groups:
        return _result(4, NOT_RUN, f"{figure} (schedule constant) absent", figure=figure)
    g0 = _find(groups, 0.0)
    parts: list[ClaimPart] = []
    texts: list[str] = []
    high = [g for a, g in sorted(groups.items()) if a >= 0.1 - 1e-12]
    if not high or g0 is None:
        why = "needs alpha 0 and at least one alpha >= 0.1 group"
        parts.append(ClaimPart("(a)", CLAIM_4_PARTS["(a)"], NOT_RUN, why))
        texts.append(why)
    else:
        assert isinstance(g0, GroupFinal)
        bits, short, ok = [], [], True
        for g in high:
            gap = g.train_final.mean - g.eval_final.mean
            good = gap > margin and g.eval_final.mean < g0.eval_final.mean
            ok &= good
            bits.append(
                f"alpha {g.alpha:g}: train {_f(g.train_final.mean)} - eval {_f(g.eval_final.mean)} = {_f(gap)} "
                f"(> {margin:g}? {gap > margin}), eval < alpha-0 eval {_f(g0.eval_final.mean)}? {g.eval_final.mean < g0.eval_final.mean}"
            )
            short.append(f"alpha {g.alpha:g} trains {_f(g.train_final.mean)}, evaluates {_f(g.eval_final.mean)}")
        parts.append(ClaimPart("(a)", CLAIM_4_PARTS["(a)"], HELD if ok else NOT_HELD,
                               "; ".join(short) + f" (alpha 0 evaluates {_f(g0.eval_final.mean)})"))
        texts.append("; ".join(bits))
    g1, g01 = _find(groups, 1.0), _find(groups, 0.1)
    if isinstance(g1, GroupFinal) and isinstance(g01, GroupFinal):
        ok = g1.train_final.mean < g01.train_final.mean
        text = f"train final alpha 1 {_ci(g1.train_final)} vs alpha 0.1 {_ci(g01.train_final)}"
        parts.append(ClaimPart("(b)", CLAIM_4_PARTS["(b)"], HELD if ok else NOT_HELD, text.replace("train final ", "trains: ")))
    else:
        text = "needs alpha 1 and alpha 0.1 groups"
        parts.append(ClaimPart("(b)", CLAIM_4_PARTS["(b)"], NOT_RUN, text))
    texts.append(text)
    g4 = _find(groups, 1e-4)
    if isinstance(g4, GroupFinal) and isinstance(g0, GroupFinal):
        ok = g4.eval_final.mean > g0.eval_final.mean
        text = f"eval final alpha 1e-4 {_ci(g4.eval_final)} vs alpha 0 {_ci(g0.eval_final)}"
        parts.append(ClaimPart("(c)", CLAIM_4_PARTS["(c)"], HELD if ok else NOT_HELD, text.replace("eval final ", "evaluates: ")))
    else:
        text = "needs alpha 1e-4 and alpha 0 groups"
        parts.append(ClaimPart("(c)", CLAIM_4_PARTS["(c)"], NOT_RUN, text))
    texts.append(text)
    verdict = _combine([p.verdict for p in parts])
    failed = [p.name for p in parts if p.verdict == NOT_HELD]
    measured = "; ".join(f"{p.name} {p.verdict}" for p in parts)
    if failed:
        measured += f" (failed: {', '.join(failed)})"
    return _result(4, verdict, measured, [f"{p.name} {p.verdict}: {t}" for p, t in zip(parts, texts)], figure=figure,
                   parts=parts)


def claim_5(groups: Mapping[float, StepGroup] | None, step_until: int | None = None, margin: float = RETURN_MARGIN,
            figure: str = "fig3") -> ClaimResult:
    """Claim 5 (step schedule) from each group's returns around the switch.

    High groups (alpha >= 0.1) collapse iff ``eval_after < train_before - margin``; small groups
    (alpha <= 1e-3) carry on iff ``eval_after >= eval_before - margin``. Held iff all high groups
    collapse and all small groups carry on; ``not run`` without a group of each kind.
    ``figure``: the figure the groups come from, ``fig3`` or an ablation of it (``fig3-impulse``).
    """
    if not groups:
        return _result(5, NOT_RUN, f"{figure} (schedule step) absent", figure=figure)
    high = [g for a, g in sorted(groups.items()) if a >= 0.1 - 1e-12]
    small = [g for a, g in sorted(groups.items()) if a <= 1e-3 + 1e-12]
    where = f"switch at iteration {step_until}" if step_until is not None else "switch iteration unknown"
    if not high or not small:
        return _result(5, NOT_RUN, f"{where}; needs at least one alpha >= 0.1 and one alpha <= 1e-3 group", figure=figure)
    details: list[str] = []
    ok_high, ok_small, short_high, short_small = True, True, [], []
    for g in high:
        c = g.eval_after < g.train_before - margin
        ok_high &= c
        details.append(f"alpha {g.alpha:g}: train before {_f(g.train_before)}, eval after {_f(g.eval_after)}: collapses {c}")
        short_high.append(f"alpha {g.alpha:g} trains {_f(g.train_before)} before, evaluates {_f(g.eval_after)} after")
    for g in small:
        c = g.eval_after >= g.eval_before - margin
        ok_small &= c
        details.append(f"alpha {g.alpha:g}: eval before {_f(g.eval_before)}, eval after {_f(g.eval_after)}: carries on {c}")
        short_small.append(f"alpha {g.alpha:g} evaluates {_f(g.eval_before)} before, {_f(g.eval_after)} after")
    parts = [ClaimPart("(i)", CLAIM_5_PARTS["(i)"], HELD if ok_high else NOT_HELD, "; ".join(short_high)),
             ClaimPart("(ii)", CLAIM_5_PARTS["(ii)"], HELD if ok_small else NOT_HELD, "; ".join(short_small))]
    return _result(5, HELD if ok_high and ok_small else NOT_HELD, f"{where}; " + "; ".join(details), details,
                   figure=figure, parts=parts)


def claim_6(pbt: VariantSummary | None, no_assist: VariantSummary | None, within: int = FETCH_WITHIN) -> ClaimResult:
    """Claim 6: held iff ``pbt`` reaches the success threshold at an iteration ``< within`` and ``no_assist`` never does."""
    if pbt is None or no_assist is None:
        missing = [n for n, v in (("pbt", pbt), ("no-assist", no_assist)) if v is None]
        return _result(6, NOT_RUN, f"fig5 variant(s) absent: {', '.join(missing)}")
    learns = pbt.reach is not None and pbt.reach < within
    fails = no_assist.reach is None
    details = [f"pbt reaches within {within} iterations: {learns}", f"no-assist never reaches: {fails}"]
    return _result(6, HELD if learns and fails else NOT_HELD, f"{_summary_text(pbt)}; {_summary_text(no_assist)}", details)


def claim_7(pbt: VariantSummary | None, no_assist: VariantSummary | None) -> ClaimResult:
    """Claim 7: held iff DDPG ``pbt`` reaches the success threshold (``no_assist`` reported only)."""
    if pbt is None:
        return _result(7, NOT_RUN, "fig6 variant pbt absent")
    other = _summary_text(no_assist) if no_assist is not None else "no-assist not run"
    return _result(7, HELD if pbt.reach is not None else NOT_HELD, f"{_summary_text(pbt)}; {other}")


def claim_8(
    alpha_curve: np.ndarray | None,
    success_curve: np.ndarray | None,
    iterations: np.ndarray | None = None,
    *,
    onset: float = SUCCESS_ONSET,
    early: tuple[int, int] = (0, 4),
    half_width: int = 5,
    fraction: float = FINAL_FRACTION,
    rule: str = "v1",
    figure: str = "fig5",
    baseline: float | None = None,
) -> ClaimResult:
    """Claim 8: with ``t_on`` the first iteration ``success_curve`` reaches ``onset``, held iff
    ``max(alpha over max(5, t_on-5)..t_on+5) > mean(alpha over early)`` and ``mean(alpha, final window) < that max``.

    ``rule`` names the onset rule (``v1``: ``success_curve`` is the top-half mean; ``v2``: the population
    mean, with ``baseline`` its value at iteration 0), see :data:`CLAIM_DEFINITIONS`."""
    what = {"v1": "top-half", "v2": "population-mean"}[rule]
    label = f"{figure} (rule {rule}: {what} onset)"
    if alpha_curve is None or success_curve is None:
        return _result(8, NOT_RUN, f"{figure} variant pbt absent", figure=label)
    a = np.asarray(alpha_curve, dtype=float)
    s = np.asarray(success_curve, dtype=float)
    its = np.arange(a.size) if iterations is None else np.asarray(iterations, dtype=float)
    t_on = first_reach(s, onset, its)
    base = "" if baseline is None else f" (iteration 0: {_f(baseline, 2)})"
    if t_on is None:
        return _result(8, NOT_HELD, f"{what} success never reaches {onset:g}{base}, so the schedule cannot rise with it",
                       figure=label)
    e_mean, _ = _window_mean(a, its, *early)
    lo, hi = max(early[1] + 1, t_on - half_width), t_on + half_width
    _, peak = _window_mean(a, its, lo, hi)
    w = final_window(a.size, fraction)
    late = float(np.nanmean(a[w])) if np.isfinite(a[w]).any() else math.nan
    rises, falls = peak > e_mean, late < peak
    measured = (
        f"{what} success onset (>= {onset:g}) at iteration {t_on}{base}; median top-half alpha: early mean "
        f"{_f(e_mean, 4)}, max over iterations {lo}-{hi} {_f(peak, 4)}, last {w.stop - w.start} iterations mean {_f(late, 4)}"
    )
    return _result(8, HELD if rises and falls else NOT_HELD, measured, [f"rises: {rises}", f"falls: {falls}"],
                   figure=label)


# ------------------------------------------------------------------------- extraction from runs
def _variant(figs: Mapping[str, Mapping[str, RunData]], name: str, *where: str) -> RunData | None:
    for fig in where:
        run = figs.get(fig, {}).get(name)
        if run is not None:
            return run
    return None


def _by_schedule(figs: Mapping[str, Mapping[str, RunData]], fig: str, schedule: str) -> RunData | None:
    for run in figs.get(fig, {}).values():
        if run.schedule == schedule:
            return run
    return None


def _ablations(figs: Mapping[str, Mapping[str, RunData]], of: str) -> list[str]:
    """The ablations of figure ``of`` among ``figs`` (``fig4-impulse``, ... for ``fig4``), in order."""
    return [f for f in figs if f != of and base_figure(f) == of]


def check_claims_1_2(pbt: RunData | None, no_assist: RunData | None, figure: str = "fig1", *,
                     thresholds: Mapping[str, tuple[str, float]] | None = None, n_resamples: int = N_RESAMPLES,
                     random_state: int = RANDOM_STATE) -> list[ClaimResult]:
    """:func:`claim_1` and :func:`claim_2` on a figure's ``pbt`` and ``no-assist`` runs (``None``: not run)."""
    def summary(run: RunData | None) -> VariantSummary | None:
        return None if run is None else summarize_variant(run, thresholds=thresholds, n_resamples=n_resamples,
                                                            random_state=random_state)

    curve = None if pbt is None else top_half_median(pbt.grid("alpha"), pbt.grid("eval_return"))
    return [claim_1(summary(pbt), summary(no_assist), figure=figure),
            claim_2(curve, None if pbt is None else pbt.iterations, figure=figure)]


def check_claim_4(const: RunData | None, figure: str = "fig4", *, margin: float = RETURN_MARGIN,
                  n_resamples: int = N_RESAMPLES, random_state: int = RANDOM_STATE) -> ClaimResult:
    """:func:`claim_4` on a constant-schedule run (``None``: not run), its groups by assigned alpha."""
    groups: dict[float, GroupFinal] | None = None
    if const is not None:
        ev, tr = const.grid("eval_return"), const.grid("train_return")
        groups = {
            a: GroupFinal(
                a,
                group_final(ev, m, iterations=const.iterations, n_resamples=n_resamples, random_state=random_state),
                group_final(tr, m, iterations=const.iterations, n_resamples=n_resamples, random_state=random_state),
            )
            for a, m in alpha_groups(const).items()
        }
    return claim_4(groups, margin, figure=figure)


def check_claim_5(step: RunData | None, figure: str = "fig3", *, margin: float = RETURN_MARGIN,
                  n_resamples: int = N_RESAMPLES, random_state: int = RANDOM_STATE) -> ClaimResult:
    """:func:`claim_5` on a step-schedule run (``None``: not run): each assigned-alpha group's mean
    training and evaluation return over the :data:`SWITCH_WINDOW` iterations before and after the
    switch. (``n_resamples`` and ``random_state`` are accepted for symmetry with
    :func:`check_claim_4`; claim 5 uses no interval.)"""
    groups: dict[float, StepGroup] | None = None
    s: int | None = None
    if step is not None:
        s = step_switch_iteration(step)
        if s is not None:
            its = step.iterations
            before = (its >= s - SWITCH_WINDOW) & (its < s)
            after = (its >= s) & (its < s + SWITCH_WINDOW)
            ev, tr = step.grid("eval_return"), step.grid("train_return")

            def wmean(c: np.ndarray, sel: np.ndarray) -> float:
                v = c[sel]
                v = v[np.isfinite(v)]
                return float(v.mean()) if v.size else math.nan

            groups = {}
            for a, m in alpha_groups(step).items():
                ce, ct = group_mean(ev, m), group_mean(tr, m)
                groups[a] = StepGroup(a, wmean(ct, before), wmean(ce, before), wmean(ce, after))
    return claim_5(groups, s, margin, figure=figure)


def evaluate_claims(
    runs: Sequence[RunData],
    *,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    margin: float = RETURN_MARGIN,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> list[ClaimResult]:
    """Extract each claim's numbers from loaded runs and return the eight verdicts, in claim order,
    plus one row of claims 1 and 2 per ablation of fig1, of claim 4 per ablation of fig4 and of claim 5
    per ablation of fig3 present in ``runs`` (right after the claim's own row; see
    :func:`~assistrl.analysis.io.base_figure`)."""
    figs = group_by_figure(runs)
    cache: dict[Path, VariantSummary] = {}

    def summary(run: RunData | None) -> VariantSummary | None:
        if run is None:
            return None
        if run.path not in cache:
            cache[run.path] = summarize_variant(run, thresholds=thresholds, n_resamples=n_resamples, random_state=random_state)
        return cache[run.path]

    def alpha_curve(run: RunData | None) -> np.ndarray | None:
        return None if run is None else top_half_median(run.grid("alpha"), run.grid("eval_return"))

    out: list[ClaimResult] = []
    for fig in ("fig1", *_ablations(figs, "fig1")):  # an ablation's claims 1-2 right after fig1's
        out += check_claims_1_2(_variant(figs, "pbt", fig), _variant(figs, "no-assist", fig), fig,
                                thresholds=thresholds, n_resamples=n_resamples, random_state=random_state)
    out.sort(key=lambda c: c.number)
    out.append(
        claim_3(
            summary(_variant(figs, "pbt-no-assist", "fig2")),
            summary(_variant(figs, "no-assist", "fig2", "fig1")),
            summary(_variant(figs, "pbt", "fig2", "fig1")),
        )
    )

    # the ablations of a figure (fig4-impulse, ...) get that figure's claim, in rows of their own
    boot = {"margin": margin, "n_resamples": n_resamples, "random_state": random_state}
    for base, check, schedule in (("fig4", check_claim_4, "constant"), ("fig3", check_claim_5, "step")):
        out.extend(check(_by_schedule(figs, f, schedule), f, **boot) for f in (base, *_ablations(figs, base)))

    fig5_pbt = _variant(figs, "pbt", "fig5")
    out.append(claim_6(summary(fig5_pbt), summary(_variant(figs, "no-assist", "fig5"))))
    out.append(claim_7(summary(_variant(figs, "pbt", "fig6")), summary(_variant(figs, "no-assist", "fig6"))))
    def check_8(fig: str, required: bool) -> list[ClaimResult]:
        pbt = _variant(figs, "pbt", fig)
        if pbt is None and not required:
            return []
        if pbt is None:
            return [claim_8(None, None, rule=r, figure=fig) for r in ("v1", "v2")]
        succ = pbt.grid("eval_success")
        top = top_half_mean(succ, pbt.grid("eval_return"))
        pop = _population_mean(succ)
        return [claim_8(alpha_curve(pbt), top, pbt.iterations, rule="v1", figure=fig),
                claim_8(alpha_curve(pbt), pop, pbt.iterations, rule="v2", figure=fig, baseline=float(pop[0]))]

    out.extend(check_8("fig5", required=True))
    out.extend(check_8("fig6", required=False))
    return out


# ------------------------------------------------ claims 1, 2, 4 and 5 by reading of the assist
#: The reading of Eq. 4-5 each figure label's suffix stands for (docs/assist.md); no suffix: the default.
READINGS = {
    "": "transient (default)",
    "plain": "transient without clamp compensation (plain)",
    "impulse": "impulse",
}


def _reading(figure: str) -> str:
    suffix = figure.partition("-")[2]
    return READINGS.get(suffix, suffix)


def _repeats_text(n: int) -> str:
    return f"{n} repeat{'s' if n != 1 else ''}"


def _claim_runs(figs: Mapping[str, Mapping[str, RunData]], fig: str) -> list[RunData | None]:
    """The runs the claims of a paper figure or its ablation ``fig`` are decided on (fig1: its ``pbt``
    and ``no-assist``; fig4: its constant-schedule run; fig3: its step-schedule run)."""
    base = base_figure(fig)
    if base == "fig1":
        return [_variant(figs, "pbt", fig), _variant(figs, "no-assist", fig)]
    if base in ("fig3", "fig4"):
        return [_by_schedule(figs, fig, "constant" if base == "fig4" else "step")]
    return []


def _figure_claims(figs: Mapping[str, Mapping[str, RunData]], fig: str, repeats: Sequence[int] | None = None, *,
                   margin: float, thresholds: Mapping[str, tuple[str, float]] | None, n_resamples: int,
                   random_state: int) -> list[ClaimResult]:
    """The claims ``fig`` decides (fig1: 1 and 2, fig4: 4, fig3: 5) on :func:`_claim_runs`, restricted
    to ``repeats`` if given."""
    runs = [r if r is None or repeats is None else r.select_repeats(repeats) for r in _claim_runs(figs, fig)]
    boot = {"n_resamples": n_resamples, "random_state": random_state}
    if base_figure(fig) == "fig1":
        return check_claims_1_2(runs[0], runs[1], fig, thresholds=thresholds, **boot)
    check = check_claim_4 if base_figure(fig) == "fig4" else check_claim_5
    return [check(runs[0], fig, margin=margin, **boot)]


def readings_section(
    figs: Mapping[str, Mapping[str, RunData]],
    *,
    margin: float = RETURN_MARGIN,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> list[str]:
    """The :data:`READINGS_SECTION` lines (``[]`` when no ablation of fig1, fig3 or fig4 is among ``figs``).

    One table per paper figure that has ablations (fig1: claims 1 and 2, fig4: claim 4, fig3: claim 5),
    one row per sub-part of a claim that has them and a row for each whole claim, one column per
    reading: the paper figure (the default reading), then each ablation. When the paper figure has
    more repeats than its ablations and the same seed, a column of the paper figure restricted to the
    ablations' repeats follows it, so that the readings are also compared on the same seeds (a paired
    comparison). Every cell is the verdict of the same rule as the claims table; no verdict changes.
    """
    boot = {"margin": margin, "thresholds": thresholds, "n_resamples": n_resamples, "random_state": random_state}
    lines: list[str] = []
    for base in ("fig1", "fig4", "fig3"):
        cols = _reading_columns(figs, base, boot)
        if not cols:
            continue
        columns = [(c.header, c.claims) for c in cols]
        numbers = sorted({c.number for _, claims in columns for c in claims})
        if not lines:
            lines += [f"## {READINGS_SECTION}", "",
                      "Each column is one reading of the assist (docs/assist.md); each cell is the verdict of the "
                      "claims table's rule on that reading's runs, with the numbers it follows from (final values: "
                      "means over the final window with their 95% intervals, as above).", ""]
        lines += [f"### Claim{'s' if len(numbers) > 1 else ''} {' and '.join(map(str, numbers))} ({base} and its ablations)", "",
                  "| part | " + " | ".join(_cell(h) for h, _ in columns) + " |",
                  "| --- |" + " --- |" * len(columns)]
        for number in numbers:
            statements = {4: CLAIM_4_PARTS, 5: CLAIM_5_PARTS}.get(number, {})
            results = [next((c for c in claims if c.number == number), None) for _, claims in columns]
            for name, statement in statements.items():
                cells = []
                for res in results:
                    part = None if res is None else next((p for p in res.parts if p.name == name), None)
                    cells.append(f"**{NOT_RUN}**" if part is None else f"**{part.verdict}**: {_cell(part.numbers)}")
                lines.append(f"| {number} {name} {statement} | " + " | ".join(cells) + " |")
            cells = []
            for res in results:
                if res is None:
                    cells.append(f"**{NOT_RUN}**")
                elif statements:
                    held = sum(p.verdict == HELD for p in res.parts)
                    cells.append(f"**{res.verdict}** ({held} of {len(statements)} parts held)")
                else:
                    cells.append(f"**{res.verdict}**: {_cell(res.measured)}")
            lines.append(f"| claim {number}: {_cell(CLAIMS[number][1])} | " + " | ".join(cells) + " |")
        lines.append("")
    if lines:
        lines += rule_lines(reading_rule(figs, **boot))
    return lines


@dataclass(frozen=True)
class _Column:
    """One column of a readings table: a reading's claims on ``figure`` (``repeats``: restricted to them)."""

    reading: str  # the figure's suffix: "" for the default reading, "plain", "impulse", ...
    figure: str
    header: str
    claims: list[ClaimResult]
    paired: bool = False  # the default reading restricted to the ablations' repeats


def _reading_columns(figs: Mapping[str, Mapping[str, RunData]], base: str, boot: dict) -> list[_Column]:
    """The columns of ``base``'s readings table (``[]`` without an ablation of ``base`` among ``figs``)."""
    ablations = [f for f in _ablations(figs, base) if any(r is not None for r in _claim_runs(figs, f))]
    if not ablations:
        return []
    columns: list[_Column] = []
    base_runs = [r for r in _claim_runs(figs, base) if r is not None]
    abl_runs = [r for f in ablations for r in _claim_runs(figs, f) if r is not None]
    if base_runs:
        n_base = max(len(r.repeats) for r in base_runs)
        columns.append(_Column("", base, f"{_reading(base)}: {base}, {_repeats_text(n_base)}",
                               _figure_claims(figs, base, **boot)))
        shared = sorted(set.intersection(*(set(r.repeats.astype(int).tolist()) for r in [*abl_runs, *base_runs])))
        seeds = {r.config.get("seed") for r in [*abl_runs, *base_runs]}
        if len(seeds) == 1 and shared and len(shared) < n_base:
            which = ", ".join(str(r) for r in shared)
            columns.append(_Column("", base, f"{_reading(base)}: {base}, repeat{'s' if len(shared) > 1 else ''} "
                                   f"{which} only (the ablations' seeds)", _figure_claims(figs, base, shared, **boot),
                                   paired=True))
    else:
        columns.append(_Column("", base, f"{_reading(base)}: {base} (not run)", []))
    for f in ablations:
        n = max(len(r.repeats) for r in _claim_runs(figs, f) if r is not None)
        columns.append(_Column(f.partition("-")[2], f, f"{_reading(f)}: {f}, {_repeats_text(n)}",
                               _figure_claims(figs, f, **boot)))
    return columns


# ------------------------------------------------ which reading reproduces Figures 3-4 (the fixed rule)
#: The rule, fixed in session 6 before any ablation ran (docs/results/README.md), as the report applies it.
READING_RULE = (
    "(1) count, per reading, the sub-parts held among claim 4 (a), (b), (c) and claim 5 (i), (ii), the "
    "default reading on the ablations' seeds; (2) a reading reproduces Figures 3-4 better than the default "
    "iff it holds more of the five, a tie keeps the default; (3) only then does fig1-<reading> run, and the "
    "default changes to that reading iff it also holds claims 1 and 2 there (if several qualify: more "
    "sub-parts, then the higher final PBT return on fig1-<reading>).")


@dataclass(frozen=True)
class ReadingTally:
    """One reading under :data:`READING_RULE`.

    Attributes:
        reading: the figures' suffix (``""``: the default reading).
        label: its name in the report.
        claim4, claim5: sub-parts held of claim 4 (of 3) on fig4[-reading] and of claim 5 (of 2) on
            fig3[-reading]; ``None``: that run is not among the inputs.
        better: whether it holds more of the five than the default (``None``: a count is missing;
            ``False`` for the default itself).
        fig1: claims 1 and 2 both held on fig1-<reading> (``None``: not run, or not applicable).
        fig1_pbt_final: the final top-half return of fig1-<reading>'s PBT arm (the rule's tie-break).
    """

    reading: str
    label: str
    claim4: int | None
    claim5: int | None
    better: bool | None
    fig1: bool | None = None
    fig1_pbt_final: float | None = None

    @property
    def total(self) -> int | None:
        return None if self.claim4 is None or self.claim5 is None else self.claim4 + self.claim5


def _parts_held(columns: list[_Column], reading: str, number: int) -> int | None:
    """Sub-parts of claim ``number`` held in ``reading``'s column (the paired one for the default)."""
    mine = [c for c in columns if c.reading == reading]
    if reading == "" and any(c.paired for c in mine):
        mine = [c for c in mine if c.paired]
    for col in mine:
        res = next((c for c in col.claims if c.number == number), None)
        if res is not None and res.verdict != NOT_RUN:
            return sum(p.verdict == HELD for p in res.parts)
    return None


def reading_rule(figs: Mapping[str, Mapping[str, RunData]], *, margin: float = RETURN_MARGIN,
                 thresholds: Mapping[str, tuple[str, float]] | None = None, n_resamples: int = N_RESAMPLES,
                 random_state: int = RANDOM_STATE) -> list[ReadingTally]:
    """:data:`READING_RULE` applied to ``figs``: one tally per reading, the default first (``[]`` when
    no ablation of fig3 or fig4 is among ``figs``)."""
    boot = {"margin": margin, "thresholds": thresholds, "n_resamples": n_resamples, "random_state": random_state}
    c4, c5 = _reading_columns(figs, "fig4", boot), _reading_columns(figs, "fig3", boot)
    if not c4 and not c5:
        return []
    readings = list(dict.fromkeys(["", *(c.reading for c in [*c4, *c5] if c.reading)]))
    counts = {r: (_parts_held(c4, r, 4), _parts_held(c5, r, 5)) for r in readings}
    for k, (base, number, cols) in enumerate((("fig4", 4, c4), ("fig3", 5, c5))):
        if not cols and base in figs:  # no ablation of this figure: the default's own column, all repeats
            res = _figure_claims(figs, base, **boot)[0]
            if res.verdict != NOT_RUN:
                held = list(counts[""])
                held[k] = sum(p.verdict == HELD for p in res.parts)
                counts[""] = (held[0], held[1])
    default = counts[""]
    default_total = None if None in default else sum(default)
    out: list[ReadingTally] = []
    for r in readings:
        n4, n5 = counts[r]
        total = None if n4 is None or n5 is None else n4 + n5
        better = False if r == "" else (None if total is None or default_total is None else total > default_total)
        fig1 = final = None
        if r and f"fig1-{r}" in figs:
            claims = _figure_claims(figs, f"fig1-{r}", **boot)
            if all(c.verdict != NOT_RUN for c in claims):
                fig1 = all(c.verdict == HELD for c in claims)
            pbt = _variant(figs, "pbt", f"fig1-{r}")
            if pbt is not None:
                final = summarize_variant(pbt, thresholds=thresholds, n_resamples=n_resamples,
                                          random_state=random_state).final.mean
        out.append(ReadingTally(r, READINGS.get(r, r), n4, n5, better, fig1, final))
    return out


def rule_conclusion(tallies: Sequence[ReadingTally]) -> str:
    """What :data:`READING_RULE` concludes from ``tallies`` (one sentence)."""
    if not tallies:
        return "no ablation among the inputs"
    missing = [t for t in tallies if t.total is None]
    if missing:
        what = ", ".join(f"{base}{'-' + t.reading if t.reading else ''}" for t in missing
                         for base, n in (("fig4", t.claim4), ("fig3", t.claim5)) if n is None)
        return f"incomplete: the rule needs every reading's fig3 and fig4, and these are not among the inputs: {what}"
    better = [t for t in tallies if t.better]
    if not better:
        return (f"the default reading stays: no other reading holds more than its {tallies[0].total} of the five "
                "sub-parts (step 2), so fig1 need not run under another reading")
    pending = [t for t in better if t.fig1 is None]
    if pending:
        return ("step 3 is due: " + ", ".join(f"{t.label} holds {t.total} sub-parts against the default's "
                                              f"{tallies[0].total}" for t in better)
                + "; run " + " and ".join(f"`assistrl reproduce fig1-{t.reading} --budget paper`" for t in pending))
    qualified = [t for t in better if t.fig1]
    if not qualified:
        return ("the default reading stays: " + ", ".join(t.label for t in better)
                + " held more sub-parts but not claims 1 and 2 on fig1-<reading> (step 3)")
    best = max(qualified, key=lambda t: (t.total, -math.inf if t.fig1_pbt_final is None else t.fig1_pbt_final))
    return (f"the default should change to {best.label}: it holds {best.total} sub-parts against the default's "
            f"{tallies[0].total}, and claims 1 and 2 on fig1-{best.reading}; what depends on the default must then "
            "be rerun")


def rule_lines(tallies: Sequence[ReadingTally]) -> list[str]:
    """The readings section's table of :data:`READING_RULE` (``[]`` without tallies)."""
    if not tallies:
        return []

    def n(x: int | None, of: int) -> str:
        return NOT_RUN if x is None else f"{x} of {of}"

    lines = ["### Which reading reproduces Figures 3-4", "", f"The rule, fixed before any ablation ran: {READING_RULE}",
             "", "| reading | claim 4 parts held | claim 5 parts held | of the five | more than the default | "
             "claims 1 and 2 on fig1-<reading> |", "| --- | --- | --- | --- | --- | --- |"]
    for t in tallies:
        better = "(the default)" if t.reading == "" else {None: "not decided", True: "yes", False: "no"}[t.better]
        fig1 = "" if t.reading == "" else {None: NOT_RUN, True: HELD, False: NOT_HELD}[t.fig1]
        if t.fig1_pbt_final is not None:
            fig1 += f" (PBT final {t.fig1_pbt_final:.1f})"
        total = NOT_RUN if t.total is None else f"{t.total} of 5"
        lines.append(f"| {t.label} | {n(t.claim4, 3)} | {n(t.claim5, 2)} | {total} | {better} | {fig1} |")
    lines += ["", f"**Conclusion:** {rule_conclusion(tallies)}.", ""]
    return lines


def _population_mean(values: np.ndarray) -> np.ndarray:
    """Per iteration, the mean of every member's finite value, pooled over repeats."""
    v = np.asarray(values, dtype=float)
    v = v[None] if v.ndim == 2 else v
    flat = v.transpose(1, 0, 2).reshape(v.shape[1], -1)
    out = np.full(flat.shape[0], np.nan)
    for t, row in enumerate(flat):
        row = row[np.isfinite(row)]
        if row.size:
            out[t] = float(row.mean())
    return out


# ------------------------------------------------------------ adaptive schedule vs PBT (not a claim)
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
    if its id starts with ``Fetch``, else ``eval_return >= 100``.

    >>> adaptive_metric("LunarLander-v3"), adaptive_metric("FetchReach-v4"), adaptive_metric("FetchPush-v4")
    (('eval_return', 100.0), ('eval_success', 0.5), ('eval_success', 0.5))
    """
    column, thr = threshold_for(env, thresholds)
    if thr is not None:
        return column, thr
    key = "FetchReach" if env.lower().startswith("fetch") else "LunarLander"
    column, value = DEFAULT_THRESHOLDS[key]
    return column, float(value)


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
    every member (:func:`~assistrl.analysis.stats.population_mean`,
    :func:`~assistrl.analysis.stats.population_final`). Final values: final window (last 10%), pooled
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
        kw = dict(iterations=its, fraction=fraction, n_resamples=n_resamples, random_state=random_state)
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
                out.append(f"{label}, final {what}: adaptive {_ci(a, d)} is worse than {rival} {_ci(b, d)}: "
                           f"its upper bound {_f(a.high, d)} is below {rival}'s lower bound {_f(b.low, d)}.")
            elif verdict == "better":
                out.append(f"{label}, final {what}: adaptive {_ci(a, d)} is better than {rival} {_ci(b, d)}: "
                           f"its lower bound {_f(a.low, d)} is above {rival}'s upper bound {_f(b.high, d)}.")
            else:
                out.append(f"{label}, final {what}: adaptive {_ci(a, d)} and {rival} {_ci(b, d)} are not "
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
                     "never" if r.top_reach is None else str(r.top_reach), _ci(r.top_final, d),
                     "never" if r.pop_reach is None else str(r.pop_reach), _ci(r.pop_final, d)]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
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
    figs: Mapping[str, Mapping[str, RunData]],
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
        fig = adaptive_figure(label, figs[label], thresholds=thresholds, n_resamples=n_resamples, random_state=random_state)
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
        lines.append("Comparisons of the final values' 95% CIs (worse: adaptive's upper bound is below the other's lower "
                     "bound; better: adaptive's lower bound is above the other's upper bound; otherwise not "
                     "distinguishable):")
        lines += ["", *(f"- {t}" for t in adaptive_sentences(fig)), ""]
        alpha = [p for p in plots if p.figure == label and p.kind == "alpha"]
        if alpha and base is not None:
            rel = Path(os.path.relpath(alpha[0].path, base)).as_posix()
            lines += [f"Assist schedules: [{Path(rel).name}]({rel}) (under Figures below).", ""]
    return lines


# ------------------------------------------------------------------------------------ markdown
def _rst_to_md(text: str) -> str:
    """Turn the reST markup of a docstring (``x``, :func:`x`) into Markdown code spans."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)
    return text.replace("``", "`")


def _cell(text: str) -> str:
    return text.replace("|", "/").replace("\n", " ")


def _max_finite(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _runs_table(figs: Mapping[str, Mapping[str, RunData]]) -> list[str]:
    lines = [
        "| figure | variant | env | algo | schedule | population | iterations | steps/iteration | eval episodes | repeats | seed | max env_steps | max wall_time_s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for fig, variants in figs.items():
        for run in variants.values():
            c = run.config
            n_rep, n_it, n_mem = run.shape
            extra = f" (step_until {c.get('step_until')})" if run.schedule == "step" and c.get("step_until") is not None else ""
            env_steps, wall = _max_finite(run.columns["env_steps"]), _max_finite(run.columns["wall_time_s"])
            cells = [
                fig,
                run.name,
                run.env or "?",
                run.algo or "?",
                run.schedule + extra,
                str(c.get("population", n_mem)),
                str(c.get("iterations", n_it)),
                str(c.get("steps_per_iteration", "?")),
                str(c.get("eval_episodes", "?")),
                str(c.get("repeats", n_rep)),
                str(c.get("seed", "?")),
                "n/a" if env_steps is None else f"{env_steps:.0f}",
                "n/a" if wall is None else f"{wall:.0f}",
            ]
            lines.append("| " + " | ".join(_cell(x) for x in cells) + " |")
    return lines


def _figure_wall_times(figs: Mapping[str, Mapping[str, RunData]]) -> list[str]:
    out = []
    for fig, variants in figs.items():
        metas = {json.dumps(m, sort_keys=True): m for r in variants.values() if (m := load_figure_meta(r.path))}
        for m in metas.values():
            if m.get("wall_time_s") is not None:
                line = f"- {fig}: {float(m['wall_time_s']):.0f} s wall time of the reproduce command(s)"
                if m.get("train_time_s") is not None:
                    line += f", {float(m['train_time_s']):.0f} s checkpointed training time of the runs"
                out.append(line + " (figure.json)")
    return out


def _commands(figs: Mapping[str, Mapping[str, RunData]], command: str | None) -> list[str]:
    out = []
    if command:
        out.append(f"- report: `{command}`")
    for fig, variants in figs.items():
        cmds = {str(r.config["command"]) for r in variants.values() if r.config.get("command")}
        for r in variants.values():
            m = load_figure_meta(r.path)
            if m and m.get("command"):
                cmds.add(str(m["command"]))
        if cmds:
            out.extend(f"- {fig}: `{c}`" for c in sorted(cmds))
        elif fig.startswith("fig"):
            out.append(f"- {fig}: `assistrl reproduce {fig}` (inferred from the folder layout; no command recorded)")
    return out


def write_report(
    run_dirs: PathArg | Iterable[PathArg],
    out_path: PathArg,
    *,
    command: str | None = None,
    make_plots: bool = True,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    margin: float = RETURN_MARGIN,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> Path:
    """Write ``REPORT.md`` for run and/or figure folders; return its path.

    Args:
        run_dirs: run folders, figure folders, or a mix.
        out_path: the report file, or a directory (then ``<dir>/REPORT.md``). The PNGs are written by
            :func:`~assistrl.analysis.plots.plot_figures` into the same directory and embedded by
            relative path.
        command: the command that produced the report, shown in the header.
        make_plots: write and embed the plots (``False``: claims and tables only).
        thresholds, margin: see :func:`~assistrl.analysis.stats.threshold_for` and :data:`RETURN_MARGIN`.
        n_resamples, random_state: bootstrap settings.
    """
    out = Path(out_path)
    if out.is_dir() or (not out.suffix and not out.exists()):
        out = out / "REPORT.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    runs = load_runs(run_dirs)
    figs = group_by_figure(runs)
    plots: list[PlotFile] = plot_figures(runs, out.parent, n_resamples=n_resamples, random_state=random_state) if make_plots else []
    claims = evaluate_claims(runs, thresholds=thresholds, margin=margin, n_resamples=n_resamples, random_state=random_state)

    lines = ["# Reproduction report: Automated Dynamics Curriculums for Deep RL", ""]
    lines += ["## What was run", ""]
    lines.append(f"Figures: {', '.join(figs) or 'none'}. Variants: " + "; ".join(f"{f}: {', '.join(v)}" for f, v in figs.items()) + ".")
    lines.append("")
    lines += _runs_table(figs)
    lines.append("")
    lines.append("`max env_steps` and `max wall_time_s` are the largest values of those columns in the run's results.csv.")
    walls = _figure_wall_times(figs)
    if walls:
        lines += ["", "Wall time per figure:", *walls]
    cmds = _commands(figs, command)
    if cmds:
        lines += ["", "Commands:", *cmds]
    lines.append("")

    def is_ablation(c: ClaimResult) -> bool:
        return base_figure(c.figures) not in (None, c.figures)

    def tally(rows: Sequence[ClaimResult]) -> str:
        counts = {v: sum(c.verdict == v for c in rows) for v in (HELD, NOT_HELD, NOT_RUN)}
        return f"{counts[HELD]} held, {counts[NOT_HELD]} not held, {counts[NOT_RUN]} not run"

    paper_rows = [c for c in claims if not is_ablation(c)]
    tallies = f"{tally(paper_rows)}."
    if len(paper_rows) < len(claims):
        tallies += f" Ablation rows (another reading of the assist): {tally([c for c in claims if is_ablation(c)])}."
    lines += ["## Claims", "", tallies + " (One row per figure and rule a claim is checked on.)", ""]
    lines += ["| # | claim (paper) | figure | measured | verdict |", "| --- | --- | --- | --- | --- |"]
    for c in claims:
        lines.append(f"| {c.number} | {_cell(c.claim)} | {c.figures} | {_cell(c.measured)} | **{c.verdict}** |")
    lines.append("")
    detailed = [c for c in claims if c.details]
    if detailed:
        lines += ["### Claim details", ""]
        for c in detailed:
            on = f" on {c.figures}" if c.figures != CLAIMS[c.number][0] else ""
            lines.append(f"- Claim {c.number}{on} ({c.verdict}):")
            lines += [f"  - {d}" for d in c.details]
        lines.append("")

    lines += readings_section(figs, margin=margin, thresholds=thresholds, n_resamples=n_resamples, random_state=random_state)
    lines += adaptive_section(figs, thresholds=thresholds, n_resamples=n_resamples, random_state=random_state,
                              plots=plots, base=out.parent)

    if plots:
        lines += ["## Figures", ""]
        for fig in figs:
            mine = [p for p in plots if p.figure == fig]
            if not mine:
                continue
            lines += [f"### {fig}", ""]
            for p in mine:
                rel = Path(os.path.relpath(p.path, out.parent)).as_posix()
                lines += [f"![{p.figure} {p.kind}]({rel})", "", f"*{p.caption.strip()}*", ""]

    lines += ["## How the numbers are computed", "", _rst_to_md(STATISTIC_DEFINITIONS).replace("1000 resamples", f"{n_resamples} resamples").replace("fixed seed 0", f"fixed seed {random_state}"), "", CLAIM_DEFINITIONS]
    out.write_text("\n".join(lines) + "\n")
    return out
