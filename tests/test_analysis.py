"""assistrl.analysis on synthetic run folders written by hand (no trainer involved)."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from assistrl.analysis import (
    HELD,
    NOT_HELD,
    NOT_RUN,
    FinalStat,
    VariantSummary,
    beats,
    bootstrap_ci,
    evaluate_claims,
    expand_run_dirs,
    load_run,
    load_runs,
    plot_runs,
    top_half_band,
    top_half_mask,
    top_half_mean,
    top_half_median,
    write_report,
)
from assistrl.analysis.claims import (
    READINGS_SECTION,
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
from assistrl.analysis.io import group_by_figure
from assistrl.analysis.readings import ReadingTally, reading_rule, readings_section, rule_conclusion
from assistrl.analysis.stats import final_window, first_reach, summarize_variant

NR = 100  # bootstrap resamples in tests (speed)
COLUMNS = ["repeat", "iteration", "member", "alpha", "train_return", "eval_return", "eval_success", "env_steps",
           "wall_time_s", "cloned_from"]
Fn = Callable[[int, int, int], float]


def write_run(
    path: Path,
    *,
    name: str,
    figure: str | None,
    eval_fn: Fn,
    train_fn: Fn | None = None,
    alpha_fn: Fn | None = None,
    success_fn: Fn | None = None,
    env: str = "LunarLander-v3",
    algo: str = "ppo",
    schedule: str = "pbt",
    repeats: int = 2,
    members: int = 8,
    iterations: int = 20,
    noise: float = 5.0,
    step_until: int | None = None,
    seed: int = 0,
) -> Path:
    """Write config.json and results.csv; the functions take (iteration, member, repeat)."""
    path.mkdir(parents=True, exist_ok=True)
    cfg = {
        "name": name, "figure": figure, "env": env, "algo": algo, "schedule": schedule, "population": members,
        "iterations": iterations, "steps_per_iteration": 1000, "eval_episodes": 10, "repeats": repeats, "seed": seed,
    }
    if step_until is not None:
        cfg["step_until"] = step_until
    (path / "config.json").write_text(json.dumps(cfg))
    rng = np.random.default_rng(seed)
    with (path / "results.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in range(repeats):
            for t in range(iterations):
                for m in range(members):
                    ev = eval_fn(t, m, r) + noise * rng.standard_normal()
                    tr = (train_fn or eval_fn)(t, m, r) + noise * rng.standard_normal()
                    alpha = alpha_fn(t, m, r) if alpha_fn else 0.0
                    succ = "" if success_fn is None else f"{success_fn(t, m, r):.3f}"
                    train_cell = "" if (t == 0 and m == 0) else f"{tr:.3f}"  # one empty cell: no finished episode
                    w.writerow([r, t, m, f"{alpha:.6g}", train_cell, f"{ev:.3f}", succ, (t + 1) * 1000, 2.0 * (t + 1),
                                m - 1 if m % 4 == 3 else ""])
    return path


def learner(rate: float, start: float = -200.0, top: float = 250.0) -> Fn:
    """Return that rises linearly at ``rate`` per iteration (capped), better for lower member ids."""
    return lambda t, m, r: min(top, start + rate * t) - 3.0 * m


def pbt_alpha(t: int, m: int, r: int) -> float:
    """A schedule shaped like Figure 1: small, up around 10-20, down at the end."""
    base = 1e-3 if t < 5 else (3e-2 if 10 <= t <= 20 else (1e-2 if t < 27 else 1e-4))
    return base * (1.0 + 0.1 * m)


def fig1_folder(root: Path, pbt_rate: float = 40.0, none_rate: float = 5.0, iterations: int = 30) -> Path:
    fig = root / "fig1"
    write_run(fig / "pbt", name="pbt", figure="fig1", eval_fn=learner(pbt_rate), train_fn=learner(pbt_rate, start=-150),
              alpha_fn=pbt_alpha, iterations=iterations)
    write_run(fig / "no-assist", name="no-assist", figure="fig1", eval_fn=learner(none_rate), schedule="none",
              iterations=iterations, seed=1)
    (fig / "figure.json").write_text(json.dumps({"figure": "fig1", "wall_time_s": 123.0}))
    return fig


ALPHAS = [0.0, 1e-4, 1e-3, 0.1, 1.0]


def constant_alpha(t: int, m: int, r: int) -> float:
    return ALPHAS[m % len(ALPHAS)]


def fig4_folder(root: Path, tiny_helps: bool = True, figure: str = "fig4", repeats: int = 2) -> Path:
    """Constant schedule: alpha >= 0.1 trains well but evaluates badly; alpha 1 trains worse than 0.1."""
    def ev(t: int, m: int, r: int) -> float:
        a = constant_alpha(t, m, r)
        if a >= 0.1:
            return -150.0
        bonus = 20.0 if (a == 1e-4 and tiny_helps) else (-20.0 if a == 1e-4 else 0.0)
        return -200 + 15.0 * t + bonus

    def tr(t: int, m: int, r: int) -> float:
        a = constant_alpha(t, m, r)
        return {0.1: 200.0, 1.0: 100.0}.get(a, ev(t, m, r))

    write_run(root / figure / "constant", name="constant", figure=figure, schedule="constant", eval_fn=ev, train_fn=tr,
              alpha_fn=constant_alpha, members=10, repeats=repeats)
    return root / figure


def fig3_folder(root: Path, s: int = 10, figure: str = "fig3", collapse: bool = True) -> Path:
    """Step schedule: assigned alpha until s, then 0; high-assist groups collapse after the switch
    (``collapse=False``: every group learns alike, the assist giving the high groups nothing to lose)."""
    def alpha(t: int, m: int, r: int) -> float:
        return constant_alpha(t, m, r) if t < s else 0.0

    def ev(t: int, m: int, r: int) -> float:
        a = constant_alpha(t, m, r)
        if a >= 0.1 and collapse:
            return -150.0 if t < s + 3 else -150.0 + 10 * (t - s - 3)
        return -200 + 15.0 * t

    def tr(t: int, m: int, r: int) -> float:
        a = constant_alpha(t, m, r)
        return 200.0 if (a >= 0.1 and t < s and collapse) else ev(t, m, r)

    write_run(root / figure / "step", name="step", figure=figure, schedule="step", eval_fn=ev, train_fn=tr,
              alpha_fn=alpha, members=10, step_until=s)
    return root / figure


def fetch_folder(root: Path, fig: str = "fig5", algo: str = "ppo") -> Path:
    def succ_pbt(t: int, m: int, r: int) -> float:
        return float(np.clip((t - 5) / 10.0, 0, 1)) * (1 - 0.05 * m)

    def alpha(t: int, m: int, r: int) -> float:
        return (0.01 if t < 5 else (1.0 if t < 12 else 0.05)) * (1 + 0.05 * m)

    write_run(root / fig / "pbt", name="pbt", figure=fig, env="FetchReach-v4", algo=algo,
              eval_fn=lambda t, m, r: -50 * (1 - succ_pbt(t, m, r)),
              success_fn=succ_pbt, alpha_fn=alpha, noise=0.5)
    write_run(root / fig / "no-assist", name="no-assist", figure=fig, env="FetchReach-v4", algo=algo, schedule="none",
              eval_fn=lambda t, m, r: -50.0, success_fn=lambda t, m, r: 0.0, noise=0.5)
    return root / fig


def vs(name: str, mean: float, lo: float, hi: float, reach: int | None, metric: str = "eval_return",
       thr: float = 100.0) -> VariantSummary:
    return VariantSummary(name, FinalStat(mean, lo, hi, 10, 18, 19), reach, metric, thr, 20)


# ------------------------------------------------------------------------------------ statistics
def test_top_half_hand_checked() -> None:
    # 2 iterations x 4 members; at t=0 members 2 and 0 are best, at t=1 members 3 and 1.
    ev = np.array([[10.0, 0.0, 20.0, -5.0], [1.0, 7.0, np.nan, 9.0]])
    train = np.array([[100.0, 200.0, 300.0, 400.0], [1.0, 2.0, 3.0, 4.0]])
    alpha = np.array([[0.1, 0.2, 0.3, 0.4], [1.0, 2.0, 3.0, 5.0]])
    assert top_half_mask(ev).tolist() == [[True, False, True, False], [False, True, False, True]]
    assert top_half_mean(ev).tolist() == [15.0, 8.0]
    assert top_half_mean(train, ev).tolist() == [200.0, 3.0]  # train returns of the eval-selected members
    assert top_half_median(alpha, ev).tolist() == pytest.approx([0.2, 3.5])
    # odd population: ceil(3/2) = 2, ties to the lower member id
    assert top_half_mask(np.array([1.0, 1.0, 1.0])).tolist() == [True, True, False]


def test_top_half_pools_repeats() -> None:
    ev = np.array([[[1.0, 2.0, 3.0, 4.0]], [[10.0, 20.0, 30.0, 40.0]]])  # 2 repeats, 1 iteration
    assert top_half_mean(ev).tolist() == [pytest.approx((3 + 4 + 30 + 40) / 4)]


def test_bootstrap_band_contains_mean_and_degenerate_cases() -> None:
    rng = np.random.default_rng(0)
    ev = rng.normal(size=(2, 6, 8)) * 10 + np.arange(6)[None, :, None] * 5
    b = top_half_band(ev, ev, n_resamples=NR)
    assert np.all(b.low <= b.center) and np.all(b.center <= b.high) and np.all(b.high > b.low)
    assert b.n.tolist() == [8] * 6
    assert bootstrap_ci([3.0], n_resamples=NR) == (3.0, 3.0)
    assert bootstrap_ci([2.0, 2.0, 2.0], n_resamples=NR) == (2.0, 2.0)
    assert bootstrap_ci([2.0, np.nan], n_resamples=NR) == (2.0, 2.0)
    assert all(math.isnan(x) for x in bootstrap_ci([np.nan, np.nan], n_resamples=NR))
    # reproducible
    assert bootstrap_ci(np.arange(10.0), n_resamples=NR) == bootstrap_ci(np.arange(10.0), n_resamples=NR)
    # all-NaN iteration in a band does not crash
    ev[:, 2, :] = np.nan
    b = top_half_band(ev, ev, n_resamples=NR)
    assert math.isnan(b.center[2]) and b.n[2] == 0


def test_final_window_and_first_reach() -> None:
    assert final_window(60) == slice(54, 60)
    assert final_window(3) == slice(2, 3)
    assert first_reach(np.array([0, 99, 100, 50.0]), 100.0) == 2
    assert first_reach(np.array([0, 99.0]), 100.0) is None
    assert first_reach(np.array([0, 120.0]), 100.0, np.array([5, 6])) == 6


def test_beats_rule() -> None:
    a_ci, b = vs("a", 200, 190, 210, None), vs("b", 100, 90, 110, None)
    assert beats(a_ci, b) and not beats(b, a_ci)
    overlap_fast = vs("a", 105, 95, 115, 3)
    assert beats(overlap_fast, vs("b", 100, 90, 110, None))  # reaches, b never, final mean >=
    assert beats(overlap_fast, vs("b", 100, 90, 110, 8))  # 5 iterations earlier
    assert not beats(overlap_fast, vs("b", 100, 90, 110, 7))  # only 4 earlier
    assert not beats(vs("a", 95, 85, 105, 3), vs("b", 100, 90, 110, None))  # faster but ends lower


# ------------------------------------------------------------------------------------------- io
def test_load_run_and_errors(tmp_path: Path) -> None:
    fig = fig1_folder(tmp_path)
    run = load_run(fig / "pbt")
    assert run.shape == (2, 30, 8) and run.name == "pbt" and run.schedule == "pbt"
    assert math.isnan(run.grid("train_return")[0, 0, 0])
    assert np.isnan(run.grid("eval_success")).all()
    assert [p.name for p in expand_run_dirs(fig)] == ["no-assist", "pbt"]
    assert len(expand_run_dirs([fig, fig / "pbt"])) == 2  # duplicates removed

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="neither a run folder"):
        expand_run_dirs(empty)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        expand_run_dirs(tmp_path / "nope")
    half = tmp_path / "half"
    half.mkdir()
    (half / "config.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match=r"half.*missing results\.csv"):
        load_run(half)
    (half / "results.csv").write_text("repeat,iteration,member\n0,0,0\n")
    with pytest.raises(ValueError, match="missing column"):
        load_run(half)


# ---------------------------------------------------------------------------------------- plots
def test_plot_runs_fig1_and_fetch(tmp_path: Path) -> None:
    out = tmp_path / "out"
    paths = plot_runs([fig1_folder(tmp_path), fetch_folder(tmp_path)], out, n_resamples=NR)
    names = sorted(p.name for p in paths)
    assert names == sorted([
        "fig1_eval_return.png", "fig1_train_return.png", "fig1_alpha.png",
        "fig5_eval_return.png", "fig5_train_return.png", "fig5_eval_success.png", "fig5_alpha.png",
    ])
    for p in paths:
        assert p.parent == out and p.stat().st_size > 1000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_preset_without_a_caption_of_its_own_is_titled_by_its_preset() -> None:
    from assistrl.analysis.plots import EXTENSION_FIGURES, PAPER_FIGURES, _fig_title
    from assistrl.reproduce import available_presets, load_preset

    for name in available_presets():
        own = PAPER_FIGURES.get(name) or EXTENSION_FIGURES.get(name)
        assert _fig_title(name) == (own or load_preset(name)["title"]), name
    assert _fig_title("her-push-evidence").endswith("(PBT selection on evidence)")
    assert _fig_title("my-runs") == "my-runs"  # a folder that is no preset keeps its label


def test_plot_runs_grouped_fig3_fig4(tmp_path: Path) -> None:
    paths = plot_runs([fig3_folder(tmp_path), fig4_folder(tmp_path)], tmp_path / "out", n_resamples=NR)
    assert sorted(p.name for p in paths) == sorted([
        "fig3_step_eval_return_by_alpha.png", "fig3_step_train_return_by_alpha.png",
        "fig4_constant_eval_return_by_alpha.png", "fig4_constant_train_return_by_alpha.png",
    ])
    assert all(p.stat().st_size > 1000 for p in paths)


# --------------------------------------------------------------------------------------- report
def test_write_report_embeds_plots_and_claims(tmp_path: Path) -> None:
    dirs = [fig1_folder(tmp_path), fig4_folder(tmp_path)]
    report = write_report(dirs, tmp_path / "report", n_resamples=NR, command="pytest")
    assert report.name == "REPORT.md"
    text = report.read_text()
    pngs = sorted(report.parent.glob("*.png"))
    assert len(pngs) == 5
    for p in pngs:
        assert f"]({p.name})" in text
    assert "| # | claim (paper) | figure | measured | verdict |" in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and line.split("|")[1].strip().isdigit()]
    # the rows of the claims checked on fig1 and fig4; the others are named, their figures being absent
    assert [r.split("|")[1].strip() for r in rows] == ["1", "2", "4"]
    verdicts = {int(r.split("|")[1]): r.split("|")[5].strip().strip("*") for r in rows}
    assert verdicts[1] == HELD and verdicts[2] == HELD and verdicts[4] == HELD
    assert "claims 3 (fig2), 5 (fig3), 6 and 8 (fig5), 7 (fig6)." in text
    assert "123 s wall time" in text and "LunarLander-v3" in text and "fig1: no-assist, pbt" in text
    assert "Top half" in text and "A beats B" in text


def test_evaluate_claims_from_run_folders(tmp_path: Path) -> None:
    runs = load_runs([fig1_folder(tmp_path / "a"), fig3_folder(tmp_path / "a"), fetch_folder(tmp_path / "a"),
                      fetch_folder(tmp_path / "a", "fig6", "ddpg")])
    by_n = {c.number: c for c in evaluate_claims(runs, n_resamples=NR)}
    assert by_n[1].verdict == HELD
    assert by_n[2].verdict == HELD
    assert by_n[3].verdict == NOT_RUN and by_n[4].verdict == NOT_RUN
    assert by_n[5].verdict == HELD, by_n[5].details
    assert by_n[6].verdict == HELD and by_n[7].verdict == HELD and by_n[8].verdict == HELD, by_n[8].measured
    # swap the roles: no-assist learns faster -> claim 1 not held
    slow = load_runs(fig1_folder(tmp_path / "b", pbt_rate=5.0, none_rate=40.0))
    assert {c.number: c for c in evaluate_claims(slow, n_resamples=NR)}[1].verdict == NOT_HELD
    # fig4 where the tiny alpha does not help -> claim 4 not held, sub-part (c) named
    runs = load_runs(fig4_folder(tmp_path / "c", tiny_helps=False))
    c4 = {c.number: c for c in evaluate_claims(runs, n_resamples=NR)}[4]
    assert c4.verdict == NOT_HELD and "failed: (c)" in c4.measured


def test_summarize_variant_fetch_uses_success(tmp_path: Path) -> None:
    s = summarize_variant(load_run(fetch_folder(tmp_path) / "pbt"), n_resamples=NR)
    assert s.speed_metric == "eval_success" and s.threshold == 0.5 and s.reach is not None and 8 <= s.reach <= 12
    assert s.final_success is not None and s.final_success.mean > 0.6


# ------------------------------------------------------------------------------- pure verdicts
def test_claim_1_verdicts() -> None:
    assert claim_1(vs("pbt", 200, 190, 210, 5), vs("no-assist", 0, -10, 10, None)).verdict == HELD
    assert claim_1(vs("pbt", 0, -10, 10, None), vs("no-assist", 200, 190, 210, 5)).verdict == NOT_HELD
    assert claim_1(None, vs("no-assist", 0, -10, 10, None)).verdict == NOT_RUN


def test_claim_2_verdicts() -> None:
    its = np.arange(30)
    shaped = np.where(its < 5, 1e-3, np.where(its <= 20, 3e-2, 1e-3))
    assert claim_2(shaped, its).verdict == HELD
    assert claim_2(np.full(30, 1e-2), its).verdict == NOT_HELD
    assert claim_2(np.full(15, 1e-2)).verdict == NOT_RUN
    assert claim_2(None).verdict == NOT_RUN


def test_claim_3_verdicts() -> None:
    na, pna, pbt = vs("no-assist", 0, -10, 10, None), vs("pbt-no-assist", 100, 90, 110, 12), vs("pbt", 150, 140, 160, 5)
    assert claim_3(pna, na, pbt).verdict == HELD
    c = claim_3(pna, na, vs("pbt", 100, 90, 110, 11))  # pbt no better than pbt-no-assist
    assert c.verdict == NOT_HELD and "does not beat" in c.measured
    assert claim_3(vs("pbt-no-assist", 0, -10, 10, None), na, pbt).verdict == NOT_HELD
    assert claim_3(pna, None, pbt).verdict == NOT_RUN
    assert claim_3(None, na, pbt).verdict == NOT_RUN


def gf(alpha: float, ev: float, tr: float) -> GroupFinal:
    return GroupFinal(alpha, FinalStat(ev, ev - 5, ev + 5), FinalStat(tr, tr - 5, tr + 5))


def test_claim_4_verdicts() -> None:
    good = {0.0: gf(0, 100, 100), 1e-4: gf(1e-4, 120, 120), 0.1: gf(0.1, -50, 200), 1.0: gf(1.0, -100, 150)}
    assert claim_4(good).verdict == HELD
    bad_b = {**good, 1.0: gf(1.0, -100, 250)}  # alpha 1 trains better than 0.1
    c = claim_4(bad_b)
    assert c.verdict == NOT_HELD and "failed: (b)" in c.measured
    bad_a = {**good, 0.1: gf(0.1, 150, 200)}  # transfers well and beats alpha 0
    assert "(a)" in claim_4(bad_a).measured.split("failed:")[1]
    missing = {k: v for k, v in good.items() if k != 1e-4}
    assert claim_4(missing).verdict == NOT_RUN
    assert claim_4(None).verdict == NOT_RUN


def test_claim_5_verdicts() -> None:
    groups = {0.0: StepGroup(0.0, 50, 50, 60), 1e-3: StepGroup(1e-3, 60, 55, 40), 0.1: StepGroup(0.1, 200, -100, -150)}
    assert claim_5(groups, 30).verdict == HELD
    assert claim_5({**groups, 0.1: StepGroup(0.1, 200, 180, 190)}, 30).verdict == NOT_HELD
    assert claim_5({**groups, 1e-3: StepGroup(1e-3, 60, 55, -100)}, 30).verdict == NOT_HELD
    assert claim_5({0.0: groups[0.0]}, 30).verdict == NOT_RUN


def test_claim_4_and_5_parts_carry_their_own_verdicts() -> None:
    good = {0.0: gf(0, 100, 100), 1e-4: gf(1e-4, 120, 120), 0.1: gf(0.1, -50, 200), 1.0: gf(1.0, -100, 250)}
    c = claim_4(good)
    assert [(p.name, p.verdict) for p in c.parts] == [("(a)", HELD), ("(b)", NOT_HELD), ("(c)", HELD)]
    assert "alpha 1 250.0 [245.0, 255.0] vs alpha 0.1 200.0 [195.0, 205.0]" in c.parts[1].numbers
    groups = {0.0: StepGroup(0.0, 50, 50, 60), 0.1: StepGroup(0.1, 200, 180, 190)}  # 0.1 does not collapse
    c5 = claim_5(groups, 30)
    assert c5.verdict == NOT_HELD and [(p.name, p.verdict) for p in c5.parts] == [("(i)", NOT_HELD), ("(ii)", HELD)]


def test_select_repeats_keeps_only_those_repeats(tmp_path: Path) -> None:
    run = load_run(fig4_folder(tmp_path) / "constant")  # 2 repeats
    one = run.select_repeats([1])
    assert one.shape == (1, run.shape[1], run.shape[2]) and one.config["repeats"] == 1
    np.testing.assert_array_equal(one.grid("eval_return")[0], run.grid("eval_return")[1])
    with pytest.raises(ValueError, match=r"repeat\(s\) \[5\] not in the run \(it has \[0, 1\]\)"):
        run.select_repeats([0, 5])


def test_readings_section_puts_each_reading_in_a_column(tmp_path: Path) -> None:
    fig4_folder(tmp_path)  # 2 repeats, seed 0: alpha 1 trains worse than 0.1, (b) held
    assert readings_section(group_by_figure(load_runs(tmp_path / "fig4"))) == []  # no ablation, no section

    def ev(t: int, m: int, r: int) -> float:
        return -150.0 if constant_alpha(t, m, r) >= 0.1 else -200 + 15.0 * t

    def tr(t: int, m: int, r: int) -> float:  # this reading: alpha 1 trains best, (b) not held
        return {0.1: 100.0, 1.0: 250.0}.get(constant_alpha(t, m, r), ev(t, m, r))

    write_run(tmp_path / "fig4-impulse" / "constant", name="constant", figure="fig4-impulse", schedule="constant",
              eval_fn=ev, train_fn=tr, alpha_fn=constant_alpha, members=10, repeats=1)
    runs = load_runs([tmp_path / "fig4", tmp_path / "fig4-impulse"])
    lines = readings_section(group_by_figure(runs), n_resamples=NR)
    assert lines[0] == f"## {READINGS_SECTION}"
    header = next(line for line in lines if line.startswith("| part |"))
    assert header == ("| part | transient (default): fig4, 2 repeats | transient (default): fig4, repeat 0 only "
                      "(the ablations' seeds) | impulse: fig4-impulse, 1 repeat |")
    row_b = next(line for line in lines if line.startswith("| 4 (b)"))
    assert [c.split(":")[0].strip() for c in row_b.split(" | ")[1:]] == ["**held**", "**held**", "**not held**"]
    last = next(line for line in lines if line.startswith("| claim 4:"))
    assert "**not held** (2 of 3 parts held)" in last and last.count("**held** (3 of 3 parts held)") == 2
    # the same cells as the claims table's rows
    claims = [c for c in evaluate_claims(runs, n_resamples=NR) if c.number == 4]
    assert [c.figures for c in claims] == ["fig4", "fig4-impulse"] and claims[1].verdict == NOT_HELD
    # a different seed: no paired column
    cfg = tmp_path / "fig4-impulse" / "constant" / "config.json"
    cfg.write_text(json.dumps({**json.loads(cfg.read_text()), "seed": 7}))
    lines = readings_section(group_by_figure(load_runs([tmp_path / "fig4", tmp_path / "fig4-impulse"])), n_resamples=NR)
    assert "only (the ablations' seeds)" not in "\n".join(lines)


def test_reading_rule_counts_five_sub_parts_with_the_default_on_the_ablations_seeds(tmp_path: Path) -> None:
    fig4_folder(tmp_path, tiny_helps=False)  # default: (c) fails on both repeats -> 2 of 3
    fig3_folder(tmp_path)  # claim 5 held: 2 of 2
    fig4_folder(tmp_path, figure="fig4-plain", repeats=1)  # 3 of 3
    fig3_folder(tmp_path, figure="fig3-plain")  # 2 of 2
    fig4_folder(tmp_path, figure="fig4-impulse", tiny_helps=False, repeats=1)  # 2 of 3
    fig3_folder(tmp_path, figure="fig3-impulse", collapse=False)  # alpha >= 0.1 does not collapse: 1 of 2
    runs = group_by_figure(load_runs([tmp_path / f for f in ("fig4", "fig3", "fig4-plain", "fig3-plain",
                                                              "fig4-impulse", "fig3-impulse")]))
    tallies = {t.reading: t for t in reading_rule(runs, n_resamples=NR)}
    assert list(tallies)[0] == "" and set(tallies) == {"", "plain", "impulse"}
    assert (tallies[""].claim4, tallies[""].claim5, tallies[""].better) == (2, 2, False)
    assert (tallies["plain"].total, tallies["plain"].better) == (5, True)
    assert (tallies["impulse"].total, tallies["impulse"].better) == (3, False)
    conclusion = rule_conclusion(list(tallies.values()))
    assert conclusion.startswith("step 3 is due") and "`assistrl reproduce fig1-plain --budget paper`" in conclusion
    assert "fig1-impulse" not in conclusion
    lines = readings_section(runs, n_resamples=NR)
    assert "| transient without clamp compensation (plain) | 3 of 3 | 2 of 2 | 5 of 5 | yes | not run |" in lines
    # without fig3-impulse the rule cannot decide, and says which run is missing
    runs.pop("fig3-impulse")
    assert rule_conclusion(reading_rule(runs, n_resamples=NR)).endswith("not among the inputs: fig3-impulse")
    assert reading_rule(group_by_figure(load_runs(tmp_path / "fig4")), n_resamples=NR) == []  # no ablation: no rule


def test_rule_conclusion_follows_the_fixed_rule() -> None:
    default = ReadingTally("", "transient (default)", 2, 2, False)
    tie = ReadingTally("plain", "plain", 2, 2, False)
    assert rule_conclusion([default, tie]).startswith(
        "the default reading stays: no other reading holds more than its 4")
    better = ReadingTally("impulse", "impulse", 3, 2, True)
    assert rule_conclusion([default, tie, better]).startswith("step 3 is due: impulse holds 5")
    failed = ReadingTally("impulse", "impulse", 3, 2, True, fig1=False, fig1_pbt_final=250.0)
    assert rule_conclusion([default, failed]).startswith("the default reading stays: impulse held more sub-parts")
    a = ReadingTally("plain", "plain", 3, 2, True, fig1=True, fig1_pbt_final=200.0)
    b = ReadingTally("impulse", "impulse", 3, 2, True, fig1=True, fig1_pbt_final=250.0)
    assert rule_conclusion([default, a, b]).startswith("the default should change to impulse")  # tie-break: PBT final
    c = ReadingTally("impulse", "impulse", 2, 2, True, fig1=True, fig1_pbt_final=300.0)
    assert rule_conclusion([ReadingTally("", "d", 1, 2, False), a, c]).startswith("the default should change to plain")


def test_fig1_ablation_gets_claims_1_and_2_in_rows_and_a_column_of_its_own(tmp_path: Path) -> None:
    fig1_folder(tmp_path)  # 2 repeats, claim 1 held
    abl = tmp_path / "fig1-plain"
    write_run(abl / "pbt", name="pbt", figure="fig1-plain", eval_fn=learner(5.0), alpha_fn=pbt_alpha, iterations=30,
              repeats=1)
    write_run(abl / "no-assist", name="no-assist", figure="fig1-plain", eval_fn=learner(5.0), schedule="none",
              iterations=30, repeats=1, seed=1)
    runs = load_runs([tmp_path / "fig1", abl])
    claims = evaluate_claims(runs, n_resamples=NR)
    assert [(c.number, c.figures) for c in claims[:4]] == [(1, "fig1"), (1, "fig1-plain"), (2, "fig1"),
                                                           (2, "fig1-plain")]
    assert claims[0].verdict == HELD and claims[1].verdict == NOT_HELD  # pbt learns no faster under this reading
    lines = readings_section(group_by_figure(runs), n_resamples=NR)
    header = next(line for line in lines if line.startswith("| part |"))
    # fig1's two arms have different seeds (0 and 1), so there is no paired column
    assert header == ("| part | transient (default): fig1, 2 repeats | "
                      "transient without clamp compensation (plain): fig1-plain, 1 repeat |")
    row1 = next(line for line in lines if line.startswith("| claim 1:"))
    assert [c.split(":")[0].strip() for c in row1.split(" | ")[1:]] == ["**held**", "**not held**"]
    assert any(line.startswith("| claim 2:") for line in lines)
    # the report's tally counts the paper's rows and the ablation rows apart
    text = write_report([tmp_path / "fig1", abl], tmp_path / "REPORT.md", make_plots=False, n_resamples=NR).read_text()
    abl_rows = [c for c in claims if c.figures == "fig1-plain"]
    held = sum(c.verdict == HELD for c in abl_rows)
    assert (f"Ablation rows (another reading of the assist): {held} held, {len(abl_rows) - held} not held, "
            "0 not run.") in text
    paper_held = sum(c.verdict == HELD for c in claims if c.figures != "fig1-plain")
    assert f"{paper_held} held, " in text.split("## Claims")[1][:40]


def test_claim_6_7_8_verdicts() -> None:
    pbt = vs("pbt", -10, -12, -8, 30, "eval_success", 0.5)
    none = vs("no-assist", -50, -50, -50, None, "eval_success", 0.5)
    assert claim_6(pbt, none).verdict == HELD
    assert claim_6(vs("pbt", -10, -12, -8, 70, "eval_success", 0.5), none).verdict == NOT_HELD  # too slow
    # the baseline learns too
    assert claim_6(pbt, vs("no-assist", -10, -12, -8, 40, "eval_success", 0.5)).verdict == NOT_HELD
    assert claim_6(None, none).verdict == NOT_RUN
    assert claim_7(pbt, None).verdict == HELD and claim_7(none, pbt).verdict == NOT_HELD
    assert claim_7(None, none).verdict == NOT_RUN
    its = np.arange(30)
    success = np.clip((its - 10) / 10, 0, 1)
    alpha = np.where(its < 5, 0.01, np.where(its < 16, 1.0, 0.05))
    assert claim_8(alpha, success, its).verdict == HELD
    assert claim_8(np.full(30, 0.5), success, its).verdict == NOT_HELD
    assert claim_8(alpha, np.zeros(30), its).verdict == NOT_HELD
    assert claim_8(None, None).verdict == NOT_RUN
    # rule v2 reads the population mean: a population whose mean never reaches the onset cannot hold,
    # however well its top half does by selection
    v2 = claim_8(alpha, np.full(30, 0.05), its, rule="v2", baseline=0.05)
    assert v2.verdict == NOT_HELD and "population-mean" in v2.figures and "iteration 0: 0.05" in v2.measured
    assert claim_8(alpha, success, its, rule="v2", figure="fig6").figures.startswith("fig6 (rule v2")


def test_report_names_each_variants_trainer_commit_and_warns_when_they_differ(tmp_path: Path) -> None:
    fig1 = fig1_folder(tmp_path)
    fig4 = fig4_folder(tmp_path)
    a, b = "a" * 40, "b" * 40
    (fig1 / "figure.json").write_text(json.dumps({"figure": "fig1", "variants": {
        "pbt": {"commits": [a]}, "no-assist": {"commits": [a]}}}))
    text = write_report([fig1], tmp_path / "one.md", make_plots=False, n_resamples=NR).read_text()
    assert "- fig1: pbt aaaaaaa; no-assist aaaaaaa" in text or "- fig1: no-assist aaaaaaa; pbt aaaaaaa" in text
    assert "different commits" not in text
    (fig4 / "figure.json").write_text(json.dumps({"figure": "fig4", "variants": {
        "constant": {"commits": [b + " (a note after the hash)"]}}}))
    text = write_report([fig1, fig4], tmp_path / "two.md", make_plots=False, n_resamples=NR).read_text()
    assert "- fig4: constant bbbbbbb" in text
    assert "These figures come from 2 different commits" in text


def test_report_gives_each_figures_note_on_how_its_runs_were_made(tmp_path: Path) -> None:
    """figure.json's ``note`` (the load on the machine, a copy, a run stopped on purpose) is in the report,
    once per figure; a figure without one adds no line."""
    fig1 = fig1_folder(tmp_path)
    fig4 = fig4_folder(tmp_path)
    note = "pbt ran beside the test suite, so its time is an upper bound"
    (fig1 / "figure.json").write_text(json.dumps({"figure": "fig1", "note": note}))
    text = write_report([fig1, fig4], tmp_path / "r.md", make_plots=False, n_resamples=NR).read_text()
    assert text.count(f"- fig1: {note}") == 1
    assert "How the runs were made (figure.json's note):" in text and "- fig4: " not in text.split("note):")[1]
    (fig1 / "figure.json").write_text(json.dumps({"figure": "fig1", "note": "two\n  lines"}))
    assert "- fig1: two lines\n" in write_report([fig1], tmp_path / "t.md", make_plots=False,
                                                n_resamples=NR).read_text()
    (fig1 / "figure.json").write_text(json.dumps({"figure": "fig1"}))
    assert "How the runs were made" not in write_report([fig1], tmp_path / "s.md", make_plots=False,
                                                         n_resamples=NR).read_text()
