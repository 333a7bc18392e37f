"""assistrl.tune: one member as a Ray Tune function trainable, under Tune's own schedulers.

Tiny Tuners (4 trials x 3 iterations, all trials at once on half a CPU each) with PBT and with PB2
check what every trial reports; the checkpoint round trip is checked on the trainable itself (run
outside Tune with ``tune.report`` and ``tune.get_checkpoint`` stood in for) and on the checkpoints a
Tuner kept.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]' (the test extra has it)")
from ray import tune  # noqa: E402

import assistrl.tune as at  # noqa: E402

#: every test here starts Ray and trains through Tune (20-30 s each on 2 cores): the slow tier
pytestmark = pytest.mark.slow

P, T = 4, 3
LOW, HIGH = 1e-4, 1.0
TINY = dict(iterations=T, steps_per_iteration=64, eval_episodes=1, num_workers=0, env_kwargs={"max_episode_steps": 60},
            ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})


@pytest.fixture(scope="module")
def ray_cluster():
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    if started:
        ray.shutdown()


class _Results(tune.Callback):
    """Every result the driver receives, per trial, in order (Tune's public callback API)."""

    def __init__(self) -> None:
        self.by_trial: dict[str, list[dict]] = {}

    def on_trial_result(self, iteration, trials, trial, result, **info):
        self.by_trial.setdefault(trial.trial_id, []).append(dict(result))


def _fit(tmp_path: Path, name: str, scheduler, param_space: dict):
    results = _Results()
    tuner = tune.Tuner(
        tune.with_resources(at.make_trainable(TINY), {"cpu": 0.5}),  # all 4 trials at once on 2 CPUs
        param_space=param_space,
        tune_config=tune.TuneConfig(metric="eval_return", mode="max", scheduler=scheduler, num_samples=P,
                                    reuse_actors=True),
        run_config=tune.RunConfig(storage_path=str(tmp_path), name=name, verbose=0, callbacks=[results]),
    )
    return tuner.fit(), results.by_trial


def _check_reports(grid, by_trial: dict[str, list[dict]]) -> list[dict]:
    """Every trial ran all T iterations; every report is well formed. Returns all reports."""
    assert len(grid) == P and not grid.errors
    assert len(by_trial) == P
    reports = [r for rs in by_trial.values() for r in rs]
    for r in reports:
        assert set(at.METRICS) <= set(r), sorted(set(at.METRICS) - set(r))
        assert math.isfinite(r["eval_return"]), r
        assert LOW * (1 - 1e-9) <= r["alpha"] <= HIGH * (1 + 1e-9), r
        # Tune restores its counter with the checkpoint, so the two agree after an exploit too
        assert r["training_iteration"] == r["iteration"] + 1, r
    for result in grid:
        assert result.metrics["training_iteration"] == T and result.metrics["iteration"] == T - 1
        assert result.checkpoint is not None
    # one member id per trial, from the trial's index
    assert sorted(rs[0]["member"] for rs in by_trial.values()) == list(range(P))
    return reports


@pytest.fixture(scope="module")
def pbt_run(ray_cluster, tmp_path_factory):
    from ray.tune.schedulers import PopulationBasedTraining

    pbt = PopulationBasedTraining(time_attr="training_iteration", perturbation_interval=1, synch=True,
                                  hyperparam_mutations=at.tune_search_space(LOW, HIGH),
                                  custom_explore_fn=at.clip_alpha(LOW, HIGH))
    return _fit(tmp_path_factory.mktemp("tune"), "pbt", pbt, at.tune_search_space(LOW, HIGH))


def test_pbt_every_trial_reports_every_iteration(pbt_run):
    grid, by_trial = pbt_run
    reports = _check_reports(grid, by_trial)
    restored = [r for r in reports if r["restored_from"] >= 0]
    # synchronous PBT with a quarter of 4 trials: one exploit after each iteration but the last
    assert restored, "no trial was restored from a checkpoint"
    for r in restored:
        assert r["restored_from"] in range(P) and r["iteration"] >= 1


def test_checkpoint_of_a_tuner_trial_loads_and_evaluates_as_reported(pbt_run):
    grid, _ = pbt_run
    for result in grid:
        pop = at.load_population(result.checkpoint)
        try:
            assert pop.iteration == result.metrics["iteration"] + 1 == T
            assert pop.alphas.tolist() == [result.metrics["alpha"]]
            ev = pop.evaluate(seed_key=result.metrics["iteration"])
            assert float(ev.mean_return[0]) == result.metrics["eval_return"]
        finally:
            pop.close()


def test_pb2(ray_cluster, tmp_path):
    pytest.importorskip("sklearn", reason="Ray Tune's PB2 needs scikit-learn, which is not installed "
                                          "(pip install scikit-learn)")
    from ray.tune.schedulers.pb2 import PB2

    lo, hi = math.log10(LOW), math.log10(HIGH)
    pb2 = PB2(time_attr="training_iteration", perturbation_interval=1, hyperparam_bounds={"log10_alpha": [lo, hi]})
    grid, by_trial = _fit(tmp_path, "pb2", pb2, {"log10_alpha": tune.uniform(lo, hi)})
    _check_reports(grid, by_trial)


# -- the trainable outside Tune: a checkpoint round trip ---------------------------------------------


class _FakeTune:
    """``tune.report`` and ``tune.get_checkpoint`` for running the trainable in this process: reports
    are kept, with a copy of each checkpoint directory (the trainable deletes its own after reporting)."""

    def __init__(self, root: Path, start_from: tune.Checkpoint | None = None) -> None:
        self.root, self.start_from = root, start_from
        self.reports: list[tuple[dict, tune.Checkpoint]] = []

    def report(self, metrics: dict, *, checkpoint: tune.Checkpoint | None = None) -> None:
        keep = self.root / f"checkpoint_{len(self.reports):06d}"
        shutil.copytree(checkpoint.path, keep)
        self.reports.append((dict(metrics), tune.Checkpoint.from_directory(str(keep))))

    def get_checkpoint(self) -> tune.Checkpoint | None:
        return self.start_from


def _run_outside_tune(monkeypatch, root: Path, config: dict, start_from=None) -> list[tuple[dict, tune.Checkpoint]]:
    fake = _FakeTune(root, start_from)
    monkeypatch.setattr(tune, "report", fake.report)
    monkeypatch.setattr(tune, "get_checkpoint", fake.get_checkpoint)
    at.make_trainable(TINY)(config)
    return fake.reports


def _state(ckpt: tune.Checkpoint) -> dict:
    return torch.load(Path(ckpt.path) / at.STATE_FILE, weights_only=True)


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):  # NaN equal to NaN
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        return torch.equal(a, b) or (a.is_floating_point() and torch.equal(a.isnan(), b.isnan())
                                     and torch.equal(a.nan_to_num(), b.nan_to_num()))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def test_restoring_from_a_checkpoint_continues_exactly(monkeypatch, tmp_path):
    whole = _run_outside_tune(monkeypatch, tmp_path / "whole", {"alpha": 0.01, "member": 2})
    assert [m["iteration"] for m, _ in whole] == list(range(T))
    assert all(m["member"] == 2 and m["restored_from"] == -1 and m["alpha"] == 0.01 for m, _ in whole)
    # the trial restarted from its checkpoint after iteration 1 trains iteration 2 as if never stopped
    resumed = _run_outside_tune(monkeypatch, tmp_path / "resumed", {"alpha": 0.01, "member": 2},
                                start_from=whole[1][1])
    assert len(resumed) == 1
    (m, ckpt), (m0, ckpt0) = resumed[0], whole[2]
    assert m["restored_from"] == 2
    assert _same({**m, "restored_from": -1}, m0)
    assert _same(_state(ckpt), _state(ckpt0))
    # the saved state evaluates as the trial reported, in a fresh population
    pop = at.load_population(ckpt)
    try:
        assert float(pop.evaluate(seed_key=T - 1).mean_return[0]) == m0["eval_return"]
    finally:
        pop.close()


