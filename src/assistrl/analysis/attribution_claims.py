"""Claims A1-A2 (what the assist adds to PBT's exploit, on FetchPush and FetchPickAndPlace), J1-J3 (Jump-Start
RL's handover curriculum, for independent members and as PBT's explore) and W2 (the learner's own success in
the handover arms), and their pure rules.

The statements are rows of :data:`assistrl.analysis.claims.CLAIMS`, checked on the figures
``her-push-exploit`` and ``her-pick-exploit`` (A1, A2: a ``pbt-no-assist`` arm beside the named preset's own
``pbt`` and ``no-assist``), ``her-push-handover``, ``her-pick-handover`` and ``her-push-pbt-handover`` (J1-J3);
they were written down, with these rules, before any run of those presets (``docs/results/README.md``, "What
the assist buys" and "A curriculum that watches the learner"). W2 reads results.csv's ``learner_success`` of
the three handover arms (run folders written before the column lack it: W2 reads it only where it is). A
claim's row appears only when its figure (for W2, one of the three) was loaded.

Where an exploit-only figure is loaded beside the figure of a Fetch claim on the same spec (E5 on
her-push-evidence2 with her-push-exploit, B4 on her-pick with her-pick-exploit), that claim's row also gives
pbt minus pbt-no-assist beside pbt minus no-assist (:func:`exploit_lead_text`); its rule is unchanged.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping

import numpy as np

from .beyond import B_FINAL_ITERATIONS
from .claims import HELD, NOT_HELD, NOT_RUN, ClaimId, ClaimResult, claim_result
from .fmt import fmt_num

__all__ = ["ATTRIBUTION_FIGURES", "ATTRIBUTION_RULES", "A_LEAD", "EXPLOIT_FIGURES", "HANDOVER_ARMS",
           "HANDOVER_FIGURES", "HANDOVER_TARGETS", "HANDOVER_VARIANTS", "W2_SUCCESS", "claim_a", "claim_j",
           "claim_w2", "exploit_lead_text", "mean_learner_success"]

#: the figure each of claims A1 and A2 is checked on
ATTRIBUTION_FIGURES: dict[ClaimId, str] = {"A1": "her-push-exploit", "A2": "her-pick-exploit"}
#: Claims A1, A2: the lead of ``pbt`` over ``pbt-no-assist`` in top-half final success
A_LEAD = 0.1
#: the exploit-only figure on the spec of another Fetch claim's figure, whose ``pbt-no-assist`` arm that claim's
#: row is compared with: her-push-exploit's arm has her-push-evidence2's spec (E5), her-pick-exploit's her-pick's (B4)
EXPLOIT_FIGURES: dict[ClaimId, str] = {"E5": ATTRIBUTION_FIGURES["A1"], "B4": ATTRIBUTION_FIGURES["A2"]}
#: the figure each of claims J1-J3 is checked on
HANDOVER_FIGURES: dict[ClaimId, str] = {"J1": "her-push-handover", "J2": "her-pick-handover",
                                        "J3": "her-push-pbt-handover"}
#: per claim J1-J3, its figure's variants, the handover arm first
HANDOVER_VARIANTS: dict[ClaimId, tuple[str, ...]] = {"J1": ("handover", "fixed-decay", "no-assist"),
                                                     "J2": ("handover", "fixed-decay", "no-assist"),
                                                     "J3": ("pbt", "pbt-no-assist", "no-assist")}
#: per claim J1-J3, the arm under the handover curriculum (the arm W2 reads)
HANDOVER_ARMS: dict[ClaimId, str] = {n: v[0] for n, v in HANDOVER_VARIANTS.items()}
#: per claim J1-J3, the top-half final success its handover arm must reach, and its lead over each other arm named
HANDOVER_TARGETS: dict[ClaimId, tuple[float, dict[str, float]]] = {
    "J1": (0.7, {"fixed-decay": 0.1}),
    "J2": (0.3, {"fixed-decay": 0.1, "no-assist": 0.2}),
    "J3": (0.8, {"pbt-no-assist": 0.1}),
}
#: Claim W2: the learner's own success (``learner_success``) each handover arm must reach on average
W2_SUCCESS = 0.5

def _rule(text: str) -> str:
    """One claim's entry of the rules, a Markdown list item wrapped as the other rules are."""
    return textwrap.fill(" ".join(text.split()), width=110, subsequent_indent="  ", break_on_hyphens=False,
                         break_long_words=False) + "\n"


