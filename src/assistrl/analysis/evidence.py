"""The numbers each claim is decided on, taken from run folders, and the verdicts they give.

:func:`evaluate_claims` runs every check of :data:`CHECKS` in claim order; a check finds the runs its
claim needs among the loaded figures (``{figure: {variant: RunData}}``), computes the numbers and
calls the claim's pure rule in :mod:`assistrl.analysis.claims`. A claim whose runs are absent comes
back ``not run``. To add a claim, append its check to :data:`CHECKS` (see
:mod:`assistrl.analysis.claims` for the whole recipe).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .attribution_claims import (
    ATTRIBUTION_FIGURES,
    EXPLOIT_FIGURES,
    HANDOVER_ARMS,
    HANDOVER_FIGURES,
    HANDOVER_VARIANTS,
    claim_a,
    claim_j,
    claim_w2,
    exploit_lead_text,
    mean_learner_success,
)
from .beyond import B1_FIGURES, B2_SUCCESS, B_FINAL_ITERATIONS, claim_b1, claim_b2, claim_b3, claim_b4, claim_b5
from .claims import (
    NOT_RUN,
    RETURN_MARGIN,
    SWITCH_WINDOW,
    ClaimResult,
    GroupFinal,
    StepGroup,
    claim_1,
    claim_2,
    claim_3,
    claim_4,
    claim_5,
    claim_6,
    claim_7,
    claim_8,
)
from .groups import alpha_groups, group_final, group_mean, step_switch_iteration
from .guide_claims import GUIDE_FIGURES, claim_g, claim_w, guided_learner_success, guided_train_success
from .io import RunData, base_figure, group_by_figure
from .selection import selection_signal
from .selection_claims import SELECTION_FIGURES, claim_e1, claim_e2, claim_e3, claim_e4, claim_e5, claim_e6
from .stats import (
    N_RESAMPLES,
    RANDOM_STATE,
    VariantSummary,
    first_reach,
    summarize_variant,
    top_half_mean,
    top_half_median,
)

__all__ = ["CHECKS", "ClaimInputs", "ablations_of", "check_claim_4", "check_claim_5", "check_claims_1_2",
           "evaluate_claims", "find_by_schedule", "find_variant"]

#: the loaded runs, ``{figure: {variant: RunData}}`` (:func:`~assistrl.analysis.io.group_by_figure`)
Figures = Mapping[str, Mapping[str, RunData]]


def find_variant(figs: Figures, name: str, *where: str) -> RunData | None:
    """The run of variant ``name`` in the first of the figures ``where`` that has one (``None``: none has)."""
    for fig in where:
        run = figs.get(fig, {}).get(name)
        if run is not None:
            return run
    return None


def find_by_schedule(figs: Figures, fig: str, schedule: str) -> RunData | None:
    """The first run of figure ``fig`` whose schedule is ``schedule`` (``None``: none is)."""
    for run in figs.get(fig, {}).values():
        if run.schedule == schedule:
            return run
    return None


def ablations_of(figs: Figures, of: str) -> list[str]:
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


@dataclass
class ClaimInputs:
    """What every check of :data:`CHECKS` gets: the loaded figures and the report's settings.

    :param figs: ``{figure: {variant: RunData}}``
    :param thresholds: per-env speed thresholds (:func:`~assistrl.analysis.stats.threshold_for`)
    :param margin: the return margin of claims 4 and 5
    :param n_resamples: bootstrap resamples
    :param random_state: bootstrap seed
    """

    figs: Figures
    thresholds: Mapping[str, tuple[str, float]] | None = None
    margin: float = RETURN_MARGIN
    n_resamples: int = N_RESAMPLES
    random_state: int = RANDOM_STATE
    _cache: dict[Path, VariantSummary] = field(default_factory=dict, repr=False)

    def summary(self, run: RunData | None) -> VariantSummary | None:
        """The variant summary of ``run`` (computed once per run folder; ``None`` for ``None``)."""
        if run is None:
            return None
        if run.path not in self._cache:
            self._cache[run.path] = summarize_variant(run, thresholds=self.thresholds, n_resamples=self.n_resamples,
                                                      random_state=self.random_state)
        return self._cache[run.path]

    def variant(self, name: str, *where: str) -> RunData | None:
        """:func:`find_variant` among these figures."""
        return find_variant(self.figs, name, *where)


def _alpha_curve(run: RunData | None) -> np.ndarray | None:
    return None if run is None else top_half_median(run.grid("alpha"), run.grid("eval_return"))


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


def _checks_1_2(c: ClaimInputs) -> list[ClaimResult]:
    """Claims 1 and 2 on fig1, then on each of its ablations (all claim 1 rows, then all claim 2 rows)."""
    out: list[ClaimResult] = []
    for fig in ("fig1", *ablations_of(c.figs, "fig1")):
        out += check_claims_1_2(c.variant("pbt", fig), c.variant("no-assist", fig), fig, thresholds=c.thresholds,
                                n_resamples=c.n_resamples, random_state=c.random_state)
    out.sort(key=lambda r: r.number)
    return out


def _check_3(c: ClaimInputs) -> list[ClaimResult]:
    return [claim_3(c.summary(c.variant("pbt-no-assist", "fig2")), c.summary(c.variant("no-assist", "fig2", "fig1")),
                    c.summary(c.variant("pbt", "fig2", "fig1")))]


def _check_4(c: ClaimInputs) -> list[ClaimResult]:
    """Claim 4 on fig4 and on each of its ablations, in rows of their own."""
    return [check_claim_4(find_by_schedule(c.figs, f, "constant"), f, margin=c.margin, n_resamples=c.n_resamples,
                          random_state=c.random_state) for f in ("fig4", *ablations_of(c.figs, "fig4"))]


def _check_5(c: ClaimInputs) -> list[ClaimResult]:
    """Claim 5 on fig3 and on each of its ablations, in rows of their own."""
    return [check_claim_5(find_by_schedule(c.figs, f, "step"), f, margin=c.margin, n_resamples=c.n_resamples,
                          random_state=c.random_state) for f in ("fig3", *ablations_of(c.figs, "fig3"))]


def _check_6(c: ClaimInputs) -> list[ClaimResult]:
    """Claim 6 on fig5, and on each figure checked like it (``fig5-evidence``), in rows of their own."""
    return [claim_6(c.summary(c.variant("pbt", f)), c.summary(c.variant("no-assist", f)), figure=f)
            for f in ("fig5", *ablations_of(c.figs, "fig5"))]


def _check_7(c: ClaimInputs) -> list[ClaimResult]:
    return [claim_7(c.summary(c.variant("pbt", "fig6")), c.summary(c.variant("no-assist", "fig6")))]


def _claim_8_on(c: ClaimInputs, fig: str, required: bool) -> list[ClaimResult]:
    """Claim 8 under both onset rules on ``fig``'s ``pbt`` (``[]`` if absent and not ``required``)."""
    pbt = c.variant("pbt", fig)
    if pbt is None and not required:
        return []
    if pbt is None:
        return [claim_8(None, None, rule=r, figure=fig) for r in ("v1", "v2")]
    succ = pbt.grid("eval_success")
    top = top_half_mean(succ, pbt.grid("eval_return"))
    pop = _population_mean(succ)
    return [claim_8(_alpha_curve(pbt), top, pbt.iterations, rule="v1", figure=fig),
            claim_8(_alpha_curve(pbt), pop, pbt.iterations, rule="v2", figure=fig, baseline=float(pop[0]))]


