"""`assistrl reproduce`: every preset (the paper's figures and their ablations) resolves and runs at a
tiny budget; figures, report, render."""

from __future__ import annotations

import json
import shutil
import sys

import pandas as pd
import pytest

from assistrl.cli import main
from assistrl.reproduce import (
    ABLATIONS,
    FIGURES,
    _spec_key,
    available_figures,
    available_presets,
    load_preset,
    preset_configs,
    reproduce,
)

# below the quick budget: the smallest run that still exercises every variant's code path
TINY = {"iterations": 3, "steps_per_iteration": 64, "eval_episodes": 1, "num_workers": 0, "repeats": 1,
        "ppo": {"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}}
#: presets whose tiny run takes over about 5 s on 2 cores (FetchReach, DDPG, two arms): the slow tier
SLOW_PRESETS = {"adaptive", "adaptive-fetch", "fig1", "fig1-impulse", "fig1-plain", "fig2", "fig3-impulse",
                "fig3-plain", "fig4", "fig5", "fig6", "push", "push-force", "her-reach", "her-push", "mountaincar",
                "fig1-evidence", "push-evidence", "her-push-evidence", "fig5-evidence", "her-pick",
                "mountaincar-discrete", "fig1-evidence2", "her-push-guide", "her-pick-guide", "push-guide"}
#: presets whose paper budget is not 60 iterations: her-reach is 20 iterations of 1,000 steps
PAPER_ITERATIONS = {"her-reach": 20}


@pytest.mark.parametrize("figure", available_presets())
@pytest.mark.parametrize("budget", ["quick", "paper"])
def test_every_preset_resolves(figure, budget):
    configs = preset_configs(figure, budget)
    assert configs and all(c.figure == figure for c in configs)
    if budget == "paper":
        iterations = PAPER_ITERATIONS.get(figure, 60)
        assert all(c.population == 16 and c.iterations == iterations and c.eval_episodes == 10 for c in configs)


def test_paper_budget_matches_the_paper():
    fig1 = {c.name: c for c in preset_configs("fig1", "paper")}
    assert set(fig1) == {"pbt", "no-assist"}
    assert fig1["pbt"].repeats == 3 and fig1["pbt"].steps_per_iteration == 4000
    assert fig1["pbt"].pbt.init_low == 1e-5 and fig1["pbt"].pbt.low == 1e-4 and fig1["pbt"].pbt.high == 1.0
    fig3 = preset_configs("fig3", "paper")[0]
    assert fig3.alpha == [0.0, 1e-4, 1e-3, 1e-2, 0.1, 1.0] and fig3.step_until == 30
    fig5 = {c.name: c for c in preset_configs("fig5", "paper")}
    assert fig5["pbt"].pbt.high == 10.0 and fig5["pbt"].env == "FetchReach-v4"


#: the evidence reruns whose tiny run the tests leave to fig1-evidence: each is its base preset but for the PBT
#: arm's rule (test_an_evidence_rerun_is_its_preset_but_for_the_rule), so one tiny run covers the route
TINY_COVERED = {"push-evidence", "her-push-evidence", "fig5-evidence", "her-push-evidence2"}


@pytest.mark.parametrize("figure", [pytest.param(f, marks=pytest.mark.slow) if f in SLOW_PRESETS else f
                                    for f in available_presets() if f not in TINY_COVERED])
def test_every_preset_runs_at_a_tiny_budget(figure, tmp_path):
    overrides = dict(TINY)
    algo = preset_configs(figure, "quick")[0].algo
    if algo != "ppo":
        overrides.pop("ppo")
        overrides[algo] = {"num_envs": 2, "learning_starts": 32, "batch_size": 16, "hidden_sizes": [16]}
    if any(c.env.startswith(("LunarLander", "MountainCar")) for c in preset_configs(figure, "quick")):
        overrides["env_kwargs"] = {"max_episode_steps": 100}
    if any(c.selects_on_evidence for c in preset_configs(figure, "quick")):
        overrides["eval_episodes"] = 4  # the evidence rule ranks on 2 episodes and tests on 2
    folder = reproduce(figure, "quick", tmp_path, progress=False, overrides=overrides)
    meta = json.loads((folder / "figure.json").read_text())
    assert meta["budget"] == "quick" and set(meta["variants"]) == {c.name for c in preset_configs(figure, "quick")}
    # every trained variant records the code version (git commit) that produced it, a PBT variant its rule
    assert all(v["commits"] and v["commits"][0] for v in meta["variants"].values())
    for c in preset_configs(figure, "quick"):
        assert meta["variants"][c.name].get("pbt_selection") == c.selection_rule
    assert (folder / "REPORT.md").is_file()
    assert list(folder.glob("*.png"))
    if figure in ("push", "her-push", "her-pick"):  # the staged assist's stage at the episodes' ends, and its plot
        stage = pd.read_csv(folder / "pbt" / "metrics.csv")["assist_stage"]
        assert stage.notna().any() and stage.dropna().between(0, 3).all()
        assert (folder / f"{figure}_assist_stage.png").is_file()
    if figure == "push-force":  # the force reading has no stages; the no-assist arm's gripper is still tracked
        assert "assist_stage" not in pd.read_csv(folder / "pbt" / "metrics.csv").columns
        assert pd.read_csv(folder / "no-assist" / "metrics.csv")["assist_stage"].notna().any()
        assert (folder / f"{figure}_assist_stage.png").is_file()
    # a second call finds everything finished and only redraws
    again = reproduce(figure, "quick", tmp_path, progress=False, overrides=overrides)
    assert json.loads((again / "figure.json").read_text())["variants"] == meta["variants"]
    # a figure.json that lacks a PBT variant's rule gets it back from the finished run's spec
    pbt = [c for c in preset_configs(figure, "quick") if c.selection_rule is not None]
    if pbt:
        stripped = json.loads((folder / "figure.json").read_text())
        for c in pbt:
            del stripped["variants"][c.name]["pbt_selection"]
        (folder / "figure.json").write_text(json.dumps(stripped))
        reproduce(figure, "quick", tmp_path, progress=False, overrides=overrides, plots=False)
        assert json.loads((folder / "figure.json").read_text())["variants"] == meta["variants"]


def test_a_call_that_only_redraws_keeps_the_record_of_the_call_that_trained(tmp_path, monkeypatch):
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    monkeypatch.setattr(sys, "argv", ["assistrl", "reproduce", "fig1", "--shards", "2"])
    folder = reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    meta = json.loads((folder / "figure.json").read_text())
    assert meta["command"] == "assistrl reproduce fig1 --shards 2"
    meta["note"] = "trained beside a test run"
    (folder / "figure.json").write_text(json.dumps(meta))
    monkeypatch.setattr(sys, "argv", ["assistrl", "reproduce", "fig1"])
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    again = json.loads((folder / "figure.json").read_text())
    assert again == meta  # the command, the machine and the note of the call that made the numbers


def test_a_variant_already_run_by_another_figure_is_reused(tmp_path):
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    reproduce("fig2", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    meta = json.loads((tmp_path / "fig2" / "figure.json").read_text())
    # recorded relative to the figure folder, so it names no path of this machine
    assert meta["variants"]["pbt"]["reused_from"] == "../fig1/pbt"
    fig1 = json.loads((tmp_path / "fig1" / "figure.json").read_text())
    assert meta["variants"]["pbt"]["commits"] == fig1["variants"]["pbt"]["commits"]
    fig1_rows = (tmp_path / "fig1" / "pbt" / "results.csv").read_text()
    assert (tmp_path / "fig2" / "pbt" / "results.csv").read_text() == fig1_rows


@pytest.mark.parametrize("budget", ["quick", "paper"])
def test_push_force_differs_from_push_in_the_pbt_arms_reading_only(budget):
    """B1's ablation: the no-assist arm is push's own spec (so a finished push's arm is reused, not
    trained again), and the PBT arm differs from push's in env_kwargs.mode alone."""
    push = {c.name: json.loads(_spec_key(c)) for c in preset_configs("push", budget)}
    force = {c.name: json.loads(_spec_key(c)) for c in preset_configs("push-force", budget)}
    assert set(force) == set(push) == {"pbt", "no-assist"}
    assert force["no-assist"] == push["no-assist"]
    assert force["pbt"].pop("env_kwargs") == {"mode": "force"} and push["pbt"].pop("env_kwargs") == {}
    assert force["pbt"] == push["pbt"]


def test_a_result_folder_without_its_checkpoints_is_finished_and_reused(tmp_path):
    """A fresh clone of the repository has the committed tables but none of the git-ignored ``*.pt``
    files: its finished variants are reported and reused, never retrained."""
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    for pt in (tmp_path / "fig1").glob("*/*.pt"):
        pt.unlink()
    before = {p: p.read_bytes() for p in (tmp_path / "fig1").glob("*/*.csv")}
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    assert {p: p.read_bytes() for p in before} == before
    reproduce("fig2", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    meta = json.loads((tmp_path / "fig2" / "figure.json").read_text())
    assert meta["variants"]["pbt"]["reused_from"].endswith("fig1/pbt")
    assert not (tmp_path / "fig2" / "pbt" / "checkpoint.pt").exists()


@pytest.mark.slow
def test_a_refused_resume_changes_no_file_of_the_figure(tmp_path):
    """A variant whose tables stop short and whose checkpoints are gone (a committed cost measurement)
    cannot resume: the call says so in one line, and figure.json and the folder stay byte for byte."""
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False, variants_only=["pbt"])
    run_dir = tmp_path / "fig1" / "pbt"
    for pt in run_dir.glob("*.pt"):
        pt.unlink()
    header, *rows = (run_dir / "results.csv").read_text().splitlines(keepends=True)
    at = header.split(",").index("iteration")
    (run_dir / "results.csv").write_text(header + "".join(r for r in rows if r.split(",")[at] == "0"))
    # another process's pid in the run's lock, and a figure.json in a form no rewrite gives back: any write
    # shows, however fast the machine (a rewrite with the same rounded times would not)
    (run_dir / ".lock").write_text("4242\n")
    meta_path = tmp_path / "fig1" / "figure.json"
    meta_path.write_text(json.dumps(json.loads(meta_path.read_text())))
    before = {p: p.read_bytes() for p in (tmp_path / "fig1").rglob("*") if p.is_file()}
    with pytest.raises(FileNotFoundError, match="checkpoint.pt is missing"):
        reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False,
                  variants_only=["pbt"])
    assert {p: p.read_bytes() for p in (tmp_path / "fig1").rglob("*") if p.is_file()} == before


def test_a_run_stopped_before_its_final_checkpoint_is_not_finished(tmp_path):
    from assistrl.reproduce import _finished

    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False, variants_only=["pbt"])
    run_dir = tmp_path / "fig1" / "pbt"
    cfg = {c.name: c for c in preset_configs("fig1", "quick", overrides)}["pbt"]
    assert _finished(run_dir, cfg)
    (run_dir / "final_repeat0.pt").rename(run_dir / "checkpoint.pt")
    assert not _finished(run_dir, cfg)


def test_unknown_figure_and_budget_are_refused(capsys):
    assert main(["reproduce", "fig9"]) == 2
    assert "unknown figure 'fig9'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="budget"):
        preset_configs("fig1", "huge")


@pytest.mark.slow
def test_render_writes_a_gif_of_the_best_member(tmp_path):
    from assistrl.driver.experiment import run
    from assistrl.render import render_run
    from assistrl.spec.config import ExperimentConfig

    cfg = ExperimentConfig.from_dict({**TINY, "population": 2, "env_kwargs": {"max_episode_steps": 60},
                                      "schedule": "none"})
    out = run(cfg, tmp_path / "run", progress=False)
    path, ret = render_run(out, tmp_path / "ep.gif")
    assert path.stat().st_size > 1000 and path.read_bytes()[:3] == b"GIF"
    assert isinstance(ret, float)


def test_a_resumed_variant_reports_its_checkpointed_training_time(tmp_path):
    from assistrl.driver.experiment import run
    from assistrl.run.tables import read_results_rows

    overrides = {**TINY, "iterations": 3, "env_kwargs": {"max_episode_steps": 100}}
    cfg = {c.name: c for c in preset_configs("fig1", "quick", overrides)}["pbt"]
    run(cfg, tmp_path / "fig1" / "pbt", progress=False, stop_after=1)  # interrupted after 1 of 3 iterations
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    meta = json.loads((tmp_path / "fig1" / "figure.json").read_text())
    rows = read_results_rows(tmp_path / "fig1" / "pbt")
    assert len(rows) == 3 * cfg.population
    total = max(float(r["wall_time_s"]) for r in rows)
    assert meta["variants"]["pbt"]["train_time_s"] == pytest.approx(total, abs=0.1)
    assert meta["train_time_s"] == pytest.approx(sum(v["train_time_s"] for v in meta["variants"].values()), abs=0.2)


def test_an_interrupted_reproduce_records_the_commit_that_trained_its_iterations(tmp_path, monkeypatch):
    """A reproduce stopped by SIGTERM mid-variant keeps in figure.json which code made the rows it left."""
    import assistrl.driver.experiment as experiment
    import assistrl.reproduce as rep

    overrides = {**TINY, "iterations": 3, "env_kwargs": {"max_episode_steps": 100}}
    real_run = experiment.run

    def stopped_run(cfg, out, **kw):
        real_run(cfg, out, stop_after=1, **kw)
        raise KeyboardInterrupt  # what SIGTERM becomes in the CLI

    monkeypatch.setattr(rep, "run", stopped_run)
    monkeypatch.setattr(rep, "code_version", lambda: "commit-a")
    with pytest.raises(KeyboardInterrupt):
        reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False, variants_only=["pbt"])
    meta = json.loads((tmp_path / "fig1" / "figure.json").read_text())
    assert meta["variants"]["pbt"]["commits"] == ["commit-a"]
    monkeypatch.setattr(rep, "run", real_run)
    monkeypatch.setattr(rep, "code_version", lambda: "commit-b")
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False, variants_only=["pbt"])
    meta = json.loads((tmp_path / "fig1" / "figure.json").read_text())
    assert meta["variants"]["pbt"]["commits"] == ["commit-a", "commit-b"]


