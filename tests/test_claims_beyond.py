"""Claims B1-B5 and E1-E4 (beyond the paper): the rules on synthetic numbers, and their rows from run
folders."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from test_analysis import NR, fetch_folder, write_run

from assistrl.analysis import evaluate_claims, load_runs
from assistrl.analysis.beyond import claim_b1, claim_b2, claim_b3, claim_b4, claim_b5
from assistrl.analysis.claims import HELD, NOT_HELD, NOT_RUN, claim_result
from assistrl.analysis.evidence import _last_mean
from assistrl.analysis.selection_claims import claim_e1, claim_e2, claim_e3, claim_e4


def test_b1_needs_the_assisted_arm_to_push_and_the_plain_arm_not_to():
    assert claim_b1(0.5, 0.1).verdict == HELD
    assert claim_b1(0.49, 0.0).verdict == NOT_HELD
    assert claim_b1(0.9, 0.11).verdict == NOT_HELD
    # a value just above the threshold fails the rule and does not print as the threshold
    near = claim_b1(0.1, 0.1021)
    assert near.verdict == NOT_HELD and "no-assist 0.102" in near.measured
    assert claim_b1(None, 0.0).verdict == NOT_RUN and "pbt" in claim_b1(None, 0.0).measured


def test_b1_is_checked_on_push_and_on_its_force_ablation_in_rows_of_their_own(tmp_path: Path):
    # push: the assisted arm learns (success up to 0.95), the plain arm stays at 0 -> held; push-force: its
    # assisted arm stays at 0 -> not held; the figure column names each
    fetch_folder(tmp_path, "push")
    write_run(tmp_path / "push-force" / "pbt", name="pbt", figure="push-force", env="FetchPush-v4",
              eval_fn=lambda t, m, r: -50.0, success_fn=lambda t, m, r: 0.0, noise=0.5)
    b1 = [c for c in evaluate_claims(load_runs(sorted(tmp_path.iterdir())), n_resamples=NR) if c.number == "B1"]
    assert [(c.figures, c.verdict) for c in b1] == [("push", HELD), ("push-force", NOT_RUN)]
    assert "push-force variant(s) absent: no-assist" in b1[1].measured
    write_run(tmp_path / "push-force" / "no-assist", name="no-assist", figure="push-force", env="FetchPush-v4",
              schedule="none", eval_fn=lambda t, m, r: -50.0, success_fn=lambda t, m, r: 0.0, noise=0.5)
    b1 = [c for c in evaluate_claims(load_runs(sorted(tmp_path.iterdir())), n_resamples=NR) if c.number == "B1"]
    assert [(c.figures, c.verdict) for c in b1] == [("push", HELD), ("push-force", NOT_HELD)]
    assert "pbt 0.000, no-assist 0.000" in b1[1].measured


def test_b2_needs_an_earlier_reach_and_no_lower_end():
    assert claim_b2(5, 9, 0.97, 0.99).verdict == HELD  # earlier, and within 0.05 below
    assert claim_b2(5, None, 0.95, 0.2).verdict == HELD  # no-assist never reaches
    assert claim_b2(9, 9, 1.0, 1.0).verdict == NOT_HELD  # not earlier
    assert claim_b2(None, None, 0.5, 0.5).verdict == NOT_HELD  # pbt never reaches
    assert claim_b2(3, 9, 0.90, 0.96).verdict == NOT_HELD  # ends more than 0.05 lower
    assert claim_b2(None, None, None, 0.5).verdict == NOT_RUN


def test_b3_counts_repeats():
    assert claim_b3([95, 91, 10], [-5, 60, 0]).verdict == HELD
    assert claim_b3([95, 89, 10], [-5, 0, 0]).verdict == NOT_HELD  # only 1 of 3 assisted repeats >= 90
    assert claim_b3([95, 95, 95], [50, 60, 0]).verdict == NOT_HELD  # 50 is not below 50
    assert claim_b3(None, [0, 0, 0]).verdict == NOT_RUN


def test_b4_needs_success_and_a_lead_over_no_assist():
    assert claim_b4(0.3, 0.1).verdict == HELD
    assert claim_b4(0.29, 0.0).verdict == NOT_HELD  # below 0.3
    assert claim_b4(0.5, 0.31).verdict == NOT_HELD  # a lead of 0.19
    assert claim_b4(0.5, 0.3).verdict == HELD  # a lead of exactly 0.2
    assert claim_b4(None, 0.0).verdict == NOT_RUN and "her-pick" in claim_b4(None, 0.0).measured


def test_b5_counts_repeats_on_both_sides():
    assert claim_b5([-120, -150, -200], [-200, -190, -120]).verdict == HELD  # 2 of 3 each, thresholds inclusive
    assert claim_b5([-120, -151, -200], [-200, -200, -200]).verdict == NOT_HELD  # 1 of 3 assisted repeats
    assert claim_b5([-120, -120, -120], [-189, -200, -150]).verdict == NOT_HELD  # 1 of 3 plain repeats fail
    assert claim_b5(None, [-200] * 3).verdict == NOT_RUN


def test_b4_and_b5_are_read_from_her_pick_and_mountaincar_discrete_run_folders(tmp_path: Path):
    # her-pick: the top half (by evaluation return) of the assisted arm succeeds in 0.6, the other half in 0.2;
    # B4 reads the top half's success, so with no-assist at 0.1 it holds, and with no-assist at 0.45 the lead fails
    def pick(success: float, rest: float) -> dict:
        return dict(eval_fn=lambda t, m, r: -50.0 * (1 - (success if m < 4 else rest)),
                    success_fn=lambda t, m, r: success if m < 4 else rest)

    def b_rows(number: str) -> list:
        return [c for c in evaluate_claims(load_runs(sorted(tmp_path.iterdir())), n_resamples=NR) if c.number == number]

    kw = dict(figure="her-pick", env="FetchPickAndPlace-v4", algo="td3", repeats=1, noise=0.0)
    write_run(tmp_path / "her-pick" / "pbt", name="pbt", **kw, **pick(0.6, 0.2))
    (b4,) = b_rows("B4")
    assert b4.verdict == NOT_RUN and "her-pick variant(s) absent: no-assist" in b4.measured
    write_run(tmp_path / "her-pick" / "no-assist", name="no-assist", schedule="none", **kw, **pick(0.1, 0.1))
    (b4,) = b_rows("B4")
    assert b4.verdict == HELD and "pbt 0.600, no-assist 0.100" in b4.measured
    write_run(tmp_path / "her-pick" / "no-assist", name="no-assist", schedule="none", **kw, **pick(0.45, 0.0))
    (b4,) = b_rows("B4")
    assert b4.verdict == NOT_HELD and "no-assist 0.450" in b4.measured
    # mountaincar-discrete: one final per repeat; the plain arm fails (<= -190) in repeats 0 and 1, not in 2
    kw = dict(figure="mountaincar-discrete", env="MountainCar-v0", repeats=3, noise=0.0)
    write_run(tmp_path / "mountaincar-discrete" / "pbt", name="pbt", eval_fn=lambda t, m, r: -110.0 - r, **kw)
    write_run(tmp_path / "mountaincar-discrete" / "no-assist", name="no-assist", schedule="none",
              eval_fn=lambda t, m, r: -200.0 if r < 2 else -120.0, **kw)
    (b5,) = b_rows("B5")
    assert b5.verdict == HELD, b5.measured
    assert "(3 of 3 >= -150)" in b5.measured and "(2 of 3 <= -190)" in b5.measured


def test_e_claims_follow_their_rows_and_numbers():
    held, not_held = (claim_result(n, v, "x", figure="fig1-evidence") for n, v in ((1, HELD), (2, NOT_HELD)))
    assert claim_e1([held, held]).verdict == HELD
    assert claim_e1([held, not_held]).verdict == NOT_HELD
    assert claim_e1([]).verdict == NOT_RUN
    assert claim_e2(0.5, 0).verdict == HELD
    assert claim_e2(0.6, 1).verdict == NOT_HELD  # a copy member index decided
    assert claim_e2(0.49, 0).verdict == NOT_HELD
    assert claim_e2(None, None).verdict == NOT_RUN
    assert claim_e3(0.6).verdict == HELD and claim_e3(0.59).verdict == NOT_HELD and claim_e3(None).verdict == NOT_RUN
    e4 = claim_e4([held, held, held], by_evidence=12, decisions=48)
    assert "claim 1: held; claim 1: held; claim 1: held" in e4.measured
    assert e4.verdict == HELD and "12 of 48 (0.25)" in e4.measured
    assert claim_e4([held, not_held], 1, 4).verdict == NOT_HELD


def test_final_is_the_mean_of_the_last_six_finite_iterations():
    curve = np.r_[np.zeros(10), [1, 1, 1, math.nan, 1, 1, 4]]
    assert _last_mean(curve) == (1 + 1 + 1 + 1 + 4) / 5
    assert math.isnan(_last_mean(np.full(4, math.nan)))