def _check_8(c: ClaimInputs) -> list[ClaimResult]:
    """Claim 8 on fig5 (always a row), on each figure checked like it (``fig5-evidence``) and on fig6 (when
    they ran)."""
    out = _claim_8_on(c, "fig5", required=True)
    for fig in ablations_of(c.figs, "fig5"):
        out += _claim_8_on(c, fig, required=False)
    return out + _claim_8_on(c, "fig6", required=False)


def _last_mean(curve: np.ndarray, n: int = B_FINAL_ITERATIONS) -> float:
    """The mean of the finite values among the last ``n`` entries of ``curve`` (NaN if none)."""
    tail = np.asarray(curve, dtype=float)[-n:]
    tail = tail[np.isfinite(tail)]
    return float(tail.mean()) if tail.size else math.nan


def _check_b1(c: ClaimInputs) -> list[ClaimResult]:
    """Claim B1 on the push figure and on its ablation push-force, each a row only when it ran."""
    def final(run: RunData | None) -> float | None:
        return None if run is None else _last_mean(top_half_mean(run.grid("eval_success"), run.grid("eval_return")))

    return [claim_b1(final(c.variant("pbt", fig)), final(c.variant("no-assist", fig)), figure=fig)
            for fig in B1_FIGURES if fig in c.figs]


