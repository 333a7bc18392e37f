"""Claims E1-E6: PBT's evidence rule (``pbt.selection = "evidence"``) rerun on four presets, then with an
evidence window of 3 iterations on two (E5, E6), and their pure rules.

The statements are rows of :data:`assistrl.analysis.claims.CLAIMS`, checked on the figures
``fig1-evidence``, ``push-evidence``, ``her-push-evidence`` and ``fig5-evidence``; they were written
down, with these rules, before any paper-budget run of those presets (``docs/results/README.md``,
"Selection on evidence"). E1 and E4 read the paper's own claim rows (1 and 2; 6 and 8) checked on
``fig1-evidence`` and ``fig5-evidence`` (:mod:`assistrl.analysis.evidence` checks a paper figure's claims
on every ``figN-<label>`` figure, in rows of their own); E2 reads the selection signal replayed from the
run folder (:mod:`assistrl.analysis.selection`). A claim's row appears only when its figure was loaded.
"""

from __future__ import annotations

from collections.abc import Sequence

from .beyond import B_FINAL_ITERATIONS
from .claims import HELD, NOT_HELD, NOT_RUN, ClaimId, ClaimResult, claim_result
from .fmt import fmt_num

__all__ = ["E2_SUCCESS", "E3_SUCCESS", "E5_SUCCESS", "SELECTION_DEFINITIONS", "SELECTION_FIGURES", "SELECTION_RULES",
           "claim_e1", "claim_e2", "claim_e3", "claim_e4", "claim_e5", "claim_e6"]

#: the figure each of claims E1-E4 is checked on
SELECTION_FIGURES: dict[ClaimId, str] = {"E1": "fig1-evidence", "E2": "push-evidence", "E3": "her-push-evidence",
                                         "E4": "fig5-evidence", "E5": "her-push-evidence2", "E6": "fig1-evidence2"}
#: Claim E2: the top-half final success the evidence rule must reach on FetchPush (PPO)
E2_SUCCESS = 0.5
#: Claim E3: the top-half final success the evidence rule must reach on FetchPush (TD3 + HER)
E3_SUCCESS = 0.6
#: Claim E5: the top-half final success the windowed evidence rule must reach on FetchPush (TD3 + HER): the
#: paper rule's on her-push (docs/results/README.md, "Selection on evidence: the verdicts")
E5_SUCCESS = 0.394
#: How claims E1-E4 are decided, as the report prints it.
SELECTION_RULES: dict[ClaimId, str] = {
    "E1": """\
* **Claim E1** (fig1-evidence): claims 1 and 2, each by its own rule, on `fig1-evidence` (its `pbt` arm
  under the evidence rule, its `no-assist` arm fig1's). Held iff both rows hold.
""",
    "E2": f"""\
* **Claim E2** (push-evidence): `final` = mean over the last {B_FINAL_ITERATIONS} iterations of the top-half
  mean eval_success of `pbt`; `by index` = the copies member index decided (the selection signal replayed
  from `selection.csv` and `episodes.csv`). Held iff `final` >= {E2_SUCCESS:g} and `by index` = 0.
""",
    "E3": f"""\
* **Claim E3** (her-push-evidence): `final` as in E2, on `pbt`. Held iff `final` >= {E3_SUCCESS:g}.
""",
    "E4": """\
* **Claim E4** (fig5-evidence): claims 6 and 8 (both onset rules), each by its own rule, on `fig5-evidence`;
  the row also gives the share of the schedule's moves (the decisions of `selection.csv`: copies and
  explores) that evidence decided. Held iff claim 6 and both claim 8 rows hold.
""",
    "E5": f"""\
* **Claim E5** (her-push-evidence2): `final` and `by index` as in E2, on `pbt` (the evidence rule with
  `pbt.evidence_window = 3`; the replay pools the episodes as the run did). Held iff `final` >=
  {E5_SUCCESS:g} and `by index` = 0.
""",
    "E6": """\
* **Claim E6** (fig1-evidence2): claims 1 and 2, each by its own rule, on `fig1-evidence2` (its `pbt` arm
  under the evidence rule with `pbt.evidence_window = 3`, its `no-assist` arm fig1's). Held iff both rows
  hold.
""",
}
#: The definitions of claims E1-E4 as one Markdown block.
SELECTION_DEFINITIONS = "".join(SELECTION_RULES.values())


