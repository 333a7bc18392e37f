"""The Ray backend (`assistrl train --backend ray`): the run folder, PBT's exploits on Ray Tune, the CLI.

One tiny PBT run on Ray (4 members x 3 iterations, started once per regime) is checked for the
local backend's run folder schema and for the semantics that matter: an exploit copies the parent's
weights (fingerprints), and the explored alpha, not the parent's restored one, is what the clone
trains with next. The row assembly from Tune's log and the CLI's error without Ray are tested
without Ray.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from assistrl.backends.ray_tune import (
    EVENTS_FILE,
    LoggedExploit,
    assemble_rows,
    member_of_trial,
    parse_pbt_log,
)
from assistrl.cli import main
from assistrl.experiment import ExperimentConfig, make_population
from assistrl.runfolder import RESULTS_COLUMNS, load_checkpoint

P, T = 4, 3
TINY = dict(population=P, iterations=T, steps_per_iteration=64, eval_episodes=1, num_workers=0,
            env_kwargs={"max_episode_steps": 60}, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1},
            # no resampling: every explored alpha is the parent's times 0.8 or 1.2 (clipped), checked exactly
            pbt={"quantile_fraction": 0.25, "resample_probability": 0.0})
LOW, HIGH = 1e-4, 1.0


@pytest.fixture(scope="module", params=["all-fit", "turns"])
def ray_run(request, tmp_path_factory) -> Path:
    """The tiny PBT run on Ray, in the backend's two regimes (see ``_FewerPauses``): all 4 trials at
    once (they wait at each perturbation with their actors), or 2 at a time (Tune pauses them)."""
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]' (the test extra has it)")
    from assistrl.backends.ray_tune import _local_cores, run_ray

    cores = _local_cores()
    cpus = cores / P if request.param == "all-fit" else cores / 2
    out = tmp_path_factory.mktemp("ray") / "run"
    return run_ray(ExperimentConfig.from_dict(TINY), out, progress=False, cpus_per_trial=cpus)


def _rows(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _table(out: Path) -> dict[tuple[int, int], dict]:
    return {(int(r["iteration"]), int(r["member"])): r for r in _rows(out)}


def _events(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "ray" / "repeat0" / EVENTS_FILE).read_text().splitlines()]


def _clones(out: Path) -> list[tuple[int, int, int]]:
    """(iteration, member, parent) of every exploit, from results.csv."""
    return sorted((i, m, int(r["cloned_from"])) for (i, m), r in _table(out).items() if r["cloned_from"])


# -- the run folder --------------------------------------------------------------------------------


def test_run_folder_has_the_local_backends_schema(ray_run):
    rows = _rows(ray_run)
    assert list(rows[0]) == RESULTS_COLUMNS
    assert len(rows) == P * T
    assert sorted((int(r["repeat"]), int(r["iteration"]), int(r["member"])) for r in rows) == [
        (0, i, m) for i in range(T) for m in range(P)]
    for r in rows:
        for c in ("alpha", "eval_return", "env_steps", "wall_time_s"):
            assert r[c] != "", (c, r)
    assert [int(r["env_steps"]) for r in rows if r["member"] == "0"] == [64, 128, 192]
    cfg = ExperimentConfig.from_dict(json.loads((ray_run / "config.json").read_text()))  # loadable as is
    assert cfg.population == P
    info = json.loads((ray_run / "backend.json").read_text())
    assert info["backend"] == "ray" and info["scheduler"] == "pbt" and info["synch"] is True


def test_final_checkpoint_loads_into_a_population_like_the_local_one(ray_run):
    saved = load_checkpoint(ray_run / "final_repeat0.pt")
    cfg = ExperimentConfig.from_dict({**TINY, "num_workers": 0})
    pop = make_population(cfg, 0)
    try:
        pop.load_state_dict(saved["population"])  # what `assistrl render` does
        assert pop.iteration == T
    finally:
        pop.close()
    ck = load_checkpoint(ray_run / "checkpoint.pt")
    assert ck["repeat"] == 1 and len(ck["rows"]) == P * T


def test_plot_and_report_read_the_folder(ray_run, tmp_path):
    assert main(["plot", str(ray_run), "--out", str(tmp_path)]) == 0
    assert list(tmp_path.glob("*.png"))
    assert main(["report", str(ray_run), "--out", str(tmp_path / "REPORT.md")]) == 0


# -- PBT on Ray ------------------------------------------------------------------------------------


def test_one_exploit_per_iteration_worst_clones_best(ray_run):
    table = _table(ray_run)
    clones = _clones(ray_run)
    # ceil(4 * 0.25) = 1 member replaced after every iteration, the last one included (as locally)
    assert [i for i, _, _ in clones] == list(range(T))
    for i, m, parent in clones:
        scores = {k: float(table[(i, k)]["eval_return"]) for k in range(P)}
        assert scores[parent] == max(scores.values()) and scores[m] == min(scores.values())
    with open(ray_run / "lineage.csv", newline="") as f:
        lineage = list(csv.DictReader(f))
    assert sorted((int(r["iteration"]), int(r["member"]), int(r["parent"])) for r in lineage) == clones
    for r in lineage:
        assert float(r["alpha_before"]) == float(table[(int(r["iteration"]), int(r["member"]))]["alpha"])


def test_perturbed_alpha_takes_effect_after_the_restore(ray_run):
    table = _table(ray_run)
    checked = 0
    for i, m, parent in _clones(ray_run):
        if i + 1 >= T:
            continue
        new = float(table[(i + 1, m)]["alpha"])
        ratio = new / float(table[(i, parent)]["alpha"])
        assert new in (LOW, HIGH) or ratio == pytest.approx(1.2) or ratio == pytest.approx(0.8)
        # the restored state carried the parent's alpha: had it won, the ratio would be exactly 1
        assert ratio != pytest.approx(1.0)
        assert new != float(table[(i, m)]["alpha"])  # not the clone's own old alpha either
        checked += 1
    assert checked == T - 1


def test_clones_continue_from_their_parents_weights(ray_run):
    events = _events(ray_run)
    end = {(e["iteration"], e["member"]): e["fp_end"] for e in events if not e["final"]}
    # the first fingerprint each member reported for iteration i + 1 (the final report stands for i = T)
    start: dict[tuple[int, int], float] = {}
    for e in events:
        start.setdefault((e["iteration"], e["member"]), e["fp_start"])
    clones = {(i, m): parent for i, m, parent in _clones(ray_run)}
    assert clones
    for i in range(T):
        for m in range(P):
            source = clones.get((i, m), m)  # a clone starts from its parent's weights, the others from their own
            assert start[(i + 1, m)] == end[(i, source)], (i, m, source)
    assert len({round(v, 6) for v in end.values()}) > P  # the fingerprints do tell weights apart


def _barrier_scheduler(n: int, exploit: set):
    """A stand-in for Tune's synchronous PBT (n trials, one perturbation) under the _FewerPauses mixin."""
    from ray.tune.experiment import Trial
    from ray.tune.schedulers import TrialScheduler

    from assistrl.backends.ray_tune import _FewerPauses

    class SynchPBT:  # what matters of PopulationBasedTraining(synch=True).on_trial_result
        _synch = True
        _next_perturbation_sync = 1

        def __init__(self):
            self.arrived = set()

        def on_trial_result(self, controller, trial, result):
            self.arrived.add(trial.trial_id)
            if len(self.arrived) < n:
                return TrialScheduler.PAUSE
            self._next_perturbation_sync += 1
            for t in controller.trials:
                if t.trial_id in exploit:
                    t.status = Trial.PAUSED  # what PBT's _exploit does to a running trial
            return TrialScheduler.NOOP if trial.status == Trial.PAUSED else TrialScheduler.PAUSE

    class Scheduler(_FewerPauses, SynchPBT):
        all_fit = True

    class FakeTrial:
        def __init__(self, i):
            self.trial_id, self.status, self.is_saving = f"x_{i:05d}", Trial.RUNNING, False

    class Controller:
        def __init__(self):
            self.trials = [FakeTrial(i) for i in range(n)]
            self.continued: list[str] = []
            self._queued: dict = {}

        def _queue_decision(self, trial, decision):
            self._queued[trial.trial_id] = decision

        def _maybe_execute_queued_decision(self, trial):
            if self._queued.pop(trial.trial_id, None) == TrialScheduler.CONTINUE:
                self.continued.append(trial.trial_id)

    return Scheduler(), Controller(), TrialScheduler


