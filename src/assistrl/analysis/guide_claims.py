"""Claims G1-G3 and W: the assist's guide in jump-start mode (``env_kwargs.mode = "jumpstart"``, alpha a
share in [0, 1]) with executed replay and PBT, on FetchPush (TD3 + HER and PPO) and FetchPickAndPlace
(TD3 + HER), and their pure rules.

The statements are rows of :data:`assistrl.analysis.claims.CLAIMS`, checked on the figures
``her-push-guide``, ``her-pick-guide`` and ``push-guide``; they were written down, with these rules,
before any paper-budget run of those presets (``docs/results/README.md``, "Training wheels that
hold"). W reads the training episodes of the three ``pbt`` arms; where a run's results.csv has
``learner_success`` (the learner's own credit, written by later runs), W's row gives its mean beside
train_success, which W alone reads. A claim's row appears only when its figure (for W, one of the three)
was loaded.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .beyond import B_FINAL_ITERATIONS
from .claims import HELD, NOT_HELD, NOT_RUN, ClaimId, ClaimResult, claim_result
from .fmt import fmt_num

__all__ = ["GUIDE_FIGURES", "GUIDE_RULES", "GUIDE_TARGETS", "W_ALPHA", "W_SUCCESS", "claim_g", "claim_w",
           "guided_learner_success", "guided_train_success"]

#: the figure each of claims G1-G3 is checked on
GUIDE_FIGURES: dict[ClaimId, str] = {"G1": "her-push-guide", "G2": "her-pick-guide", "G3": "push-guide"}
#: per claim, the top-half final success ``pbt`` must reach and its lead over ``no-assist``
GUIDE_TARGETS: dict[ClaimId, tuple[float, float]] = {"G1": (0.6, 0.3), "G2": (0.3, 0.2), "G3": (0.3, 0.2)}
#: Claim W: training episodes at a share of at least ``W_ALPHA`` must succeed in at least ``W_SUCCESS``
W_ALPHA, W_SUCCESS = 0.9, 0.8

GUIDE_RULES: dict[ClaimId, str] = {
    **{n: f"""\
* **Claim {n}** ({fig}): `final` = mean over the last {B_FINAL_ITERATIONS} iterations of the top-half mean
  eval_success (the top half ranked by evaluation return; evaluation at alpha 0, the guide never acts).
  Held iff `pbt` final >= {GUIDE_TARGETS[n][0]:g} and `pbt` final >= `no-assist` final + {GUIDE_TARGETS[n][1]:g}.
""" for n, fig in GUIDE_FIGURES.items()},
    "W": f"""\
* **Claim W** (the pbt arms of her-push-guide, her-pick-guide and push-guide): per figure, the mean
  train_success of the member-iterations trained at alpha >= {W_ALPHA:g} (the guide's share). Held iff it
  is >= {W_SUCCESS:g} in every figure that ran and has such member-iterations.
""",
}


def claim_g(n: ClaimId, pbt_final: float | None, plain_final: float | None) -> ClaimResult:
    """Claim ``n`` (G1-G3) on the top-half final success of its figure's ``pbt`` and ``no-assist``
    (``None``: the variant is absent)."""
    figure = GUIDE_FIGURES[n]
    if pbt_final is None or plain_final is None:
        missing = [v for v, x in (("pbt", pbt_final), ("no-assist", plain_final)) if x is None]
        return claim_result(n, NOT_RUN, f"{figure} variant(s) absent: {', '.join(missing)}")
    least, lead = GUIDE_TARGETS[n]
    # the lead rounded to 9 decimals: 0.3 - 0.1 is 0.2 (in floats it is 0.19999999999999998)
    learns, ahead = pbt_final >= least, round(pbt_final - plain_final, 9) >= lead
    measured = (f"top-half final success (last {B_FINAL_ITERATIONS} iterations): pbt {fmt_num(pbt_final, 3)}, "
                f"no-assist {fmt_num(plain_final, 3)}")
    return claim_result(n, HELD if learns and ahead else NOT_HELD, measured,
                        [f"pbt >= {least:g}: {learns}", f"pbt >= no-assist + {lead:g}: {ahead}"])


def guided_train_success(alpha: np.ndarray, train_success: np.ndarray) -> tuple[float | None, int]:
    """``(mean train_success, member-iterations)`` over the member-iterations trained at alpha >=
    :data:`W_ALPHA` with a finite train_success (``None`` when there are none)."""
    a, s = np.asarray(alpha, float).ravel(), np.asarray(train_success, float).ravel()
    keep = (a >= W_ALPHA) & np.isfinite(s)
    return (float(np.mean(s[keep])) if keep.any() else None), int(keep.sum())


def guided_learner_success(alpha: np.ndarray, train_success: np.ndarray,
                           learner_success: np.ndarray) -> tuple[float | None, int]:
    """``(mean learner_success, member-iterations)`` over the member-iterations :func:`guided_train_success`
    reads that have a finite learner_success (an empty cell: the guide left the learner no episode; ``None``
    when there are none)."""
    a, s = np.asarray(alpha, float).ravel(), np.asarray(train_success, float).ravel()
    lrn = np.asarray(learner_success, float).ravel()
    keep = (a >= W_ALPHA) & np.isfinite(s) & np.isfinite(lrn)
    return (float(np.mean(lrn[keep])) if keep.any() else None), int(keep.sum())


def claim_w(readings: Mapping[str, tuple[float | None, int]], ran: list[str] | None = None,
            learner: Mapping[str, tuple[float | None, int]] | None = None) -> ClaimResult:
    """Claim W on ``{figure: guided_train_success(...)}`` of the guide figures whose pbt arm was read; the
    row is checked on the first of ``ran`` (the guide figures loaded), the others named beside it.
    ``learner``: ``{figure: guided_learner_success(...)}`` of the arms whose results.csv has
    ``learner_success``, given beside train_success (the verdict does not read it)."""
    ran = ran or list(readings)
    figure = None if not ran else ran[0] + (f" (+{', '.join(ran[1:])})" if len(ran) > 1 else "")
    known = {f: (float(r[0]), r[1]) for f, r in readings.items() if r[0] is not None}
    if not known:
        why = f"no pbt arm of a guide figure trained at alpha >= {W_ALPHA:g}" if readings else "no guide figure run"
        return claim_result("W", NOT_RUN, why, figure=figure)
    holds = {f: r[0] >= W_SUCCESS for f, r in known.items()}
    learner = learner or {}

    def beside(f: str) -> str:
        if f not in learner:
            return ""
        mean, n = learner[f]
        return f" (learner_success {fmt_num(mean, 3)} over {n} of them)"

    measured = "; ".join(f"{f}: {fmt_num(r[0], 3)} over {r[1]} member-iterations{beside(f)}" for f, r in known.items())
    details = [f"{f} >= {W_SUCCESS:g}: {h}" for f, h in holds.items()]
    if any(f in learner for f in known):
        details.append("learner_success: the success of the training episodes in which the learner took a step "
                       "(its own credit, not the guide's), given beside train_success; W reads train_success alone")
    return claim_result("W", HELD if all(holds.values()) else NOT_HELD, measured, details, figure=figure)