def _j_rule(n: ClaimId, arms: str, reported: str = "") -> str:
    arm = HANDOVER_ARMS[n]
    least, leads = HANDOVER_TARGETS[n]
    needs = " and ".join([f"`{arm}` final >= {least:g}",
                          *(f"`{arm}` final >= `{v}` final + {lead:g}" for v, lead in leads.items())])
    return _rule(f"* **Claim {n}** ({HANDOVER_FIGURES[n]}): `final` as in A1. Held iff {needs} ({arms}){reported}. "
                 f"The row gives every arm's final and `{arm}` minus each of the others.")


#: How claims A1, A2, J1-J3 and W2 are decided, as the report prints it.
ATTRIBUTION_RULES: dict[ClaimId, str] = {
    "A1": _rule(f"""* **Claim A1** (her-push-exploit): `final` = mean over the last {B_FINAL_ITERATIONS} iterations of
        the top-half mean eval_success (the top half ranked by evaluation return; evaluation at alpha 0). Held iff
        `pbt` final - `pbt-no-assist` final >= {A_LEAD:g} (`pbt` is her-push-evidence2's arm, copied); `no-assist`
        (her-push's arm, copied) is reported, not required. The row gives the three finals, pbt - pbt-no-assist,
        pbt - no-assist and pbt-no-assist - no-assist. With her-push-evidence2 loaded as well, claim E5's row also
        gives pbt - no-assist and pbt - pbt-no-assist (this figure's arm); E5's rule is unchanged."""),
    "A2": _rule("""* **Claim A2** (her-pick-exploit): `final` and the rule as in A1 (`pbt` and `no-assist` are
        her-pick's arms, copied). With her-pick loaded as well, claim B4's row also gives pbt - no-assist and pbt -
        pbt-no-assist (this figure's arm); B4's rule is unchanged."""),
    "J1": _j_rule("J1", "`handover`: Jump-Start RL's curriculum for each member alone; `fixed-decay`: the "
                  "same guide, its share falling linearly from 1 to 0", "; `no-assist` (her-push's "
                  "arm, copied) is reported, not required"),
    "J2": _j_rule("J2", "`no-assist`: her-pick's arm, copied"),
    "J3": _j_rule("J3", "`pbt`: PBT with the handover stage rule as its explore of alpha; `pbt-no-assist`: "
                  "her-push-exploit's arm, copied", "; `no-assist` (her-push's arm, copied) is reported, not "
                  "required"),
    "W2": _rule(f"""* **Claim W2** (the handover arms: `handover` of her-push-handover and her-pick-handover, `pbt`
        of her-push-pbt-handover): per arm, the mean of results.csv's `learner_success` (the success of the
        training episodes in which the learner took a step: its own credit, not the guide's) over the
        member-iterations that have one (an empty cell: the guide left the learner no episode that iteration).
        Held iff it is >= {W2_SUCCESS:g} in every arm that ran and has such member-iterations; `not run` when no
        loaded arm has the column (run folders written before it lack it). Claim W is kept beside it, its rule
        unchanged."""),
}


def _diff(a: float | None, b: float | None) -> float | None:
    """``a - b`` rounded to 9 decimals (``None`` if either is): 0.3 - 0.2 reads 0.1, not 0.09999999999999998."""
    return None if a is None or b is None else round(a - b, 9)


def _finals_text(finals: Mapping[str, float | None], variants: tuple[str, ...]) -> str:
    return ", ".join(f"{v} {'absent' if finals.get(v) is None else fmt_num(finals[v], 3)}" for v in variants)


def _diffs_text(finals: Mapping[str, float | None], pairs: list[tuple[str, str]]) -> str:
    return ", ".join(f"{a} - {b} {fmt_num(_diff(finals.get(a), finals.get(b)), 3)}" for a, b in pairs)


def claim_a(n: ClaimId, pbt_final: float | None, exploit_final: float | None,
            plain_final: float | None = None) -> ClaimResult:
    """Claim ``n`` (A1, A2) on the top-half final success of its figure's ``pbt``, ``pbt-no-assist`` and
    ``no-assist`` (``None``: the variant is absent; ``no-assist`` is reported, not required)."""
    figure = ATTRIBUTION_FIGURES[n]
    if pbt_final is None or exploit_final is None:
        missing = [v for v, x in (("pbt", pbt_final), ("pbt-no-assist", exploit_final)) if x is None]
        return claim_result(n, NOT_RUN, f"{figure} variant(s) absent: {', '.join(missing)}")
    finals = {"pbt": pbt_final, "pbt-no-assist": exploit_final, "no-assist": plain_final}
    adds = round(pbt_final - exploit_final, 9) >= A_LEAD  # the lead rounded as in _diff
    measured = (f"top-half final success (last {B_FINAL_ITERATIONS} iterations): "
                f"{_finals_text(finals, tuple(finals))}; "
                + _diffs_text(finals, [("pbt", "pbt-no-assist"), ("pbt", "no-assist"), ("pbt-no-assist", "no-assist")]))
    return claim_result(n, HELD if adds else NOT_HELD, measured, [f"pbt - pbt-no-assist >= {A_LEAD:g}: {adds}"])