def test_a_variant_folder_of_another_spec_is_not_skipped_or_resumed(tmp_path):
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    edited = {**overrides, "ppo": {**TINY["ppo"], "learning_rate": 1e-3}}  # as after editing a preset's copy
    with pytest.raises(ValueError, match=r"holds a run of a different spec \(differs in: ppo\)"):
        reproduce("fig1", "quick", tmp_path, progress=False, overrides=edited, plots=False)


# ------------------------------------------------------------------------ ablations of Figures 3-4
ABLATION_ENV_KWARGS = {"plain": {"clamp_compensation": False}, "impulse": {"mode": "impulse"}}


def test_ablation_presets_are_their_figure_with_another_reading_of_the_assist():
    assert set(ABLATIONS) <= set(available_presets()) and available_figures() == list(FIGURES)
    for name in ABLATIONS:
        base, reading = name.split("-")
        for budget in ("quick", "paper"):
            ours, theirs = preset_configs(name, budget), preset_configs(base, budget)
            assert [c.figure for c in ours] == [name] * len(ours)
            assert [c.env_kwargs for c in ours] == [ABLATION_ENV_KWARGS[reading]] * len(ours)
            # fig3.toml's [budget.quick] step_until is overridden by its variant's; the ablations' is not.
            # Each ablation runs 1 repeat; fig4 runs 3, whose first repeat has the ablations' seeds.
            assert [c.repeats for c in ours] == [1] * len(ours)
            assert all(c.seed == t.seed for c, t in zip(ours, theirs))
            skip = ("figure", "env_kwargs", "repeats") + (("step_until",) if budget == "quick" else ())
            a = [{k: v for k, v in c.to_dict().items() if k not in skip} for c in ours]
            b = [{k: v for k, v in c.to_dict().items() if k not in skip} for c in theirs]
            assert a == b
            if base == "fig3":  # the assist is switched off inside the run at both budgets
                assert all(c.schedule == "step" and 0 < c.step_until < c.iterations for c in ours)
        # the override's env_kwargs are merged into the preset's, not put in their place
        over = preset_configs(name, "quick", {"env_kwargs": {"max_episode_steps": 100}})[0].env_kwargs
        assert over == {**ABLATION_ENV_KWARGS[reading], "max_episode_steps": 100}


