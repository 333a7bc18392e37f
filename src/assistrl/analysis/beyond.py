"""Claims beyond the paper (B1-B5: FetchPush, HER with assist, MountainCarContinuous, FetchPickAndPlace,
MountainCar-v0) and their pure rules.

The statements are rows of :data:`assistrl.analysis.claims.CLAIMS`, checked on the figures ``push``
(and its ablation ``push-force``), ``her-reach``, ``mountaincar``, ``her-pick`` and
``mountaincar-discrete``; they were written down, with these rules, before any paper-budget run of
those presets (``docs/results/README.md``, "Beyond the paper").
The numbers come from run folders in :mod:`assistrl.analysis.evidence`; a claim's row appears only
when its figure was loaded.
"""

from __future__ import annotations

from collections.abc import Sequence

from .claims import HELD, NOT_HELD, NOT_RUN, ClaimId, ClaimResult, claim_result
from .fmt import fmt_num

__all__ = ["B1_ASSISTED", "B1_FIGURES", "B1_PLAIN", "B2_SLACK", "B2_SUCCESS", "B3_ASSISTED", "B3_PLAIN", "B3_REPEATS",
           "B4_ASSISTED", "B4_LEAD", "B5_ASSISTED", "B5_PLAIN", "B5_REPEATS", "BEYOND_DEFINITIONS", "BEYOND_RULES",
           "B_FINAL_ITERATIONS", "claim_b1", "claim_b2", "claim_b3", "claim_b4", "claim_b5"]

#: Claims B1-B3: "final" is the mean over this many last iterations.
B_FINAL_ITERATIONS = 6
#: Claim B1: thresholds of the top-half final success rate (assisted at least, unassisted at most).
B1_ASSISTED, B1_PLAIN = 0.5, 0.1
#: Claim B1 is checked on these figures, each in a row of its own: the default (waypoint) reading of the
#: FetchPush assist, then the force reading's ablation (docs/assist.md).
B1_FIGURES = ("push", "push-force")
#: Claim B2: the population-mean success to reach, and how far below no assist pbt may end.
B2_SUCCESS, B2_SLACK = 0.9, 0.05
#: Claim B3: the top-half final return per repeat (assisted at least, unassisted below), and in how
#: many repeats each must hold.
B3_ASSISTED, B3_PLAIN, B3_REPEATS = 90.0, 50.0, 2
#: Claim B4: the top-half final success the PBT assist must reach, and its lead over no assist.
B4_ASSISTED, B4_LEAD = 0.3, 0.2
#: Claim B5: the top-half final return per repeat (assisted at least, unassisted at most), and in how
#: many repeats each must hold.
B5_ASSISTED, B5_PLAIN, B5_REPEATS = -150.0, -190.0, 2
#: How claims B1-B5 are decided, as the report prints it (after the paper's claims' definitions).
BEYOND_RULES: dict[ClaimId, str] = {
    "B1": f"""\
* **Claim B1** (push): `final` = mean over the last {B_FINAL_ITERATIONS} iterations of the top-half mean
  eval_success (the top half ranked by evaluation return, pooled over repeats). Held iff `pbt` final >=
  {B1_ASSISTED:g} and `no-assist` final <= {B1_PLAIN:g}. The same rule is checked, in a row of its own, on
  `push-force`, the ablation with the force reading of the assist (docs/assist.md).
""",
    "B2": f"""\
* **Claim B2** (her-reach): on the population-mean eval_success (every member, pooled over repeats),
  `reach` = the first iteration it is >= {B2_SUCCESS:g}, `final` = its mean over the last
  {B_FINAL_ITERATIONS} iterations. Held iff `pbt` reaches, at an earlier iteration than `no-assist` (which
  may never reach), and `pbt` final >= `no-assist` final - {B2_SLACK:g}.
""",
    "B3": f"""\
* **Claim B3** (mountaincar): per repeat, `final` = mean over the last {B_FINAL_ITERATIONS} iterations of
  the top-half mean eval_return. Held iff `pbt` final >= {B3_ASSISTED:g} in at least {B3_REPEATS} repeats and
  `no-assist` final < {B3_PLAIN:g} in at least {B3_REPEATS} repeats (of 3).
""",
    "B4": f"""\
* **Claim B4** (her-pick): `final` = mean over the last {B_FINAL_ITERATIONS} iterations of the top-half mean
  eval_success (the top half ranked by evaluation return). Held iff `pbt` final >= {B4_ASSISTED:g} and
  `pbt` final >= `no-assist` final + {B4_LEAD:g}.
""",
    "B5": f"""\
* **Claim B5** (mountaincar-discrete): per repeat, `final` = mean over the last {B_FINAL_ITERATIONS}
  iterations of the top-half mean eval_return. Held iff `pbt` final >= {B5_ASSISTED:g} in at least
  {B5_REPEATS} repeats and `no-assist` final <= {B5_PLAIN:g} in at least {B5_REPEATS} repeats (of 3).
""",
}
#: The definitions of claims B1-B5 as one Markdown block.
BEYOND_DEFINITIONS = "".join(BEYOND_RULES.values())


