"""The report's "Final numbers per variant" table: every variant gets a row, claim or no claim."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_analysis import ALPHAS, NR, fig1_folder, fig4_folder, write_run

from assistrl.analysis import load_runs, write_report
from assistrl.analysis.fmt import fmt_ci
from assistrl.analysis.groups import alpha_groups, group_final
from assistrl.analysis.summary import GOAL_THRESHOLD, selection_signal, summary_threshold


def _pushers(t: int, m: int, r: int) -> float:
    """Members 0-3 of 8 succeed in every episode from iteration 15 on; the rest never do."""
    return 1.0 if (m < 4 and t >= 15) else 0.0


def _rows(text: str) -> dict[tuple[str, str], list[str]]:
    section = text.split("## Final numbers per variant", 1)[1].split("\n## ", 1)[0]
    rows = [line.strip("|").split(" | ") for line in section.splitlines() if line.startswith("| ")]
    return {(r[0].strip(), r[1].strip()): [c.strip() for c in r[2:]] for r in rows[2:]}  # past the header and its rule


def test_a_figure_without_a_claim_gets_each_variants_final_numbers(tmp_path: Path):
    fig = tmp_path / "her-push"
    write_run(fig / "pbt", name="pbt", figure="her-push", env="FetchPush-v4", algo="td3", repeats=1,
              eval_fn=lambda t, m, r: -50.0 * (1.0 - _pushers(t, m, r)), success_fn=_pushers, noise=0.0)
    write_run(fig / "no-assist", name="no-assist", figure="her-push", env="FetchPush-v4", algo="td3", repeats=1,
              schedule="none", eval_fn=lambda t, m, r: -50.0, success_fn=lambda t, m, r: 0.0, noise=0.0)
    text = write_report([fig], tmp_path / "REPORT.md", make_plots=False, n_resamples=NR).read_text()
    rows = _rows(text)
    assert set(rows) == {("her-push", "pbt"), ("her-push", "no-assist")}
    # top half = members 0-3 (success 1.0, return 0): a sample of one value, its interval collapsed;
    # population = all 8, half of them succeed: mean -25 and 0.5, an interval around it; first at 15
    pbt = rows["her-push", "pbt"]
    assert pbt[:3] == ["pbt", "1", "0.0 [0.0, 0.0]"] and pbt[4] == "1.00 [1.00, 1.00]"
    assert pbt[3].startswith("-25.0 [") and pbt[5].startswith("0.50 [") and pbt[5] != "0.50 [0.50, 0.50]"
    assert pbt[6] == "15 (eval_success >= 0.5)"
    assert rows["her-push", "no-assist"][4:] == ["0.00 [0.00, 0.00]", "0.00 [0.00, 0.00]",
                                                 "never (eval_success >= 0.5)"]
    assert "the last 2 of 20 iterations" in text
    # no claim reads her-push: no claims table of rows "not run", one sentence naming what is not checked
    claims = text.split("## Claims", 1)[1].split("\n## ", 1)[0]
    assert "No claim is checked on her-push." in claims and "| # |" not in claims and "not run" not in claims
    assert ("claims 1 and 2 (fig1), 3 (fig2), 4 (fig4), 5 (fig3), 6 and 8 (fig5), 7 (fig6)." in claims)


def test_a_partial_report_lists_the_claims_of_its_figures_and_names_the_others(tmp_path: Path):
    fig1 = fig1_folder(tmp_path)
    claims = write_report([fig1], tmp_path / "R.md", make_plots=False, n_resamples=NR).read_text()
    claims = claims.split("## Claims", 1)[1].split("\n## ", 1)[0]
    rows = [line.split(" | ")[0].strip("| ") for line in claims.splitlines() if line.startswith("| ")][2:]
    assert rows == ["1", "2"]  # claim 3 reads fig1 only as a fallback for fig2's no-assist
    assert "claims 3 (fig2), 4 (fig4), 5 (fig3), 6 and 8 (fig5), 7 (fig6)." in claims
    assert claims.split("\n\n")[1].endswith("0 not run. (One row per figure and rule a claim is checked on.)")


def test_the_threshold_is_the_envs_own_then_success_on_goal_envs_else_none(tmp_path: Path):
    lunar = write_run(tmp_path / "lunar", name="pbt", figure="fig1", eval_fn=lambda t, m, r: 10.0 * t, repeats=1)
    car = write_run(tmp_path / "car", name="pbt", figure="mountaincar", env="MountainCarContinuous-v0",
                    eval_fn=lambda t, m, r: 10.0 * t, repeats=1)
    push = write_run(tmp_path / "push", name="pbt", figure="push", env="FetchPush-v4",
                     eval_fn=lambda t, m, r: -50.0, success_fn=lambda t, m, r: 0.0, repeats=1)
    by_path = {run.path: run for run in load_runs([lunar, car, push])}
    assert summary_threshold(by_path[lunar]) == ("eval_return", 100.0)
    assert summary_threshold(by_path[push]) == GOAL_THRESHOLD
    assert summary_threshold(by_path[car]) is None
    text = write_report([lunar, car], tmp_path / "R.md", make_plots=False, n_resamples=NR).read_text()
    rows = _rows(text)
    assert rows["fig1", "pbt"][-1] == "10 (eval_return >= 100.0)"  # 10 * t, noise 5: reaches 100 at t = 10
    assert rows["mountaincar", "pbt"][-3:] == ["n/a", "n/a", "n/a"]  # no success column, no threshold


def test_a_constant_alpha_variant_gets_a_row_per_assigned_alpha_over_every_member_of_the_group(tmp_path: Path):
    fig = fig4_folder(tmp_path)
    rows = _rows(write_report([fig], tmp_path / "R.md", make_plots=False, n_resamples=NR).read_text())
    assert [v for f, v in rows] == ["constant"] + [f"constant, alpha {a:g}" for a in ALPHAS]
    run = load_runs([fig])[0]
    groups = alpha_groups(run)
    for alpha in ALPHAS:
        expected = group_final(run.grid("eval_return"), groups[alpha], iterations=run.iterations, n_resamples=NR)
        row = rows["fig4", f"constant, alpha {alpha:g}"]
        assert row[2] == "n/a" and row[3] == fmt_ci(expected)
    # fig4_folder: alpha >= 0.1 evaluates at -150 throughout, the others rise by 15 per iteration from -200,
    # so with the threshold at 0 a small-alpha group's mean gets there at iteration 13 or 14 (noise 5)
    text = write_report([fig], tmp_path / "T.md", make_plots=False, n_resamples=NR,
                        thresholds={"LunarLander": ("eval_return", 0.0)}).read_text()
    firsts = {v: row[-1] for (f, v), row in _rows(text).items()}
    assert firsts["constant, alpha 1"] == firsts["constant, alpha 0.1"] == "never (eval_return >= 0.0)"
    assert firsts["constant, alpha 0"] in {"13 (eval_return >= 0.0)", "14 (eval_return >= 0.0)"}


def test_the_selection_signal_replays_the_quantiles_pbt_picked_in_committed_runs():
    """The top and bottom quantiles rebuilt from results.csv are those the run's lineage.csv records:
    every replaced member is in the bottom, every parent in the top (ties included: push ties often)."""
    import csv
    from collections import defaultdict

    from assistrl.analysis.selection import exploit_quantiles
    from assistrl.schedules.pbt_config import PBTConfig

    root = Path(__file__).resolve().parents[1] / "docs" / "results"
    checked = 0
    for fig in ("push", "fig5", "fig1"):
        run = load_runs([root / fig / "pbt"])[0]
        q = PBTConfig(**run.config["pbt"]).quantile_size(run.shape[2])
        scores, failed = run.grid("eval_return"), run.grid("failed")
        events: dict[tuple[int, int], list[tuple[int, int]]] = defaultdict(list)
        with open(root / fig / "pbt" / "lineage.csv", newline="") as f:
            for row in csv.DictReader(f):
                events[int(row["repeat"]), int(row["iteration"])].append((int(row["member"]), int(row["parent"])))
        for (r, t), pairs in events.items():
            top, bottom = exploit_quantiles(scores[r, t], failed[r, t] == 1, q)
            assert sorted(m for m, _ in pairs) == bottom, (fig, r, t)
            assert {p for _, p in pairs} <= set(top), (fig, r, t)
            checked += 1
    assert checked == 59 + 60 + 3 * 59  # fig5 was trained by a trainer that also exploited after its last iteration
    # that step shaped no training: the signal leaves it out
    assert selection_signal(load_runs([root / "fig5" / "pbt"])[0]).steps == 59


def test_the_selection_signal_counts_steps_the_scores_decided_and_steps_without_a_signal():
    from assistrl.analysis.selection import _decided

    no = np.zeros(8, dtype=bool)
    assert _decided(np.arange(8.0), no, 2) == (True, False)
    assert _decided(np.full(8, -50.0), no, 2) == (False, True)  # every member the same: no signal at all
    # a tie across the top quantile's edge: which of members 5 and 6 may be a parent is the index's choice
    assert _decided(np.array([0, 1, 2, 3, 4, 6, 6, 7.0]), no, 2) == (False, False)
    # a tie across the bottom quantile's edge
    assert _decided(np.array([0, 1, 1, 3, 4, 5, 6, 7.0]), no, 2) == (False, False)
    # ties inside the middle change nothing; a failed member is replaced whatever it scored
    assert _decided(np.array([0, 1, 3, 3, 3, 3, 6, 7.0]), no, 2) == (True, False)
    dead = no.copy()
    dead[5] = True
    assert _decided(np.array([0, 1, 2, 3, 4, np.nan, 6, 7.0]), dead, 2) == (True, False)
    # a failed member that scored like a live one at the bottom edge: whether member 0 is replaced as
    # well is the index's choice (it is, when the failed member ranks above it)
    dead = no.copy()
    dead[6] = True
    assert _decided(np.array([1, 9, 8, 7, 6, 5, 1, 0.5]), dead, 2) == (False, False)


def test_the_report_gives_each_pbt_variant_its_selection_signal(tmp_path: Path):
    fig = tmp_path / "her-push"
    write_run(fig / "pbt", name="pbt", figure="her-push", env="FetchPush-v4", algo="td3", repeats=1,
              eval_fn=lambda t, m, r: -50.0 * (1.0 - _pushers(t, m, r)), success_fn=_pushers, noise=0.0)
    # the lineage of 19 exploit steps (after iterations 0-18); who copied whom does not enter the count
    rows = [f"0,{t},{m},0,0.1,0.1" for t in range(19) for m in (6, 7)]
    (fig / "pbt" / "lineage.csv").write_text("repeat,iteration,member,parent,alpha_before,alpha_after\n"
                                             + "\n".join(rows) + "\n")
    text = write_report([fig], tmp_path / "REPORT.md", make_plots=False, n_resamples=NR).read_text()
    # 20 iterations, 19 exploit steps: 0-14 every member at -50 (all tied); from 15 on members 0-3 of 8
    # at 0 and the rest at -50, so both quantiles of 2 cut through a tie (0-3 at the top, 4-7 at the bottom)
    assert "- her-push pbt: decided 0 of 19 exploit steps, all tied in 15" in text


def test_the_sentence_on_unchecked_claims_agrees_with_their_number():
    from assistrl.analysis.claims import ClaimResult
    from assistrl.analysis.report import _unchecked_line

    def row(n: int, fig: str) -> ClaimResult:
        return ClaimResult(number=n, claim="", figures=fig, verdict="not run", measured="")

    assert _unchecked_line([row(3, "fig2 (+fig1)")]) == (
        "Not checked here, its figure not being among these runs: claim 3 (fig2). "
        "A report over that figure's folder as well checks it.")
    assert _unchecked_line([row(8, "fig5 (rule v1: top-half onset)"), row(8, "fig5 (rule v2)"), row(7, "fig6")]) == (
        "Not checked here, their figures not being among these runs: claims 8 (fig5), 7 (fig6). "
        "A report over those figures' folders as well checks them.")


def test_every_committed_evidence_copy_replays_as_decided_by_evidence():
    """The report replays each committed evidence-rule run with the options it trained under (a config.json
    that names no window was made with 1, whatever today's default): every copy selection.csv records as
    decided by evidence is found so again, none by index."""
    import csv

    root = Path(__file__).resolve().parents[1] / "docs" / "results"
    found = sorted(root.glob("*/pbt/selection.csv"))
    if not found:
        pytest.skip("no committed results in this checkout")
    windows = set()
    for path in found:
        run = load_runs([path.parent])[0]
        sig = selection_signal(run)
        last = int(run.config["iterations"]) - 1
        with open(path, newline="") as f:
            recorded = sum(r["decided"] == "evidence" and int(r["iteration"]) < last for r in csv.DictReader(f))
        assert (sig.by_evidence, sig.by_index, sig.unreplayed) == (recorded, 0, 0), path
        windows.add(int((run.config.get("pbt") or {}).get("evidence_window", 1)))
    assert windows >= {1, 3}  # runs made before the window and with it


def test_a_recorded_pbt_table_reads_as_the_trainer_that_wrote_it_had_it():
    from assistrl.spec.schedule import recorded_pbt

    assert recorded_pbt({"pbt": {"selection": "evidence"}, "eval_episodes": 10}).evidence_window == 1
    assert recorded_pbt({"pbt": {"selection": "evidence", "evidence_window": 3}}).evidence_window == 3
    assert recorded_pbt({"pbt": {}, "eval_episodes": 10}).selection == "paper"
    assert recorded_pbt({}).selection == "paper"