def test_an_ablation_gets_the_claim_of_its_figure_in_the_report(tmp_path):
    from assistrl.analysis import evaluate_claims, write_report
    from assistrl.analysis.io import base_figure, load_runs

    assert base_figure("fig3-impulse") == "fig3" and base_figure("fig3") == "fig3" and base_figure("runs") is None
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    for name in ("fig3-impulse", "fig4-plain"):
        extra = {"step_until": 1} if name.startswith("fig3") else {}  # a switch inside the 2 tiny iterations
        reproduce(name, "quick", tmp_path, progress=False, overrides={**overrides, **extra}, plots=False)
    report = write_report([tmp_path / "fig3-impulse", tmp_path / "fig4-plain"], tmp_path / "REPORT.md",
                          make_plots=False, n_resamples=50).read_text()
    claims = evaluate_claims(load_runs([tmp_path / "fig3-impulse", tmp_path / "fig4-plain"]), n_resamples=50)
    assert [(c.number, c.figures) for c in claims] == [
        (1, "fig1"), (2, "fig1"), (3, "fig2 (+fig1)"), (4, "fig4"), (4, "fig4-plain"), (5, "fig3"),
        (5, "fig3-impulse"), (6, "fig5"), (7, "fig6"), (8, "fig5 (rule v1: top-half onset)"),
        (8, "fig5 (rule v2: population-mean onset)")]
    by_fig = {c.figures: c for c in claims}
    assert by_fig["fig4"].verdict == "not run" and by_fig["fig3"].verdict == "not run"
    # the ablation rows are computed from the ablation's runs, with claim 4's sub-parts and claim 5's switch
    assert by_fig["fig4-plain"].measured.startswith("(a) ") and "absent" not in by_fig["fig4-plain"].measured
    assert by_fig["fig3-impulse"].measured.startswith("switch at iteration 1; alpha 0.1:")
    assert by_fig["fig3-impulse"].verdict in ("held", "not held")
    for c in (by_fig["fig4-plain"], by_fig["fig3-impulse"]):
        assert f"| {c.number} | {c.claim} | {c.figures} | {c.measured.replace('|', '/')} | **{c.verdict}** |" in report
        assert f"- Claim {c.number} on {c.figures} ({c.verdict}):" in report
    # a figure folder recognised by its name alone (no figure in config.json, no figure.json)
    bare = tmp_path / "bare" / "fig3-impulse"
    shutil.copytree(tmp_path / "fig3-impulse", bare)
    (bare / "figure.json").unlink()
    cfg = json.loads((bare / "step" / "config.json").read_text())
    del cfg["figure"]
    (bare / "step" / "config.json").write_text(json.dumps(cfg))
    again = {c.figures: c for c in evaluate_claims(load_runs([bare]), n_resamples=50)}
    assert again["fig3-impulse"].measured == by_fig["fig3-impulse"].measured