def _fmt_reach(t: int | None) -> str:
    return "never" if t is None else f"iteration {t}"


def claim_b1(pbt_final: float | None, plain_final: float | None, figure: str = "push") -> ClaimResult:
    """Claim B1 on the top-half final success of ``pbt`` and ``no-assist`` (``None``: variant absent) of
    ``figure``, ``push`` or its ablation ``push-force``."""
    if pbt_final is None or plain_final is None:
        missing = [n for n, v in (("pbt", pbt_final), ("no-assist", plain_final)) if v is None]
        return claim_result("B1", NOT_RUN, f"{figure} variant(s) absent: {', '.join(missing)}", figure=figure)
    learns, fails = pbt_final >= B1_ASSISTED, plain_final <= B1_PLAIN
    # three decimals: a value just past a threshold (0.102 against 0.1) must not print as the threshold
    measured = (f"top-half final success (last {B_FINAL_ITERATIONS} iterations): pbt {fmt_num(pbt_final, 3)}, "
                f"no-assist {fmt_num(plain_final, 3)}")
    return claim_result("B1", HELD if learns and fails else NOT_HELD, measured,
                        [f"pbt >= {B1_ASSISTED:g}: {learns}", f"no-assist <= {B1_PLAIN:g}: {fails}"], figure=figure)


def claim_b2(pbt_reach: int | None, plain_reach: int | None, pbt_final: float | None,
             plain_final: float | None) -> ClaimResult:
    """Claim B2 on the first iteration the population-mean success reaches :data:`B2_SUCCESS` (``None``:
    never) and its final value, for ``pbt`` and ``no-assist`` (finals ``None``: variant absent)."""
    if pbt_final is None or plain_final is None:
        missing = [n for n, v in (("pbt", pbt_final), ("no-assist", plain_final)) if v is None]
        return claim_result("B2", NOT_RUN, f"her-reach variant(s) absent: {', '.join(missing)}")
    earlier = pbt_reach is not None and (plain_reach is None or pbt_reach < plain_reach)
    level = pbt_final >= plain_final - B2_SLACK
    measured = (f"population-mean success >= {B2_SUCCESS:g}: pbt {_fmt_reach(pbt_reach)}, no-assist "
                f"{_fmt_reach(plain_reach)}; final (last {B_FINAL_ITERATIONS} iterations): "
                f"pbt {fmt_num(pbt_final, 2)}, "
                f"no-assist {fmt_num(plain_final, 2)}")
    return claim_result("B2", HELD if earlier and level else NOT_HELD, measured,
                        [f"pbt reaches earlier: {earlier}",
                         f"pbt ends no lower than no-assist - {B2_SLACK:g}: {level}"])


