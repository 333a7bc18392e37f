"""The report's table of final numbers: every variant of every figure, claim or no claim.

A claim row reports only the numbers its rule reads. A figure without a claim (``her-push``) or a
variant no claim reads (``fig4``'s constant alphas besides the one claim 4 names) would otherwise
leave the reader with plots alone, so the report also gives, for each variant, the top-half and the
population's final evaluation return (and success rate on goal environments) with their bootstrap
intervals, and the first iteration at which the top half reaches the speed threshold.

The statistics are :mod:`assistrl.analysis.stats`' (the same top half, final window and bootstrap the
claims use); this module only picks the threshold and writes the Markdown.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..run.folder import EPISODES_FILE
from .evidence import Figures
from .fmt import fmt_ci, fmt_num
from .groups import alpha_groups, group_final, group_mean, population_final
from .io import RunData
from .selection import SelectionSignal, exploit_quantiles, selection_signal
from .stats import (
    GOAL_SUCCESS_THRESHOLD,
    GROUPED_SCHEDULES,
    N_RESAMPLES,
    RANDOM_STATE,
    final_window,
    first_reach,
    is_grouped,
    threshold_for,
    top_half_final,
    top_half_mean,
)

__all__ = ["GOAL_THRESHOLD", "GROUPED_SCHEDULES", "SelectionSignal", "exploit_quantiles", "selection_signal",
           "summary_threshold", "variants_section"]

#: The success rate a goal environment's top half is timed to when no threshold is given for its env
#: (another name of :data:`~assistrl.analysis.stats.GOAL_SUCCESS_THRESHOLD`, FetchReach's threshold).
GOAL_THRESHOLD = GOAL_SUCCESS_THRESHOLD


def summary_threshold(run: RunData,
                      thresholds: Mapping[str, tuple[str, float]] | None = None) -> tuple[str, float] | None:
    """``(column, threshold)`` the table times ``run`` to: the speed threshold of its env
    (:func:`~assistrl.analysis.stats.threshold_for`); for a goal env without one, :data:`GOAL_THRESHOLD`;
    else ``None`` (no threshold, the column reads ``n/a``)."""
    column, thr = threshold_for(run.env, thresholds)
    if thr is not None:
        return column, thr
    return GOAL_THRESHOLD if run.is_goal_env else None


def _cells(run: RunData, group: np.ndarray | None, thresholds: Mapping[str, tuple[str, float]] | None,
           boot: dict) -> list[str]:
    """A row's numbers: over the top half and the population (``group is None``), or over every
    member of ``group`` (a ``(repeats, members)`` mask; the top-half cells are ``n/a``)."""
    ev, its = run.grid("eval_return"), run.iterations

    def finals(values: np.ndarray, digits: int) -> list[str]:
        if group is None:
            return [fmt_ci(top_half_final(values, ev, iterations=its, **boot), digits),
                    fmt_ci(population_final(values, iterations=its, **boot), digits)]
        return ["n/a", fmt_ci(group_final(values, group, iterations=its, **boot), digits)]

    out = finals(ev, 1) + (finals(run.grid("eval_success"), 2) if run.is_goal_env else ["n/a", "n/a"])
    target = summary_threshold(run, thresholds)
    if target is None:
        return [*out, "n/a"]
    column, thr = target
    curve = top_half_mean(run.grid(column), ev) if group is None else group_mean(run.grid(column), group)
    reach = first_reach(curve, thr, its)
    return [*out, f"{'never' if reach is None else reach} ({column} >= {fmt_num(thr, 1)})"]


def _rows(fig: str, run: RunData, thresholds: Mapping[str, tuple[str, float]] | None, boot: dict) -> list[str]:
    """The variant's row; for ``constant`` and ``step`` also a row per assigned-alpha group."""
    def line(variant: str, group: np.ndarray | None) -> str:
        cells = [fig, variant, run.schedule, str(run.shape[0]), *_cells(run, group, thresholds, boot)]
        return "| " + " | ".join(cells) + " |"

    lines = [line(run.name, None)]
    if is_grouped(run.schedule):
        lines += [line(f"{run.name}, alpha {alpha:g}", members) for alpha, members in alpha_groups(run).items()]
    return lines