def test_an_ablation_folder_holding_another_reading_is_refused(tmp_path):
    from assistrl.driver.experiment import run
    from assistrl.run.tables import read_results_rows

    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    plain = preset_configs("fig3-plain", "quick", overrides)[0]
    # fig3-impulse/step holds an interrupted run of the fig3-plain spec (e.g. a folder renamed by hand)
    run(plain, tmp_path / "fig3-impulse" / "step", progress=False, stop_after=1)
    rows = read_results_rows(tmp_path / "fig3-impulse" / "step")
    with pytest.raises(ValueError,
                       match=r"fig3-impulse/step holds a run of a different spec \(differs in: env_kwargs\)"):
        reproduce("fig3-impulse", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    assert read_results_rows(tmp_path / "fig3-impulse" / "step") == rows  # not resumed


def test_an_unknown_preset_name_lists_the_available_ones(capsys):
    names = available_presets()
    assert {"fig3-impulse", "fig3-plain", "fig4-impulse", "fig4-plain", "fig1", "fig6"} <= set(names)
    with pytest.raises(ValueError, match="unknown figure 'fig3-impulsive'; available: " + ", ".join(names) + ", all"):
        load_preset("fig3-impulsive")
    assert main(["reproduce", "fig3-impulsive", "--budget", "quick"]) == 2
    err = capsys.readouterr().err
    assert "unknown figure 'fig3-impulsive'" in err and all(n in err for n in names)


@pytest.mark.slow
def test_variants_run_in_separate_calls_and_the_report_waits_for_all(tmp_path):
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}}
    folder = reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, variants_only=["pbt"])
    assert (folder / "pbt" / "results.csv").is_file() and not (folder / "no-assist").exists()
    assert not (folder / "REPORT.md").exists()
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, variants_only=["no-assist"])
    meta = json.loads((folder / "figure.json").read_text())
    assert set(meta["variants"]) == {"pbt", "no-assist"} and (folder / "REPORT.md").is_file()
    with pytest.raises(ValueError, match="has the variants"):
        reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, variants_only=["nope"])