def claim_j(n: ClaimId, finals: Mapping[str, float | None]) -> ClaimResult:
    """Claim ``n`` (J1-J3) on ``{variant: top-half final success}`` of its figure (a variant absent or ``None``:
    not run; only the variants its rule reads are required, the others are reported)."""
    figure, variants = HANDOVER_FIGURES[n], HANDOVER_VARIANTS[n]
    arm = HANDOVER_ARMS[n]
    least, leads = HANDOVER_TARGETS[n]
    missing = [v for v in (arm, *leads) if finals.get(v) is None]
    if missing:
        return claim_result(n, NOT_RUN, f"{figure} variant(s) absent: {', '.join(missing)}")
    got = {v: float(x) for v, x in finals.items() if x is not None}
    learns = got[arm] >= least
    ahead = {v: round(got[arm] - got[v], 9) >= lead for v, lead in leads.items()}  # rounded as in _diff
    measured = (f"top-half final success (last {B_FINAL_ITERATIONS} iterations): {_finals_text(finals, variants)}; "
                + _diffs_text(finals, [(arm, v) for v in variants[1:]]))
    details = [f"{arm} >= {least:g}: {learns}", *(f"{arm} >= {v} + {leads[v]:g}: {ok}" for v, ok in ahead.items())]
    return claim_result(n, HELD if learns and all(ahead.values()) else NOT_HELD, measured, details)


def mean_learner_success(learner_success: np.ndarray) -> tuple[float | None, int]:
    """``(mean learner_success, member-iterations)`` over the member-iterations with a finite value (an empty
    cell: the guide left the learner no episode; ``None`` when there are none)."""
    s = np.asarray(learner_success, float).ravel()
    keep = np.isfinite(s)
    return (float(np.mean(s[keep])) if keep.any() else None), int(keep.sum())


def claim_w2(readings: Mapping[str, tuple[float | None, int]], ran: list[str] | None = None) -> ClaimResult:
    """Claim W2 on ``{arm: mean_learner_success(...)}`` of the handover arms whose run folder has the column
    (``arm`` names the figure and variant); the row is checked on the first of ``ran`` (the handover figures
    loaded), the others named beside it."""
    ran = ran or [a.split()[0] for a in readings]
    figure = None if not ran else ran[0] + (f" (+{', '.join(ran[1:])})" if len(ran) > 1 else "")
    if not readings:
        why = ("no handover arm with a learner_success column (run folders written before the column lack it)"
               if ran else "no handover figure run")
        return claim_result("W2", NOT_RUN, why, figure=figure)
    known = {a: (float(r[0]), r[1]) for a, r in readings.items() if r[0] is not None}
    empty = [a for a in readings if a not in known]
    if not known:
        return claim_result("W2", NOT_RUN, f"no member-iteration with a learner_success in {', '.join(empty)} "
                                           "(the guide left the learner no episode)", figure=figure)
    holds = {a: r[0] >= W2_SUCCESS for a, r in known.items()}
    measured = "; ".join(f"{a}: {fmt_num(r[0], 3)} over {r[1]} member-iterations" for a, r in known.items())
    if empty:
        measured += "; " + "; ".join(f"{a}: no member-iteration with a learner_success" for a in empty)
    return claim_result("W2", HELD if all(holds.values()) else NOT_HELD, measured,
                        [f"{a} >= {W2_SUCCESS:g}: {h}" for a, h in holds.items()], figure=figure)


def exploit_lead_text(pbt_final: float | None, plain_final: float | None, exploit_final: float | None,
                      exploit_figure: str) -> str:
    """The text a Fetch claim's row on PBT adds when the exploit-only figure on its spec is loaded:
    ``"; pbt - no-assist: X; pbt - pbt-no-assist (her-push-exploit): Y"`` (``""`` without ``pbt``; ``n/a`` for
    an absent arm)."""
    if pbt_final is None:
        return ""
    lead = "pbt-no-assist absent" if exploit_final is None else fmt_num(_diff(pbt_final, exploit_final), 3)
    return (f"; pbt - no-assist: {fmt_num(_diff(pbt_final, plain_final), 3)}; "
            f"pbt - pbt-no-assist ({exploit_figure}): {lead}")
