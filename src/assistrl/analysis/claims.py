"""The paper's claims and the pure rules that decide them: ``held``, ``not held`` or ``not run``.

Every verdict comes from a pure function of measured numbers (:func:`claim_1` ... :func:`claim_8`), so
each rule can be checked on synthetic numbers; :mod:`assistrl.analysis.evidence` takes those numbers from
run folders. The decision statistics are those of :mod:`assistrl.analysis.stats` (see
:data:`~assistrl.analysis.stats.STATISTIC_DEFINITIONS`); the claim-specific definitions are in
:data:`CLAIM_DEFINITIONS`.

To add a claim (its id an int for the paper's claims, a label such as ``"B1"`` for others):

1. an entry in :data:`CLAIMS` (the figure it is checked on, the statement) and one in
   :data:`CLAIM_RULES` (how it is decided, in the words the report prints);
2. a pure ``claim_<id>(...) -> ClaimResult`` here, built with :func:`claim_result`;
3. a check in :data:`assistrl.analysis.evidence.CHECKS` that finds the runs and computes the numbers.

The claims table, its details and the definitions section of ``REPORT.md`` then show it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .fmt import fmt_ci, fmt_num
from .stats import FINAL_FRACTION, MIN_LEAD, FinalStat, VariantSummary, beats_reason, final_window, first_reach

__all__ = [
    "CLAIMS", "CLAIM_4_PARTS", "CLAIM_5_PARTS", "CLAIM_DEFINITIONS", "CLAIM_RULES", "FETCH_WITHIN", "HELD", "NOT_HELD",
    "NOT_RUN", "READINGS_SECTION", "RETURN_MARGIN", "SUCCESS_ONSET", "SWITCH_WINDOW", "ClaimId", "ClaimPart",
    "ClaimResult", "GroupFinal", "StepGroup", "claim_1", "claim_2", "claim_3", "claim_4", "claim_5", "claim_6",
    "claim_7", "claim_8", "claim_result",
]

#: A claim's id: 1-8 for the paper's claims, a label (``"B1"``) for others.
ClaimId = int | str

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
#: Title of the REPORT.md section that puts a figure and its ablations side by side
#: (:mod:`assistrl.analysis.readings`; here because the definitions name it).
READINGS_SECTION = "Claims by reading of the assist"

#: The paper's claims: number -> (figure(s), statement).
CLAIMS: dict[ClaimId, tuple[str, str]] = {
    1: ("fig1", "PBT with assist (pbt) learns LunarLander faster and ends higher than PPO without assist (no-assist)."),
    2: ("fig1",
        "The learned schedule starts with a small alpha, rises around iterations 10-20, then falls near the end."),
    3: ("fig2 (+fig1)",
        "PBT without assist (pbt-no-assist) already beats plain PPO (no-assist), and PBT with assist (pbt) still "
        "beats pbt-no-assist."),
    4: ("fig4",
        "Constant alpha >= 0.1 gives high training return but transfers badly to alpha 0; alpha 1 does worse than "
        "0.1 even with assist on; a tiny constant alpha 1e-4 modestly helps."),
    5: ("fig3",
        "With assist switched off halfway, high-assist policies (alpha >= 0.1) collapse, while small-assist ones "
        "(alpha <= 1e-3) carry on."),
    6: ("fig5",
        "On sparse FetchReach, PPO with assist (pbt) learns to reach within 60 iterations; without assist "
        "(no-assist) it fails."),
    7: ("fig6", "DDPG with assist (pbt) learns sparse FetchReach (compared with no-assist)."),
    8: ("fig5", "The FetchReach schedule starts small, rises as the agent starts to succeed, then falls."),
    "B1": ("push",
           "Beyond the paper: on sparse FetchPush, PPO with PBT assist (pbt) learns to push (top-half success "
           ">= 0.5); without assist (no-assist) it does not (<= 0.1)."),
    "B2": ("her-reach",
           "Beyond the paper: with HER on sparse FetchReach, PBT assist (pbt) reaches a population-mean success "
           "of 0.9 earlier than no assist, and ends no lower (within 0.05)."),
    "B3": ("mountaincar",
           "Beyond the paper: on MountainCarContinuous, PPO with PBT assist (pbt) ends with a top-half return "
           ">= 90; without assist (no-assist) it ends below 50 (each in at least 2 of 3 repeats)."),
    "B4": ("her-pick",
           "Beyond the paper: on sparse FetchPickAndPlace, TD3 + HER with PBT assist (pbt) ends with a top-half "
           "success >= 0.3, at least 0.2 above no assist (no-assist)."),
    "B5": ("mountaincar-discrete",
           "Beyond the paper: on MountainCar-v0, PPO with PBT assist (pbt) ends with a top-half return >= -150; "
           "without assist (no-assist) it ends <= -190 (each in at least 2 of 3 repeats)."),
    "E1": ("fig1-evidence", "PBT's evidence rule: claims 1 and 2 still hold on LunarLander with it."),
    "E2": ("push-evidence",
           "PBT's evidence rule: on sparse FetchPush, PPO with PBT assist (pbt) ends with a top-half success "
           ">= 0.5, with no copy decided by member index."),
    "E3": ("her-push-evidence",
           "PBT's evidence rule: on sparse FetchPush, TD3 + HER with PBT assist (pbt) ends with a top-half "
           "success >= 0.6."),
    "E5": ("her-push-evidence2",
           "PBT's evidence rule with a window of 3 iterations: on sparse FetchPush, TD3 + HER with PBT assist (pbt) "
           "ends with a top-half success >= 0.394 (the paper rule's, her-push), with no copy decided by member "
           "index."),
    "E6": ("fig1-evidence2", "PBT's evidence rule with a window of 3 iterations: claims 1 and 2 still hold on "
           "LunarLander with it."),
    "G1": ("her-push-guide",
           "Training wheels that hold: on sparse FetchPush, TD3 + HER with PBT over the jump-start guide's share "
           "(pbt) ends with a top-half success >= 0.6, at least 0.3 above no assist (no-assist)."),
    "G2": ("her-pick-guide",
           "Training wheels that hold: on sparse FetchPickAndPlace, TD3 + HER with PBT over the jump-start guide's "
           "share (pbt) ends with a top-half success >= 0.3, at least 0.2 above no assist (no-assist)."),
    "G3": ("push-guide",
           "Training wheels that hold: on sparse FetchPush, PPO with PBT over the jump-start guide's share (pbt) "
           "ends with a top-half success >= 0.3, at least 0.2 above no assist (no-assist)."),
    "W": ("her-push-guide (+her-pick-guide, push-guide)",
          "The wheels hold: training episodes at a guide share >= 0.9 succeed in >= 0.8 of them (train_success)."),
    "A1": ("her-push-exploit",
           "What the assist buys: on sparse FetchPush, TD3 + HER with PBT assist (pbt, her-push-evidence2's arm) ends "
           "with a top-half success at least 0.1 above PBT's exploit with alpha held at 0 (pbt-no-assist)."),
    "A2": ("her-pick-exploit",
           "What the assist buys: on sparse FetchPickAndPlace, TD3 + HER with PBT assist (pbt, her-pick's arm) ends "
           "with a top-half success at least 0.1 above PBT's exploit with alpha held at 0 (pbt-no-assist)."),
    "J1": ("her-push-handover",
           "A curriculum that watches the learner: on sparse FetchPush, TD3 + HER under Jump-Start RL's handover "
           "curriculum of the guide's share (handover) ends with a top-half success >= 0.7, at least 0.1 above a "
           "fixed decay of the share (fixed-decay)."),
    "J2": ("her-pick-handover",
           "A curriculum that watches the learner: on sparse FetchPickAndPlace, TD3 + HER under Jump-Start RL's "
           "handover curriculum (handover) ends with a top-half success >= 0.3, at least 0.1 above a fixed decay "
           "(fixed-decay) and 0.2 above no assist (no-assist)."),
    "J3": ("her-push-pbt-handover",
           "A curriculum that watches the learner: on sparse FetchPush, TD3 + HER with PBT whose explore of the "
           "guide's share is the handover stage rule (pbt) ends with a top-half success >= 0.8, at least 0.1 above "
           "PBT's exploit with alpha held at 0 (pbt-no-assist)."),
    "W2": ("her-push-handover (+her-pick-handover, her-push-pbt-handover)",
           "The learner takes over: in every handover arm the learner's own success at its stage (learner_success), "
           "averaged over the member-iterations that have one, is >= 0.5."),
    "E4": ("fig5-evidence",
           "PBT's evidence rule: claims 6 and 8 re-read on sparse FetchReach, with the share of the schedule's "
           "moves that evidence decided."),
}

#: How each claim is decided, as the report prints it (Markdown; one entry per claim of :data:`CLAIMS`).
CLAIM_RULES: dict[ClaimId, str] = {
    1: """\