@pytest.mark.parametrize("exploited", [{"x_00002"}, {"x_00000"}])
def test_trials_waiting_at_a_perturbation_carry_on_unless_exploited(exploited):
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]'")
    sched, controller, TS = _barrier_scheduler(3, exploited)
    t0, t1, t2 = controller.trials
    assert sched.on_trial_result(controller, t0, {}) == TS.NOOP  # waits with its actor, not paused
    assert sched.on_trial_result(controller, t1, {}) == TS.NOOP
    last = sched.on_trial_result(controller, t2, {})  # completes the perturbation
    # the last one continues unless it was exploited (then it is paused, to restart from its parent)
    assert last == (TS.NOOP if "x_00002" in exploited else TS.CONTINUE)
    assert sorted(controller.continued) == [t.trial_id for t in (t0, t1) if t.trial_id not in exploited]


# -- without Ray -----------------------------------------------------------------------------------


def _event(m: int, i: int, alpha: float = 0.1, restored: tuple[int, int] = (-1, -1), final: bool = False) -> dict:
    return {"member": m, "iteration": i, "alpha": alpha, "train_return": 0.0, "train_success": float("nan"),
            "eval_return": float(10 * m + i), "eval_success": float("nan"), "env_steps": 64 * (i + 1),
            "wall_time_s": 1.0, "restored_from": restored[0], "restored_iteration": restored[1], "final": final}