def _rows_verdict(n: ClaimId, rows: Sequence[ClaimResult], extra: str = "") -> ClaimResult:
    """A claim held iff every one of ``rows`` (the paper's claim rows on the claim's figure) holds."""
    figure = SELECTION_FIGURES[n]
    if not rows or any(r.verdict == NOT_RUN for r in rows):
        absent = [str(r.number) for r in rows if r.verdict == NOT_RUN]
        why = f"claim(s) {', '.join(absent)} not run on {figure}" if absent else f"{figure} not run"
        return claim_result(n, NOT_RUN, why + extra)
    held = all(r.verdict == HELD for r in rows)
    measured = "; ".join(f"claim {r.number}: {r.verdict}" for r in rows) + extra
    return claim_result(n, HELD if held else NOT_HELD, measured, [f"claim {r.number} held: {r.verdict == HELD}"
                                                                   for r in rows])


def claim_e1(rows: Sequence[ClaimResult]) -> ClaimResult:
    """Claim E1 on the rows of claims 1 and 2 checked on ``fig1-evidence`` (empty: the figure is absent)."""
    return _rows_verdict("E1", rows)


def _final_without_index(n: ClaimId, least: float, final: float | None, by_index: int | None,
                         decisions: int | None) -> ClaimResult:
    """Claim ``n`` (E2, E5): the top-half final success at least ``least`` and no copy by member index."""
    figure = SELECTION_FIGURES[n]
    if final is None or by_index is None:
        return claim_result(n, NOT_RUN, f"{figure} variant pbt absent")
    learns, clean = final >= least, by_index == 0
    of = "" if decisions is None else f" of {decisions} decisions"
    measured = (f"top-half final success (last {B_FINAL_ITERATIONS} iterations): pbt {fmt_num(final, 3)}; copies "
                f"decided by index: {by_index}{of}")
    return claim_result(n, HELD if learns and clean else NOT_HELD, measured,
                        [f"pbt >= {least:g}: {learns}", f"no copy by index: {clean}"])


def claim_e2(final: float | None, by_index: int | None, decisions: int | None = None) -> ClaimResult:
    """Claim E2 on ``push-evidence``'s top-half final success and the copies member index decided (``None``:
    the pbt variant is absent)."""
    return _final_without_index("E2", E2_SUCCESS, final, by_index, decisions)


def claim_e3(final: float | None) -> ClaimResult:
    """Claim E3 on ``her-push-evidence``'s top-half final success (``None``: the pbt variant is absent)."""
    if final is None:
        return claim_result("E3", NOT_RUN, "her-push-evidence variant pbt absent")
    learns = final >= E3_SUCCESS
    measured = f"top-half final success (last {B_FINAL_ITERATIONS} iterations): pbt {fmt_num(final, 3)}"
    return claim_result("E3", HELD if learns else NOT_HELD, measured, [f"pbt >= {E3_SUCCESS:g}: {learns}"])


def claim_e5(final: float | None, by_index: int | None, decisions: int | None = None) -> ClaimResult:
    """Claim E5 on ``her-push-evidence2``'s top-half final success and the copies member index decided
    (``None``: the pbt variant is absent)."""
    return _final_without_index("E5", E5_SUCCESS, final, by_index, decisions)


def claim_e6(rows: Sequence[ClaimResult]) -> ClaimResult:
    """Claim E6 on the rows of claims 1 and 2 checked on ``fig1-evidence2`` (empty: the figure is absent)."""
    return _rows_verdict("E6", rows)


def claim_e4(rows: Sequence[ClaimResult], by_evidence: int | None = None, decisions: int | None = None) -> ClaimResult:
    """Claim E4 on the rows of claims 6 and 8 checked on ``fig5-evidence`` and the number of the schedule's
    moves (``decisions``) evidence decided (``by_evidence``)."""
    extra = ""
    if decisions:
        share = (by_evidence or 0) / decisions
        extra = f"; moves of the schedule decided by evidence: {by_evidence} of {decisions} ({fmt_num(share, 2)})"
    return _rows_verdict("E4", rows, extra)