#: the paragraph before each rule's lines of the selection signal, in the order they are printed
_SIGNAL_INTROS = {
    "paper": (
        "PBT's selection signal: exploit ranks the members by evaluation return and gives ties "
        "to the lower member index (docs/training.md, \"When PBT has nothing to rank\"). Decided: the "
        "exploit steps at which the scores alone picked both the parents (top quantile) and the replaced "
        "members (bottom quantile); all tied: those at which every member (of those that had not failed) "
        "scored the same. The steps are those after which training went on (none after the last "
        "iteration)."),
    "evidence": (
        "PBT's selection signal under the evidence rule (docs/training.md, \"Selection on evidence\"): each "
        "decision of selection.csv, the copies replayed from episodes.csv with the run's test. "
        "By evidence: copies whose parent the test finds better; explored: bottom-quantile members that "
        "no parent beat, which kept their weights and explored their alpha; failed: failed members "
        "replaced; by index: copies the test does not support. All tied: steps at which every member "
        "that had not failed had the same score (success, then final distance on a goal environment; "
        "else the mean return)."),
}


def _signal_lines(runs: list[tuple[str, RunData]]) -> list[str]:
    """The sentence on PBT's selection signal and a line per PBT variant (none without one)."""
    rows = []
    for fig, run in runs:
        sig = selection_signal(run)
        if sig is not None and sig.steps:
            rows.append((fig, run, sig))
    if not rows:
        return []
    lines = []
    for rule, intro in _SIGNAL_INTROS.items():
        if any(sig.rule == rule for _, _, sig in rows):
            lines += [intro, "", *[_signal_line(fig, run, sig) for fig, run, sig in rows if sig.rule == rule], ""]
    return lines


def _signal_line(fig: str, run: RunData, sig: SelectionSignal) -> str:
    """One variant's line of the selection signal."""
    reps = f", {run.shape[0]} repeats pooled" if run.shape[0] > 1 else ""
    if sig.rule == "paper":
        return (f"- {fig} {run.name}: decided {sig.decided} of {sig.steps} exploit steps, all tied in "
                f"{sig.all_tied}{reps}")
    missing = (f", {sig.unreplayed} not replayed ({EPISODES_FILE} lacks the episodes of their step)"
               if sig.unreplayed else "")
    return (f"- {fig} {run.name}: {sig.steps} exploit steps, {sig.decided} with a copy on evidence; decisions: "
            f"{sig.by_evidence} by evidence, {sig.explored} explored without a copy, {sig.failed} failed replaced, "
            f"{sig.by_index} by index{missing}; all tied in {sig.all_tied}{reps}")


def variants_section(figs: Figures, *, thresholds: Mapping[str, tuple[str, float]] | None = None,
                     n_resamples: int = N_RESAMPLES, random_state: int = RANDOM_STATE) -> list[str]:
    """The section "Final numbers per variant": one row per variant of every figure (empty: no runs)."""
    runs = [(fig, run) for fig, variants in figs.items() for run in variants.values()]
    if not runs:
        return []
    lengths = sorted({len(run.iterations) for _, run in runs})
    window_text = ", ".join(f"the last {len(range(n)[final_window(n)])} of {n}" for n in lengths)
    lines = [
        "## Final numbers per variant", "",
        "Every variant, whether or not a claim reads it. Evaluation at alpha 0. Top half: the better half of "
        "the population by evaluation return at each iteration (ties: the lower member index). Final: the "
        f"mean over the final window ({window_text} iterations) pooled over repeats, with its 95% bootstrap "
        "interval; population: every member, no selection. First at: the first iteration at which the "
        "top-half mean reaches the threshold shown (`n/a`: none is defined for the env). A `constant` or `step` "
        "variant also has a row per assigned alpha: every member of that group, no selection, as claims 4 and 5 "
        "read them; its first at is the group mean's.", "",
        "| figure | variant | schedule | repeats | top-half final return | population final return "
        "| top-half final success | population final success | first at |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for fig, run in runs:
        lines += _rows(fig, run, thresholds, {"n_resamples": n_resamples, "random_state": random_state})
    lines.append("")
    return lines + _signal_lines(runs)