def test_exploit_restores_the_parents_checkpoint_whole_and_trains_with_the_trials_alpha(monkeypatch, tmp_path):
    parent = _run_outside_tune(monkeypatch, tmp_path / "parent", {"alpha": 0.01, "member": 2})
    # as Tune's PBT does: trial 3 restarts from trial 2's checkpoint with an explored alpha
    clone = _run_outside_tune(monkeypatch, tmp_path / "clone", {"alpha": 0.5, "member": 3}, start_from=parent[0][1])
    assert [(m["iteration"], m["member"], m["restored_from"], m["alpha"]) for m, _ in clone] == [
        (1, 3, 2, 0.5), (2, 3, -1, 0.5)]
    before, after = _state(parent[0][1]), _state(clone[0][1])
    assert after["population"]["alphas"].tolist() == [0.5]
    # the parent's random streams (keyed by its member id) go on in the clone: Tune's exploit is whole
    assert (before["streams"], after["streams"], after["member"]) == (2, 2, 3)
    assert not _same(after["population"]["tensors"], _state(parent[1][1])["population"]["tensors"])


def test_bad_specs_and_configs_are_refused():
    with pytest.raises(ValueError, match="population = 16 is not allowed.*num_samples"):
        at.make_trainable({**TINY, "population": 16})
    with pytest.raises(ValueError, match="schedule = 'pbt' is not allowed"):
        at.make_trainable({**TINY, "schedule": "pbt"})
    with pytest.raises(ValueError, match="ppo_typo|unknown key"):
        at.make_trainable({**TINY, "ppo_typo": 1})
    from assistrl.spec.config import ExperimentConfig

    with pytest.raises(ValueError, match="population = 16 is not allowed"):
        at.base_spec(ExperimentConfig())  # the dataclass's defaults are assistrl train's: 16 members, PBT
    cfg = at.base_spec(ExperimentConfig(population=1, schedule="none", **TINY))
    assert at.base_spec(TINY) == cfg
    with pytest.raises(ValueError, match="exactly one of 'alpha' and 'log10_alpha'"):
        at.trial_alpha({}, cfg)
    with pytest.raises(ValueError, match="exactly one of"):
        at.trial_alpha({"alpha": 0.1, "log10_alpha": -1}, cfg)
    with pytest.raises(ValueError, match="alpha"):
        at.trial_alpha({"alpha": -1.0}, cfg)
    with pytest.raises(ValueError, match=r"\['lr'\] are not read"):
        at.trial_alpha({"alpha": 0.1, "lr": 1e-3}, cfg)
    assert at.trial_alpha({"log10_alpha": -3}, cfg) == pytest.approx(1e-3)
    assert np.isclose(at.clip_alpha(LOW, HIGH)({"alpha": 1e-6})["alpha"], LOW)


def test_the_pb2_example_runs_tiny(ray_cluster, tmp_path):
    pytest.importorskip("sklearn", reason="Ray Tune's PB2 needs scikit-learn, which is not installed "
                                          "(pip install scikit-learn)")
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "examples" / "tune_pb2.py"
    spec = importlib.util.spec_from_file_location("tune_pb2", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main(["--tiny", "--out", str(tmp_path)])
    assert len(out["trials"]) == 4 and all(t["member"] in range(4) for t in out["trials"])
    assert all(t["iteration"] == mod.TINY["iterations"] - 1 and LOW <= t["alpha"] <= HIGH for t in out["trials"])
    assert math.isfinite(out["best"]["reevaluated"])