def claim_b3(pbt_finals: Sequence[float] | None, plain_finals: Sequence[float] | None) -> ClaimResult:
    """Claim B3 on the per-repeat top-half final returns of ``pbt`` and ``no-assist`` (``None``: absent)."""
    if pbt_finals is None or plain_finals is None:
        missing = [n for n, v in (("pbt", pbt_finals), ("no-assist", plain_finals)) if v is None]
        return claim_result("B3", NOT_RUN, f"mountaincar variant(s) absent: {', '.join(missing)}")
    high = sum(1 for f in pbt_finals if f >= B3_ASSISTED)
    low = sum(1 for f in plain_finals if f < B3_PLAIN)
    learns, fails = high >= B3_REPEATS, low >= B3_REPEATS
    measured = (f"top-half final return per repeat (last {B_FINAL_ITERATIONS} iterations): pbt "
                f"{', '.join(fmt_num(f) for f in pbt_finals)} ({high} of {len(pbt_finals)} >= {B3_ASSISTED:g}); "
                f"no-assist {', '.join(fmt_num(f) for f in plain_finals)} "
                f"({low} of {len(plain_finals)} < {B3_PLAIN:g})")
    return claim_result("B3", HELD if learns and fails else NOT_HELD, measured,
                        [f"pbt in >= {B3_REPEATS} repeats: {learns}", f"no-assist in >= {B3_REPEATS} repeats: {fails}"])


def claim_b4(pbt_final: float | None, plain_final: float | None) -> ClaimResult:
    """Claim B4 on the top-half final success of ``her-pick``'s ``pbt`` and ``no-assist`` (``None``: absent)."""
    if pbt_final is None or plain_final is None:
        missing = [n for n, v in (("pbt", pbt_final), ("no-assist", plain_final)) if v is None]
        return claim_result("B4", NOT_RUN, f"her-pick variant(s) absent: {', '.join(missing)}")
    # the lead rounded to 9 decimals: 0.3 - 0.1 is 0.2 (in floats it is 0.19999999999999998)
    learns, lead = pbt_final >= B4_ASSISTED, round(pbt_final - plain_final, 9) >= B4_LEAD
    measured = (f"top-half final success (last {B_FINAL_ITERATIONS} iterations): pbt {fmt_num(pbt_final, 3)}, "
                f"no-assist {fmt_num(plain_final, 3)}")
    return claim_result("B4", HELD if learns and lead else NOT_HELD, measured,
                        [f"pbt >= {B4_ASSISTED:g}: {learns}", f"pbt >= no-assist + {B4_LEAD:g}: {lead}"])


def claim_b5(pbt_finals: Sequence[float] | None, plain_finals: Sequence[float] | None) -> ClaimResult:
    """Claim B5 on the per-repeat top-half final returns of ``mountaincar-discrete``'s ``pbt`` and
    ``no-assist`` (``None``: absent)."""
    if pbt_finals is None or plain_finals is None:
        missing = [n for n, v in (("pbt", pbt_finals), ("no-assist", plain_finals)) if v is None]
        return claim_result("B5", NOT_RUN, f"mountaincar-discrete variant(s) absent: {', '.join(missing)}")
    high = sum(1 for f in pbt_finals if f >= B5_ASSISTED)
    low = sum(1 for f in plain_finals if f <= B5_PLAIN)
    learns, fails = high >= B5_REPEATS, low >= B5_REPEATS
    measured = (f"top-half final return per repeat (last {B_FINAL_ITERATIONS} iterations): pbt "
                f"{', '.join(fmt_num(f) for f in pbt_finals)} ({high} of {len(pbt_finals)} >= {B5_ASSISTED:g}); "
                f"no-assist {', '.join(fmt_num(f) for f in plain_finals)} "
                f"({low} of {len(plain_finals)} <= {B5_PLAIN:g})")
    return claim_result("B5", HELD if learns and fails else NOT_HELD, measured,
                        [f"pbt in >= {B5_REPEATS} repeats: {learns}", f"no-assist in >= {B5_REPEATS} repeats: {fails}"])