def _check_b2(c: ClaimInputs) -> list[ClaimResult]:
    """Claim B2 on the her-reach figure (a row only when it ran)."""
    if "her-reach" not in c.figs:
        return []
    pbt, plain = c.variant("pbt", "her-reach"), c.variant("no-assist", "her-reach")
    curves = [None if r is None else (_population_mean(r.grid("eval_success")), r.iterations) for r in (pbt, plain)]
    reach = [None if cv is None else first_reach(cv[0], B2_SUCCESS, cv[1]) for cv in curves]
    finals = [None if cv is None else _last_mean(cv[0]) for cv in curves]
    return [claim_b2(reach[0], reach[1], finals[0], finals[1])]


def _check_b3(c: ClaimInputs) -> list[ClaimResult]:
    """Claim B3 on the mountaincar figure (a row only when it ran): one final per repeat."""
    if "mountaincar" not in c.figs:
        return []

    def finals(run: RunData | None) -> list[float] | None:
        if run is None:
            return None
        ev = run.grid("eval_return")
        return [_last_mean(top_half_mean(ev[r])) for r in range(ev.shape[0])]

    return [claim_b3(finals(c.variant("pbt", "mountaincar")), finals(c.variant("no-assist", "mountaincar")))]


def _repeat_finals(run: RunData | None) -> list[float] | None:
    """Per repeat, the mean of the last iterations' top-half mean evaluation return (``None``: absent)."""
    if run is None:
        return None
    ev = run.grid("eval_return")
    return [_last_mean(top_half_mean(ev[r])) for r in range(ev.shape[0])]


def _check_b4(c: ClaimInputs) -> list[ClaimResult]:
    """Claim B4 on the her-pick figure (a row only when it ran)."""
    if "her-pick" not in c.figs:
        return []
    pbt, plain = (_top_half_final_success(c.variant(v, "her-pick")) for v in ("pbt", "no-assist"))
    return [_with_exploit_lead(c, claim_b4(pbt, plain), pbt, plain)]


def _check_b5(c: ClaimInputs) -> list[ClaimResult]:
    """Claim B5 on the mountaincar-discrete figure (a row only when it ran): one final per repeat."""
    if "mountaincar-discrete" not in c.figs:
        return []
    return [claim_b5(_repeat_finals(c.variant("pbt", "mountaincar-discrete")),
                     _repeat_finals(c.variant("no-assist", "mountaincar-discrete")))]


def _top_half_final_success(run: RunData | None) -> float | None:
    return None if run is None else _last_mean(top_half_mean(run.grid("eval_success"), run.grid("eval_return")))


def _with_exploit_lead(c: ClaimInputs, row: ClaimResult, pbt: float | None, plain: float | None) -> ClaimResult:
    """``row`` (a Fetch claim on PBT) with pbt - no-assist and pbt - pbt-no-assist in its measured text when the
    exploit-only figure on its spec (:data:`EXPLOIT_FIGURES`) is loaded too; its verdict unchanged."""
    fig = EXPLOIT_FIGURES.get(row.number)
    if fig is None or fig not in c.figs or row.verdict == NOT_RUN:
        return row
    note = exploit_lead_text(pbt, plain, _top_half_final_success(c.variant("pbt-no-assist", fig)), fig)
    return replace(row, measured=row.measured + note) if note else row


def _final_and_index(run: RunData | None) -> tuple[float | None, int | None, int | None]:
    """``(top-half final success, copies by member index, decisions)`` of a pbt arm (Nones: absent)."""
    sig = None if run is None else selection_signal(run)
    return _top_half_final_success(run), None if sig is None else sig.by_index, None if sig is None else sig.moves


