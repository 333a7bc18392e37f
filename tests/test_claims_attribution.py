"""Claims A1-A2 (what the assist adds to PBT's exploit), J1-J3 (the handover curriculum) and W2 (the learner's
own success): the rules at their thresholds, and their rows from run folders; the learner's success beside
train_success in claim W and in the report's plots."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

from assistrl.analysis import evaluate_claims, load_runs, write_report
from assistrl.analysis.attribution_claims import claim_a, claim_j, claim_w2, exploit_lead_text
from assistrl.analysis.claims import HELD, NOT_HELD, NOT_RUN, ClaimResult

NR = 50  # bootstrap resamples (speed)
COLUMNS = ["repeat", "iteration", "member", "alpha", "train_return", "train_success", "eval_return", "eval_success",
           "env_steps", "wall_time_s", "cloned_from"]
Cell = Callable[[int, int], "float | None"]


def write_arm(path: Path, *, name: str, figure: str, top: float, rest: float = 0.0, schedule: str = "pbt",
              env: str = "FetchPush-v4", alpha: Cell | None = None, train_success: Cell | None = None,
              learner: Cell | None = None, members: int = 4, iterations: int = 8) -> Path:
    """A run folder whose top half by evaluation return (members below ``members / 2``) succeeds in ``top`` of
    its evaluations at every iteration, the rest in ``rest``; the cells take ``(iteration, member)``, a
    ``learner`` returning None writes an empty ``learner_success`` cell (``learner`` None: no such column)."""
    path.mkdir(parents=True, exist_ok=True)
    (path / "config.json").write_text(json.dumps({
        "name": name, "figure": figure, "env": env, "algo": "td3", "schedule": schedule, "population": members,
        "iterations": iterations, "steps_per_iteration": 1000, "eval_episodes": 10, "repeats": 1, "seed": 0}))

    def cell(fn: Cell | None, t: int, m: int, default: float | None = None) -> str:
        x = default if fn is None else fn(t, m)
        return "" if x is None else f"{x:.6g}"

    with (path / "results.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS + ([] if learner is None else ["learner_success"]))
        for t in range(iterations):
            for m in range(members):
                best = m < members // 2
                row = [0, t, m, cell(alpha, t, m, 0.0), "-20.0", cell(train_success, t, m, 0.0),
                       "-10.0" if best else "-40.0", f"{top if best else rest:.6g}", (t + 1) * 1000, 2.0 * (t + 1), ""]
                w.writerow(row + ([] if learner is None else [cell(learner, t, m)]))
    return path


def rows(root: Path, number: str) -> list[ClaimResult]:
    return [c for c in evaluate_claims(load_runs(sorted(root.iterdir())), n_resamples=NR) if c.number == number]


# ------------------------------------------------------------------------------------------- A1, A2
def test_a_holds_iff_pbt_leads_pbt_no_assist_by_0_1():
    assert claim_a("A1", 0.601, 0.5, 0.1).verdict == HELD
    assert claim_a("A1", 0.599, 0.5, 0.1).verdict == NOT_HELD
    assert claim_a("A1", 0.6, 0.5, 0.1).verdict == HELD  # 0.6 - 0.5 is 0.1 once rounded
    assert claim_a("A2", 0.4, 0.3, 0.5).verdict == HELD  # no-assist is reported, not required
    held = claim_a("A1", 0.601, 0.5, 0.1)
    assert "pbt 0.601, pbt-no-assist 0.500, no-assist 0.100" in held.measured
    assert "pbt - pbt-no-assist 0.101, pbt - no-assist 0.501, pbt-no-assist - no-assist 0.400" in held.measured
    alone = claim_a("A2", 0.5, 0.3)
    assert alone.verdict == HELD and "no-assist absent" in alone.measured and "pbt - no-assist n/a" in alone.measured
    missing = claim_a("A1", 0.6, None, 0.1)
    assert missing.verdict == NOT_RUN and missing.measured == "her-push-exploit variant(s) absent: pbt-no-assist"
    assert claim_a("A2", None, None).measured == "her-pick-exploit variant(s) absent: pbt, pbt-no-assist"


def test_a_rows_come_from_the_exploit_figures_run_folders(tmp_path: Path):
    fig = tmp_path / "her-push-exploit"
    write_arm(fig / "pbt", name="pbt", figure="her-push-exploit", top=0.65, rest=0.1)
    write_arm(fig / "no-assist", name="no-assist", figure="her-push-exploit", top=0.1, schedule="none")
    (a1,) = rows(tmp_path, "A1")
    assert a1.verdict == NOT_RUN and "pbt-no-assist" in a1.measured
    assert rows(tmp_path, "A2") == []  # her-pick-exploit not loaded: no row
    exploit = dict(name="pbt-no-assist", figure="her-push-exploit", schedule="pbt-no-assist")
    write_arm(fig / "pbt-no-assist", top=0.54, **exploit)
    (a1,) = rows(tmp_path, "A1")
    assert a1.verdict == HELD and "pbt - pbt-no-assist 0.110" in a1.measured, a1.measured
    write_arm(fig / "pbt-no-assist", top=0.56, **exploit)
    (a1,) = rows(tmp_path, "A1")
    assert a1.verdict == NOT_HELD and "pbt - pbt-no-assist 0.090" in a1.measured


# ------------------------------------------------------------------------------------------ J1-J3
def test_j1_needs_0_7_and_a_lead_of_0_1_over_the_fixed_decay():
    assert claim_j("J1", {"handover": 0.7, "fixed-decay": 0.6, "no-assist": 0.1}).verdict == HELD
    assert claim_j("J1", {"handover": 0.699, "fixed-decay": 0.0, "no-assist": 0.0}).verdict == NOT_HELD
    assert claim_j("J1", {"handover": 0.9, "fixed-decay": 0.801, "no-assist": 0.0}).verdict == NOT_HELD
    alone = claim_j("J1", {"handover": 0.9, "fixed-decay": 0.5})  # no-assist reported, not required
    assert alone.verdict == HELD and "no-assist absent" in alone.measured
    assert "handover - fixed-decay 0.400, handover - no-assist n/a" in alone.measured
    missing = claim_j("J1", {"handover": 0.9, "no-assist": 0.0})
    assert missing.verdict == NOT_RUN and missing.measured == "her-push-handover variant(s) absent: fixed-decay"


def test_j2_needs_0_3_and_leads_over_the_fixed_decay_and_no_assist():
    assert claim_j("J2", {"handover": 0.3, "fixed-decay": 0.2, "no-assist": 0.1}).verdict == HELD
    assert claim_j("J2", {"handover": 0.299, "fixed-decay": 0.0, "no-assist": 0.0}).verdict == NOT_HELD
    assert claim_j("J2", {"handover": 0.5, "fixed-decay": 0.401, "no-assist": 0.0}).verdict == NOT_HELD
    assert claim_j("J2", {"handover": 0.5, "fixed-decay": 0.0, "no-assist": 0.301}).verdict == NOT_HELD
    missing = claim_j("J2", {"handover": 0.5, "fixed-decay": 0.0})
    assert missing.verdict == NOT_RUN and missing.measured == "her-pick-handover variant(s) absent: no-assist"


def test_j3_needs_0_8_and_a_lead_of_0_1_over_pbt_no_assist():
    j3 = claim_j("J3", {"pbt": 0.8, "pbt-no-assist": 0.7, "no-assist": 0.1})
    assert j3.verdict == HELD and "pbt - pbt-no-assist 0.100, pbt - no-assist 0.700" in j3.measured
    assert claim_j("J3", {"pbt": 0.799, "pbt-no-assist": 0.0, "no-assist": 0.0}).verdict == NOT_HELD
    assert claim_j("J3", {"pbt": 0.9, "pbt-no-assist": 0.801, "no-assist": 0.0}).verdict == NOT_HELD
    assert claim_j("J3", {"pbt": None, "pbt-no-assist": 0.5}).verdict == NOT_RUN


def test_j_rows_and_w2_come_from_the_handover_figures_run_folders(tmp_path: Path):
    fig = tmp_path / "her-push-handover"
    # the learner's own success: 0.5 where the guide left it an episode, an empty cell where it left none (an
    # empty cell read as 0 would put the mean at 0.25)
    write_arm(fig / "handover", name="handover", figure="her-push-handover", top=0.75, schedule="handover",
              learner=lambda t, m: 0.5 if t % 2 else None, train_success=lambda t, m: 0.9)
    write_arm(fig / "no-assist", name="no-assist", figure="her-push-handover", top=0.1, schedule="none")
    j1, w2 = rows(tmp_path, "J1") + rows(tmp_path, "W2")
    assert j1.verdict == NOT_RUN and "fixed-decay" in j1.measured
    assert w2.verdict == HELD and w2.figures == "her-push-handover", w2
    assert w2.measured == "her-push-handover handover: 0.500 over 16 member-iterations"
    write_arm(fig / "fixed-decay", name="fixed-decay", figure="her-push-handover", top=0.64, schedule="linear")
    (j1,) = rows(tmp_path, "J1")
    assert j1.verdict == HELD and "handover 0.750, fixed-decay 0.640, no-assist 0.100" in j1.measured
    assert rows(tmp_path, "J2") == rows(tmp_path, "J3") == []  # their figures not loaded: no rows
    # a second handover figure whose learner falls short: W2 is not held, checked on the first figure loaded
    pbt_fig = tmp_path / "her-push-pbt-handover"
    write_arm(pbt_fig / "pbt", name="pbt", figure="her-push-pbt-handover", top=0.85, learner=lambda t, m: 0.49)
    (w2,) = rows(tmp_path, "W2")
    assert w2.verdict == NOT_HELD and w2.figures == "her-push-handover (+her-push-pbt-handover)"
    assert "her-push-pbt-handover pbt: 0.490 over 32 member-iterations" in w2.measured
    (j3,) = rows(tmp_path, "J3")
    assert j3.verdict == NOT_RUN and j3.measured == "her-push-pbt-handover variant(s) absent: pbt-no-assist"


def test_w2_is_not_run_without_the_learner_success_column(tmp_path: Path):
    fig = tmp_path / "her-push-handover"
    for name, top in (("handover", 0.75), ("fixed-decay", 0.5)):
        write_arm(fig / name, name=name, figure="her-push-handover", top=top, schedule="handover")
    (w2,) = rows(tmp_path, "W2")
    assert w2.verdict == NOT_RUN and "no handover arm with a learner_success column" in w2.measured


def test_w2_holds_iff_every_arm_with_a_learner_success_reaches_0_5():
    assert claim_w2({"her-push-handover handover": (0.5, 10)}).verdict == HELD
    assert claim_w2({"her-push-handover handover": (0.499, 10)}).verdict == NOT_HELD
    both = claim_w2({"her-push-handover handover": (0.6, 10), "her-pick-handover handover": (0.4, 10)})
    assert both.verdict == NOT_HELD and both.figures == "her-push-handover (+her-pick-handover)"
    assert claim_w2({}, ["her-push-handover"]).verdict == NOT_RUN
    # an arm whose learner never had an episode is named but not decided on
    assert claim_w2({"her-push-handover handover": (None, 0)}).verdict == NOT_RUN
    mixed = claim_w2({"her-push-handover handover": (0.7, 10), "her-pick-handover handover": (None, 0)})
    assert mixed.verdict == HELD and "her-pick-handover handover: no member-iteration" in mixed.measured


# ------------------------------------------------------------------------- W and the learner's success
def test_w_gives_the_learner_success_beside_train_success_without_changing_its_verdict(tmp_path: Path):
    fig = tmp_path / "her-push-guide"
    write_arm(fig / "no-assist", name="no-assist", figure="her-push-guide", top=0.1, schedule="none")

    def guided(learner: Cell | None = None) -> None:  # the guide's share 0.95 for 4 iterations, then 0.3
        write_arm(fig / "pbt", name="pbt", figure="her-push-guide", top=0.4, alpha=lambda t, m: 0.95 if t < 4 else 0.3,
                  train_success=lambda t, m: 0.85, learner=learner)

    guided()
    (w,) = rows(tmp_path, "W")
    assert w.verdict == HELD and w.measured == "her-push-guide: 0.850 over 16 member-iterations"
    assert not any("learner_success" in d for d in w.details)
    # the same arm with the learner's own success: 0.2 at the guided iterations, empty at one of them
    guided(learner=lambda t, m: None if (t, m) == (0, 0) else 0.2)
    (w,) = rows(tmp_path, "W")
    assert w.verdict == HELD, w
    assert w.measured == "her-push-guide: 0.850 over 16 member-iterations (learner_success 0.200 over 15 of them)"
    assert any("W reads train_success alone" in d for d in w.details)


# ------------------------------------------------------------ pbt - pbt-no-assist beside pbt - no-assist
def test_exploit_lead_text():
    assert exploit_lead_text(0.6, 0.1, 0.45, "her-pick-exploit") == (
        "; pbt - no-assist: 0.500; pbt - pbt-no-assist (her-pick-exploit): 0.150")
    assert exploit_lead_text(0.6, None, None, "her-push-exploit") == (
        "; pbt - no-assist: n/a; pbt - pbt-no-assist (her-push-exploit): pbt-no-assist absent")
    assert exploit_lead_text(None, 0.1, 0.4, "her-push-exploit") == ""


def test_b4_and_e5_give_pbt_minus_pbt_no_assist_when_the_exploit_figure_is_loaded(tmp_path: Path):
    pick = dict(env="FetchPickAndPlace-v4")
    write_arm(tmp_path / "her-pick" / "pbt", name="pbt", figure="her-pick", top=0.35, **pick)
    write_arm(tmp_path / "her-pick" / "no-assist", name="no-assist", figure="her-pick", top=0.1, schedule="none",
              **pick)
    push = tmp_path / "her-push-evidence2"
    write_arm(push / "pbt", name="pbt", figure="her-push-evidence2", top=0.62)
    write_arm(push / "no-assist", name="no-assist", figure="her-push-evidence2", top=0.1, schedule="none")
    (b4,), (e5,) = rows(tmp_path, "B4"), rows(tmp_path, "E5")
    before = {r.number: r for r in (b4, e5)}
    assert "pbt-no-assist" not in b4.measured and "pbt-no-assist" not in e5.measured
    write_arm(tmp_path / "her-pick-exploit" / "pbt-no-assist", name="pbt-no-assist", figure="her-pick-exploit",
              top=0.2, schedule="pbt-no-assist", **pick)
    write_arm(tmp_path / "her-push-exploit" / "pbt-no-assist", name="pbt-no-assist", figure="her-push-exploit",
              top=0.5, schedule="pbt-no-assist")
    (b4,), (e5,) = rows(tmp_path, "B4"), rows(tmp_path, "E5")
    assert b4.measured == (before["B4"].measured
                           + "; pbt - no-assist: 0.250; pbt - pbt-no-assist (her-pick-exploit): 0.150")
    assert e5.measured == (before["E5"].measured
                           + "; pbt - no-assist: 0.520; pbt - pbt-no-assist (her-push-exploit): 0.120")
    assert (b4.verdict, e5.verdict) == (before["B4"].verdict, before["E5"].verdict)
    assert b4.details == before["B4"].details and e5.details == before["E5"].details


# ------------------------------------------------------------------------------------------ the report
def test_the_report_prints_the_new_rules_and_plots_the_learners_success(tmp_path: Path):
    runs = tmp_path / "runs"
    fig = runs / "her-push-handover"
    write_arm(fig / "handover", name="handover", figure="her-push-handover", top=0.75, schedule="handover",
              learner=lambda t, m: 0.6, train_success=lambda t, m: 0.9)
    write_arm(fig / "fixed-decay", name="fixed-decay", figure="her-push-handover", top=0.6, schedule="linear",
              learner=lambda t, m: 0.3, train_success=lambda t, m: 0.8)
    write_arm(fig / "no-assist", name="no-assist", figure="her-push-handover", top=0.1, schedule="none")
    exploit = runs / "her-push-exploit"
    for name, top, schedule in (("pbt", 0.62, "pbt"), ("pbt-no-assist", 0.5, "pbt-no-assist")):
        write_arm(exploit / name, name=name, figure="her-push-exploit", top=top, schedule=schedule)
    text = write_report([fig, exploit], tmp_path / "out" / "REPORT.md", n_resamples=NR).read_text()
    for n in ("A1", "J1", "W2"):
        assert f"* **Claim {n}**" in text
    for n in ("A2", "J2", "J3"):
        assert f"* **Claim {n}**" not in text
    assert "| J1 |" in text and "| W2 |" in text and "| A1 |" in text
    assert "her-push-handover_learner_success.png" in text
    assert (tmp_path / "out" / "her-push-handover_learner_success.png").is_file()
    assert "her-push-exploit_learner_success.png" not in text  # no run of it has the column