* **Claim 1** held iff `pbt` beats `no-assist` (fig1).
""",
    2: """\
* **Claim 2** on the fig1 `pbt` curve `a(t)` = median alpha of the top half (pooled over repeats):
  `early` = mean of `a` over iterations 0-4, `rise` = mean over iterations 10-20 (inclusive), `late` =
  mean over the final window (last 10%). Held iff `rise > early` and `late < max(a over 10-20)`.
  `not run` if the run is too short for the final window to start after iteration 20.
""",
    3: """\
* **Claim 3** held iff `pbt-no-assist` beats `no-assist` AND `pbt` beats `pbt-no-assist`. Variants are
  taken from fig2, falling back to fig1 for `no-assist` and `pbt`; `not run` without `pbt-no-assist`
  and `no-assist`.
""",
    4: f"""\
* **Claim 4** (fig4, schedule `constant`, groups by assigned alpha, all members, final = final-window
  mean): (a) every group with alpha >= 0.1 has train final - eval final > {RETURN_MARGIN:g} and eval final <
  eval final of the alpha 0 group; (b) train final of alpha 1 < train final of alpha 0.1; (c) eval final of
  alpha 1e-4 > eval final of alpha 0. Held iff all sub-parts hold; `not held` if any fails; `not run` if
  none fails but a needed group is absent.