@pytest.mark.slow
def test_a_reused_variant_is_copied_from_a_trained_run_before_a_copy_of_one(tmp_path):
    """The reuse rule prefers a run trained where it is to a copy of one (a copy may be of an older run
    its source has since replaced), even when the copy's folder sorts first."""
    overrides = {**TINY, "env_kwargs": {"max_episode_steps": 100}, "eval_episodes": 4}
    reproduce("fig1", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    stale = tmp_path / "aaa" / "no-assist"
    shutil.copytree(tmp_path / "fig1" / "no-assist", stale)
    (stale.parent / "figure.json").write_text(json.dumps({"variants": {"no-assist": {"reused_from": "../old/x"}}}))
    rows = pd.read_csv(stale / "results.csv")
    rows["eval_return"] = -999.0  # an older run of the same spec
    rows.to_csv(stale / "results.csv", index=False)
    reproduce("fig1-evidence", "quick", tmp_path, progress=False, overrides=overrides, plots=False)
    meta = json.loads((tmp_path / "fig1-evidence" / "figure.json").read_text())
    assert meta["variants"]["no-assist"]["reused_from"] == "../fig1/no-assist"
    copied = (tmp_path / "fig1-evidence" / "no-assist" / "results.csv").read_text()
    assert copied == (tmp_path / "fig1" / "no-assist" / "results.csv").read_text()


@pytest.mark.parametrize("budget", ["quick", "paper"])
@pytest.mark.parametrize("rerun, base", [("fig1-evidence", "fig1"), ("push-evidence", "push"),
                                         ("her-push-evidence", "her-push"), ("fig5-evidence", "fig5")])
def test_an_evidence_rerun_is_its_preset_but_for_the_rule(rerun, base, budget):
    """Claims E1-E4 rerun a preset's PBT arm under the evidence rule and nothing else: the same spec but
    ``pbt.selection`` (and, at the quick budget, the 4 evaluation episodes the rule needs), and the same
    no-assist arm, which the reuse rule then copies."""
    ours = {c.name: json.loads(_spec_key(c)) for c in preset_configs(rerun, budget)}
    theirs = {c.name: json.loads(_spec_key(c)) for c in preset_configs(base, budget)}
    assert set(ours) == set(theirs) == {"pbt", "no-assist"}
    assert ours["pbt"]["pbt"].pop("selection") == "evidence" and theirs["pbt"]["pbt"].pop("selection") == "paper"
    # the window these reruns were made with, named; the paper rule reads no window
    assert ours["pbt"]["pbt"].pop("evidence_window") == 1
    theirs["pbt"]["pbt"].pop("evidence_window")
    if budget == "quick":
        for arm in ("pbt", "no-assist"):
            assert ours[arm].pop("eval_episodes") == 4
            theirs[arm].pop("eval_episodes")
    assert ours == theirs


@pytest.mark.parametrize("budget", ["quick", "paper"])
@pytest.mark.parametrize("rerun, base", [("fig1-evidence2", "fig1-evidence"),
                                         ("her-push-evidence2", "her-push-evidence")])
def test_a_windowed_evidence_rerun_is_its_evidence_preset_but_for_the_window(rerun, base, budget):
    """Claims E5 and E6: the evidence rerun's spec with ``pbt.evidence_window = 3`` and nothing else."""
    ours = {c.name: json.loads(_spec_key(c)) for c in preset_configs(rerun, budget)}
    theirs = {c.name: json.loads(_spec_key(c)) for c in preset_configs(base, budget)}
    assert ours["pbt"]["pbt"].pop("evidence_window") == 3 and theirs["pbt"]["pbt"].pop("evidence_window") == 1
    assert ours == theirs


@pytest.mark.parametrize("budget", ["quick", "paper"])
@pytest.mark.parametrize("rerun, base", [("her-push-guide", "her-push"), ("her-pick-guide", "her-pick"),
                                         ("push-guide", "push")])
def test_a_guide_rerun_is_its_preset_but_for_the_guide_and_the_share(rerun, base, budget):
    """Claims G1-G3: the pbt arm takes the jump-start guide and alpha as a share (uniform on [0.5, 1] at the
    start, on [0, 1] after), names no selection rule, and keeps the rest of the spec (TD3's default replay
    action resolves to the executed one under the guide); the no-assist arm is the base preset's own."""
    ours = {c.name: json.loads(_spec_key(c)) for c in preset_configs(rerun, budget)}
    theirs = {c.name: json.loads(_spec_key(c)) for c in preset_configs(base, budget)}
    assert ours["no-assist"] == theirs["no-assist"]
    pbt, base_pbt = ours["pbt"], theirs["pbt"]
    assert pbt.pop("env_kwargs") == {"mode": "jumpstart"} and base_pbt.pop("env_kwargs") == {}
    mine, old = pbt.pop("pbt"), base_pbt.pop("pbt")
    assert (mine["alpha_scale"], mine["init_low"], mine["low"], mine["high"]) == ("uniform", 0.5, 0.0, 1.0)
    assert (old["alpha_scale"], old["high"]) == ("log", 20.0)
    if pbt["algo"] != "ppo":  # the default replay action, resolved: what ran under the guide, the policy's without
        algo = pbt["algo"]
        assert pbt[algo].pop("replay_action") == "executed" and base_pbt[algo].pop("replay_action") == "policy"
    assert pbt == base_pbt


@pytest.mark.slow
@pytest.mark.parametrize(("figure", "claim"), [("her-pick", "B4"), ("mountaincar-discrete", "B5")])
def test_the_pick_and_discrete_car_presets_run_at_their_quick_budget_and_report_their_claim(figure, claim, tmp_path):
    """The quick budget as a user runs it (no test overrides): both arms train, and the report decides the
    preset's claim in a row of its own."""
    folder = reproduce(figure, "quick", tmp_path, progress=False)
    meta = json.loads((folder / "figure.json").read_text())
    assert set(meta["variants"]) == {"pbt", "no-assist"} and meta["variants"]["pbt"]["pbt_selection"] == "evidence"
    for variant in ("pbt", "no-assist"):
        cfg = {c.name: c for c in preset_configs(figure, "quick")}[variant]
        rows = pd.read_csv(folder / variant / "results.csv")
        assert len(rows) == cfg.repeats * cfg.iterations * cfg.population
    report = (folder / "REPORT.md").read_text()
    rows = [line for line in report.splitlines() if line.startswith(f"| {claim} |")]
    assert len(rows) == 1 and f"| {figure} |" in rows[0], rows
    assert rows[0].endswith(("| **held** |", "| **not held** |")), rows[0]  # decided: both arms are there