def _check_e(c: ClaimInputs) -> list[ClaimResult]:
    """Claims E1-E4, each a row only when its figure ran: E1 and E4 on the paper's claim rows checked on
    ``fig1-evidence`` and ``fig5-evidence``, E2 and E3 on the top-half final success (and E2 on the
    selection signal replayed from the run folder)."""
    out: list[ClaimResult] = []
    figs = SELECTION_FIGURES
    if figs["E1"] in c.figs:
        out.append(claim_e1([r for r in _checks_1_2(c) if r.figure == figs["E1"]]))
    if figs["E2"] in c.figs:
        out.append(claim_e2(*_final_and_index(c.variant("pbt", figs["E2"]))))
    if figs["E3"] in c.figs:
        out.append(claim_e3(_top_half_final_success(c.variant("pbt", figs["E3"]))))
    if figs["E4"] in c.figs:
        rows = [r for r in _check_6(c) + _check_8(c) if r.figure == figs["E4"]]
        run = c.variant("pbt", figs["E4"])
        sig = None if run is None else selection_signal(run)
        out.append(claim_e4(rows, None if sig is None else sig.by_evidence, None if sig is None else sig.moves))
    if figs["E5"] in c.figs:
        final, by_index, moves = _final_and_index(c.variant("pbt", figs["E5"]))
        plain = _top_half_final_success(c.variant("no-assist", figs["E5"]))
        out.append(_with_exploit_lead(c, claim_e5(final, by_index, moves), final, plain))
    if figs["E6"] in c.figs:
        out.append(claim_e6([r for r in _checks_1_2(c) if r.figure == figs["E6"]]))
    return out


def _check_g(c: ClaimInputs) -> list[ClaimResult]:
    """Claims G1-G3, each a row only when its figure ran, and W when one of their figures ran."""
    out: list[ClaimResult] = []
    readings, learner = {}, {}
    for n, fig in GUIDE_FIGURES.items():
        if fig not in c.figs:
            continue
        run = c.variant("pbt", fig)
        out.append(claim_g(n, _top_half_final_success(run), _top_half_final_success(c.variant("no-assist", fig))))
        if run is not None and "train_success" in run.columns:
            readings[fig] = guided_train_success(run.grid("alpha"), run.grid("train_success"))
            if "learner_success" in run.columns:  # run folders written before the column lack it
                learner[fig] = guided_learner_success(run.grid("alpha"), run.grid("train_success"),
                                                      run.grid("learner_success"))
    if out:
        out.append(claim_w(readings, [f for f in GUIDE_FIGURES.values() if f in c.figs], learner))
    return out


def _check_a(c: ClaimInputs) -> list[ClaimResult]:
    """Claims A1 and A2, each a row only when its figure ran."""
    return [claim_a(n, *(_top_half_final_success(c.variant(v, fig)) for v in ("pbt", "pbt-no-assist", "no-assist")))
            for n, fig in ATTRIBUTION_FIGURES.items() if fig in c.figs]


def _check_j(c: ClaimInputs) -> list[ClaimResult]:
    """Claims J1-J3, each a row only when its figure ran, and W2 when one of their figures ran: W2 reads the
    handover arm's ``learner_success`` where its results.csv has the column."""
    out: list[ClaimResult] = []
    readings = {}
    for n, fig in HANDOVER_FIGURES.items():
        if fig not in c.figs:
            continue
        out.append(claim_j(n, {v: _top_half_final_success(c.variant(v, fig)) for v in HANDOVER_VARIANTS[n]}))
        arm = HANDOVER_ARMS[n]
        run = c.variant(arm, fig)
        if run is not None and "learner_success" in run.columns:
            readings[f"{fig} {arm}"] = mean_learner_success(run.grid("learner_success"))
    if out:
        out.append(claim_w2(readings, [f for f in HANDOVER_FIGURES.values() if f in c.figs]))
    return out


#: The claims table's checks, in the order of its rows: each takes the inputs and returns its rows.
CHECKS: tuple[Callable[[ClaimInputs], list[ClaimResult]], ...] = (
    _checks_1_2, _check_3, _check_4, _check_5, _check_6, _check_7, _check_8, _check_b1, _check_b2, _check_b3,
    _check_b4, _check_b5, _check_e, _check_g, _check_a, _check_j,
)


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
    inputs = ClaimInputs(group_by_figure(runs), thresholds, margin, n_resamples, random_state)
    return [row for check in CHECKS for row in check(inputs)]