""",
    5: f"""\
* **Claim 5** (fig3, schedule `step`, switch iteration `s` = `step_until`, groups by assigned alpha, curves
  = group means): `train_before` / `eval_before` = mean over iterations s-{SWITCH_WINDOW}..s-1, `eval_after` =
  mean eval return over iterations s..s+{SWITCH_WINDOW - 1}. A group with alpha >= 0.1 *collapses* iff
  `eval_after < train_before - {RETURN_MARGIN:g}`; a group with alpha <= 1e-3 (alpha 0 included) *carries on* iff
  `eval_after >= eval_before - {RETURN_MARGIN:g}`. Held iff every high group collapses and every small group
  carries on; `not run` without at least one group of each kind.
""",
    6: f"""\
* **Claim 6** held iff fig5 `pbt` reaches top-half mean eval_success >= 0.5 at an iteration < {FETCH_WITHIN}
  (0-based, i.e. within {FETCH_WITHIN} iterations) and `no-assist` never does.
""",
    7: """\
* **Claim 7** held iff fig6 `pbt` reaches top-half mean eval_success >= 0.5; `no-assist` is reported for
  comparison, not required.
""",
    8: f"""\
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
""",
}
#: What the definitions say about every claim at once, after the claims' own entries.
_COMMON_RULES = f"""\
* **Ablations** (`fig1-<reading>`, `fig4-<reading>`, `fig3-<reading>`, e.g. `fig4-impulse`: the figure's
  experiment with another reading of the assist, docs/assist.md): claims 1 and 2 are checked on every
  `fig1-*` figure, claim 4 on every `fig4-*` figure and claim 5 on every `fig3-*` figure with the
  definitions above, each in a row of its own (its figure column names the ablation) right after the
  claim's row for the paper's figure; the section "{READINGS_SECTION}" puts them side by side.