def test_assemble_rows_places_async_exploits_on_the_weights_history():
    # member 1 restores member 0's checkpoint of iteration 0 after it has done iteration 1 (j < i): its
    # own iteration 1 is discarded and the exploit is recorded after iteration 0; member 2 restores
    # member 0's checkpoint of iteration 2 after its iteration 0 (j > i): its rows 1..2 are member 0's
    events = [_event(0, 0), _event(1, 0), _event(2, 0), _event(1, 1, alpha=0.3), _event(0, 1), _event(0, 2),
              _event(1, 1, alpha=0.12, restored=(0, 0)), _event(2, 3, alpha=0.08, restored=(0, 2)),
              _event(0, 3), _event(1, 2), _event(1, 3), _event(0, 4, final=True), _event(1, 4, final=True),
              _event(2, 4, final=True)]
    log = [LoggedExploit(1, 0, 2, 1, {"alpha": 0.12}), LoggedExploit(2, 0, 1, 3, {"alpha": 0.08})]
    rows, lineage = assemble_rows(events, log, repeat=0, population=3, iterations=4)
    table = {(r["iteration"], r["member"]): r for r in rows}
    assert len(rows) == 12 and list(rows[0]) == RESULTS_COLUMNS
    assert table[(0, 1)]["cloned_from"] == 0 and table[(1, 1)]["alpha"] == 0.12
    assert table[(0, 2)]["cloned_from"] == 0
    assert [table[(k, 2)]["eval_return"] for k in (1, 2)] == [1.0, 2.0]  # member 0's iterations 1, 2
    assert table[(3, 2)]["alpha"] == 0.08
    assert [(e["iteration"], e["member"], e["parent"], e["alpha_before"], e["alpha_after"]) for e in lineage] == [
        (0, 1, 0, 0.3, 0.12), (0, 2, 0, 0.1, 0.08)]


def test_assemble_rows_refuses_a_log_that_disagrees_with_the_restores():
    events = [_event(0, 0), _event(1, 0), _event(1, 1, restored=(0, 0)), _event(0, 1)]
    with pytest.raises(RuntimeError, match="cloned member 2"):
        assemble_rows(events, [LoggedExploit(1, 2, 1, 1, {"alpha": 0.1})], 0, 3, 2)
    with pytest.raises(RuntimeError, match="no trial restored"):
        assemble_rows(events[:2], [LoggedExploit(1, 0, 1, 1, {"alpha": 0.1})], 0, 2, 1)


def test_parse_pbt_log_and_trial_ids(tmp_path):
    path = tmp_path / "pbt_global.txt"
    path.write_text('["1_alpha=0.0400", "0_alpha=0.0012", 1, 1, {"alpha": 0.0012}, {"alpha": 0.00097}]\n'
                    '["3", "12_alpha=0.1@perturbed[alpha=0.2]", 2, 2, {"alpha": 0.2}, {"alpha": 0.24}]\n')
    assert parse_pbt_log(path) == [LoggedExploit(1, 0, 1, 1, {"alpha": 0.00097}),
                                   LoggedExploit(3, 12, 2, 2, {"alpha": 0.24})]
    assert parse_pbt_log(tmp_path / "missing.txt") == []
    path.write_text("not json\n")
    with pytest.raises(ValueError, match="line 1"):
        parse_pbt_log(path)
    assert member_of_trial("c3ea0_00013") == 13
    with pytest.raises(ValueError):
        member_of_trial("trial")


def test_cli_without_ray_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    assert main(["train", "--backend", "ray", "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'assistrl[ray]'" in err and "Traceback" not in err


def test_cli_ray_flags_need_the_ray_backend(capsys):
    assert main(["train", "--asynch", "--iterations", "1"]) == 2
    assert "--backend ray" in capsys.readouterr().err