* Margins are in return units: {RETURN_MARGIN:g} for LunarLander, a quarter of the 200 points at which \
LunarLander counts as solved.
"""

#: The definitions section of REPORT.md: every claim's rule, then the common notes.
CLAIM_DEFINITIONS = "".join(CLAIM_RULES.values()) + _COMMON_RULES


@dataclass(frozen=True)
class ClaimResult:
    """One row of the claims table.

    Attributes:
        number: the claim's id (1-8, or a label such as ``"B1"``; see :data:`CLAIMS`).
        claim: the statement tested.
        figures: which figure(s) it needs (for a claim checked on an ablation, the ablation's label).
        verdict: ``held``, ``not held`` or ``not run``.
        measured: the numbers the verdict follows from (one line).
        details: extra lines (sub-parts, reasons).
        parts: the claim's sub-parts with their own verdicts (claims 4 and 5; empty for the others).
    """

    number: ClaimId
    claim: str
    figures: str
    verdict: str
    measured: str
    details: tuple[str, ...] = ()
    parts: tuple[ClaimPart, ...] = ()

    @property
    def figure(self) -> str:
        """The figure the row is checked on: the first word of :attr:`figures` (``"fig2 (+fig1)"``: fig2,
        ``"fig5 (rule v1: ...)"``: fig5, an ablation row: the ablation's figure)."""
        return self.figures.split()[0]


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


def claim_result(n: ClaimId, verdict: str, measured: str, details: Iterable[str] = (), figure: str | None = None,
                 parts: Iterable[ClaimPart] = ()) -> ClaimResult:
    """The row of claim ``n``: its statement and figure from :data:`CLAIMS` (``figure`` names another, e.g.
    an ablation), the verdict and the numbers it follows from."""
    fig, text = CLAIMS[n]
    return ClaimResult(n, text, figure or fig, verdict, measured, tuple(details), tuple(parts))


def _reach(v: VariantSummary) -> str:
    what = "success" if v.speed_metric == "eval_success" else "return"
    thr = "no threshold" if v.threshold is None else f"{what} >= {v.threshold:g}"
    return f"{thr} at iteration {v.reach}" if v.reach is not None else f"{thr} never"


def _summary_text(v: VariantSummary) -> str:
    """One variant's final eval return with its interval and the iteration it reached the threshold."""
    text = f"{v.name}: final eval return {fmt_ci(v.final)} (iterations {v.final.first}-{v.final.last}), {_reach(v)}"
    if v.final_success is not None:
        text += f", final success {fmt_ci(v.final_success, 2)}"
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
        return claim_result(1, NOT_RUN, f"{figure} variant(s) absent: {', '.join(missing)}", figure=figure)
    ok, text = _beats_text(pbt, no_assist, min_lead)
    return claim_result(1, HELD if ok else NOT_HELD, f"{_summary_text(pbt)}; {_summary_text(no_assist)}; {text}",
                        figure=figure)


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
        return claim_result(2, NOT_RUN, f"{figure} variant pbt absent", figure=figure)
    c = np.asarray(alpha_curve, dtype=float)
    its = np.arange(c.size) if iterations is None else np.asarray(iterations, dtype=float)
    w = final_window(c.size, fraction)
    if c.size == 0 or its[w][0] <= rise[1]:
        return claim_result(2, NOT_RUN,
                            f"run has {c.size} iterations; the final window must start after iteration {rise[1]}",
                       figure=figure)
    e_mean, _ = _window_mean(c, its, *early)
    r_mean, r_max = _window_mean(c, its, *rise)
    late = float(np.nanmean(c[w])) if np.isfinite(c[w]).any() else math.nan
    rises, falls = r_mean > e_mean, late < r_max
    measured = (
        f"median top-half alpha: iterations {early[0]}-{early[1]} mean {fmt_num(e_mean, 4)}; "
        f"{rise[0]}-{rise[1]} mean {fmt_num(r_mean, 4)}, "
        f"max {fmt_num(r_max, 4)}; last {w.stop - w.start} iterations mean {fmt_num(late, 4)}"
    )
    details = [f"rises (window mean > early mean): {rises}", f"falls (late mean < window max): {falls}"]
    return claim_result(2, HELD if rises and falls else NOT_HELD, measured, details, figure=figure)


def claim_3(
    pbt_no_assist: VariantSummary | None,
    no_assist: VariantSummary | None,
    pbt: VariantSummary | None,
    min_lead: int = MIN_LEAD,
) -> ClaimResult:
    """Claim 3: held iff ``pbt_no_assist`` beats ``no_assist`` and ``pbt`` beats ``pbt_no_assist``."""
    if pbt_no_assist is None or no_assist is None:
        needed = (("pbt-no-assist (fig2)", pbt_no_assist), ("no-assist (fig2 or fig1)", no_assist))
        missing = [n for n, v in needed if v is None]
        return claim_result(3, NOT_RUN, f"absent: {', '.join(missing)}")
    ok1, t1 = _beats_text(pbt_no_assist, no_assist, min_lead)
    parts = [_summary_text(pbt_no_assist), _summary_text(no_assist), t1]
    if pbt is None:
        return claim_result(3, NOT_HELD if not ok1 else NOT_RUN, "; ".join(parts + ["pbt absent"]))
    ok2, t2 = _beats_text(pbt, pbt_no_assist, min_lead)
    parts[2:2] = [_summary_text(pbt)]
    return claim_result(3, HELD if ok1 and ok2 else NOT_HELD, "; ".join(parts + [t2]),
                        [f"part 1: {t1}", f"part 2: {t2}"])


def _find(groups: Mapping[float, object], alpha: float) -> object | None:
    for k, g in groups.items():
        if math.isclose(k, alpha, rel_tol=1e-3, abs_tol=1e-12):
            return g
    return None


def _combine(verdicts: Sequence[str]) -> str:
    """One verdict of several parts: ``not held`` if any is, else ``not run`` if any is, else ``held``."""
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


def claim_4(groups: Mapping[float, GroupFinal] | None, margin: float = RETURN_MARGIN,
            figure: str = "fig4") -> ClaimResult:
    """Claim 4 (constant assist) from each assigned-alpha group's final eval and train returns.

    Sub-parts: (a) alpha >= 0.1 groups: ``train - eval > margin`` and ``eval < eval(alpha 0)``;
    (b) ``train(1) < train(0.1)``; (c) ``eval(1e-4) > eval(0)``. Held iff all hold; ``not held`` if
    one fails (the details say which); ``not run`` if none fails but a needed group is absent.
    ``figure``: the figure the groups come from, ``fig4`` or an ablation of it (``fig4-impulse``).
    """
    if not groups:
        return claim_result(4, NOT_RUN, f"{figure} (schedule constant) absent", figure=figure)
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
                f"alpha {g.alpha:g}: train {fmt_num(g.train_final.mean)} - eval {fmt_num(g.eval_final.mean)} "
                f"= {fmt_num(gap)} (> {margin:g}? {gap > margin}), eval < alpha-0 eval "
                f"{fmt_num(g0.eval_final.mean)}? {g.eval_final.mean < g0.eval_final.mean}"
            )
            short.append(f"alpha {g.alpha:g} trains {fmt_num(g.train_final.mean)}, "
                         f"evaluates {fmt_num(g.eval_final.mean)}")
        parts.append(ClaimPart("(a)", CLAIM_4_PARTS["(a)"], HELD if ok else NOT_HELD,
                               "; ".join(short) + f" (alpha 0 evaluates {fmt_num(g0.eval_final.mean)})"))
        texts.append("; ".join(bits))
    g1, g01 = _find(groups, 1.0), _find(groups, 0.1)
    if isinstance(g1, GroupFinal) and isinstance(g01, GroupFinal):
        ok = g1.train_final.mean < g01.train_final.mean
        text = f"train final alpha 1 {fmt_ci(g1.train_final)} vs alpha 0.1 {fmt_ci(g01.train_final)}"
        parts.append(ClaimPart("(b)", CLAIM_4_PARTS["(b)"], HELD if ok else NOT_HELD,
                               text.replace("train final ", "trains: ")))
    else:
        text = "needs alpha 1 and alpha 0.1 groups"
        parts.append(ClaimPart("(b)", CLAIM_4_PARTS["(b)"], NOT_RUN, text))
    texts.append(text)
    g4 = _find(groups, 1e-4)
    if isinstance(g4, GroupFinal) and isinstance(g0, GroupFinal):
        ok = g4.eval_final.mean > g0.eval_final.mean
        text = f"eval final alpha 1e-4 {fmt_ci(g4.eval_final)} vs alpha 0 {fmt_ci(g0.eval_final)}"
        parts.append(ClaimPart("(c)", CLAIM_4_PARTS["(c)"], HELD if ok else NOT_HELD,
                               text.replace("eval final ", "evaluates: ")))
    else:
        text = "needs alpha 1e-4 and alpha 0 groups"
        parts.append(ClaimPart("(c)", CLAIM_4_PARTS["(c)"], NOT_RUN, text))
    texts.append(text)
    verdict = _combine([p.verdict for p in parts])
    failed = [p.name for p in parts if p.verdict == NOT_HELD]
    measured = "; ".join(f"{p.name} {p.verdict}" for p in parts)
    if failed:
        measured += f" (failed: {', '.join(failed)})"
    return claim_result(4, verdict, measured, [f"{p.name} {p.verdict}: {t}" for p, t in zip(parts, texts)],
                        figure=figure,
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
        return claim_result(5, NOT_RUN, f"{figure} (schedule step) absent", figure=figure)
    high = [g for a, g in sorted(groups.items()) if a >= 0.1 - 1e-12]
    small = [g for a, g in sorted(groups.items()) if a <= 1e-3 + 1e-12]
    where = f"switch at iteration {step_until}" if step_until is not None else "switch iteration unknown"
    if not high or not small:
        return claim_result(5, NOT_RUN, f"{where}; needs at least one alpha >= 0.1 and one alpha <= 1e-3 group",
                            figure=figure)
    details: list[str] = []
    ok_high, ok_small, short_high, short_small = True, True, [], []
    for g in high:
        c = g.eval_after < g.train_before - margin
        ok_high &= c
        details.append(f"alpha {g.alpha:g}: train before {fmt_num(g.train_before)}, "
                       f"eval after {fmt_num(g.eval_after)}: collapses {c}")
        short_high.append(f"alpha {g.alpha:g} trains {fmt_num(g.train_before)} before, "
                          f"evaluates {fmt_num(g.eval_after)} after")
    for g in small:
        c = g.eval_after >= g.eval_before - margin
        ok_small &= c
        details.append(f"alpha {g.alpha:g}: eval before {fmt_num(g.eval_before)}, "
                       f"eval after {fmt_num(g.eval_after)}: carries on {c}")
        short_small.append(f"alpha {g.alpha:g} evaluates {fmt_num(g.eval_before)} before, "
                           f"{fmt_num(g.eval_after)} after")
    parts = [ClaimPart("(i)", CLAIM_5_PARTS["(i)"], HELD if ok_high else NOT_HELD, "; ".join(short_high)),
             ClaimPart("(ii)", CLAIM_5_PARTS["(ii)"], HELD if ok_small else NOT_HELD, "; ".join(short_small))]
    return claim_result(5, HELD if ok_high and ok_small else NOT_HELD, f"{where}; " + "; ".join(details), details,
                   figure=figure, parts=parts)


def claim_6(pbt: VariantSummary | None, no_assist: VariantSummary | None, within: int = FETCH_WITHIN,
            figure: str = "fig5") -> ClaimResult:
    """Claim 6: held iff ``pbt`` reaches the success threshold at an iteration ``< within`` and ``no_assist``
    never does (``figure``: fig5, or a figure checked like it, e.g. ``fig5-evidence``)."""
    where = None if figure == "fig5" else figure
    if pbt is None or no_assist is None:
        missing = [n for n, v in (("pbt", pbt), ("no-assist", no_assist)) if v is None]
        return claim_result(6, NOT_RUN, f"{figure} variant(s) absent: {', '.join(missing)}", figure=where)
    learns = pbt.reach is not None and pbt.reach < within
    fails = no_assist.reach is None
    details = [f"pbt reaches within {within} iterations: {learns}", f"no-assist never reaches: {fails}"]
    return claim_result(6, HELD if learns and fails else NOT_HELD, f"{_summary_text(pbt)}; {_summary_text(no_assist)}",
                        details, figure=where)


def claim_7(pbt: VariantSummary | None, no_assist: VariantSummary | None) -> ClaimResult:
    """Claim 7: held iff DDPG ``pbt`` reaches the success threshold (``no_assist`` reported only)."""
    if pbt is None:
        return claim_result(7, NOT_RUN, "fig6 variant pbt absent")
    other = _summary_text(no_assist) if no_assist is not None else "no-assist not run"
    return claim_result(7, HELD if pbt.reach is not None else NOT_HELD, f"{_summary_text(pbt)}; {other}")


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
        return claim_result(8, NOT_RUN, f"{figure} variant pbt absent", figure=label)
    a = np.asarray(alpha_curve, dtype=float)
    s = np.asarray(success_curve, dtype=float)
    its = np.arange(a.size) if iterations is None else np.asarray(iterations, dtype=float)
    t_on = first_reach(s, onset, its)
    base = "" if baseline is None else f" (iteration 0: {fmt_num(baseline, 2)})"
    if t_on is None:
        return claim_result(8, NOT_HELD,
                            f"{what} success never reaches {onset:g}{base}, so the schedule cannot rise with it",
                       figure=label)
    e_mean, _ = _window_mean(a, its, *early)
    lo, hi = max(early[1] + 1, t_on - half_width), t_on + half_width
    _, peak = _window_mean(a, its, lo, hi)
    w = final_window(a.size, fraction)
    late = float(np.nanmean(a[w])) if np.isfinite(a[w]).any() else math.nan
    rises, falls = peak > e_mean, late < peak
    measured = (
        f"{what} success onset (>= {onset:g}) at iteration {t_on}{base}; median top-half alpha: early mean "
        f"{fmt_num(e_mean, 4)}, max over iterations {lo}-{hi} {fmt_num(peak, 4)}, "
        f"last {w.stop - w.start} iterations mean {fmt_num(late, 4)}"
    )
    return claim_result(8, HELD if rises and falls else NOT_HELD, measured, [f"rises: {rises}", f"falls: {falls}"],
                   figure=label)
