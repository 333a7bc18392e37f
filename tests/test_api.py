"""The Python API (assistrl.train, assistrl.load, Run): the CLI's spec and errors, the run's tables."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

import assistrl
from assistrl.cli import main
from assistrl.driver.experiment import run
from assistrl.spec.config import ExperimentConfig

#: a run of a few seconds: two members, two iterations of 64 steps
TINY = {"population": 2, "iterations": 2, "steps_per_iteration": 64, "eval_episodes": 1, "num_workers": 0,
        "env_kwargs": {"max_episode_steps": 60}, "ppo": {"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}}


@pytest.fixture(scope="module")
def pbt_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("api") / "pbt"
    return assistrl.train(TINY, out, progress=False, tensorboard=False, schedule="pbt", iterations=3,
                          pbt={"perturbation_interval": 1, "quantile_fraction": 0.5})


def test_train_returns_the_run_with_its_tables(pbt_run):
    r = pbt_run
    assert r.finished and r.config.schedule == "pbt" and r.config.iterations == 3
    assert list(r.results.columns[:4]) == ["repeat", "iteration", "member", "alpha"]
    assert len(r.results) == 3 * 2 and r.results["eval_return"].dtype == float
    assert len(r.metrics) == 3 * 2 and {"repeat", "iteration", "member"} <= set(r.metrics.columns)
    assert len(r.lineage) == int(r.results["cloned_from"].notna().sum())
    assert repr(r).endswith("pbt ppo on LunarLander-v3, 3 of 3 iterations)")


def test_best_member_is_the_best_final_evaluation(pbt_run):
    res = pbt_run.results
    last = res[res["iteration"] == res["iteration"].max()]
    top = last.loc[last["eval_return"].idxmax()]
    best = pbt_run.best_member()
    assert (best.repeat, best.member) == (int(top["repeat"]), int(top["member"]))
    assert best.eval_return == pytest.approx(top["eval_return"]) and best.alpha == pytest.approx(top["alpha"])


def test_schedule_is_the_median_alpha_of_the_top_half(pbt_run):
    res = pbt_run.results
    want = []
    for _, it in res.groupby("iteration"):
        ranked = it.sort_values("eval_return", ascending=False, kind="stable")
        want.append(float(np.median(ranked["alpha"].to_numpy()[: max(1, len(it) // 2)])))
    got = pbt_run.schedule()
    assert list(got.index) == [0, 1, 2]
    assert got.to_numpy() == pytest.approx(want)


@pytest.mark.parametrize("kind", ["config", "dict", "toml", "none"])
def test_every_kind_of_spec_with_fields_on_top(tmp_path, kind):
    base = {**TINY, "schedule": "constant", "alpha": [0.0, 0.1], "iterations": 1}
    if kind == "config":
        spec = ExperimentConfig.from_dict(base)
    elif kind == "dict":
        spec = base
    elif kind == "toml":
        spec = tmp_path / "spec.toml"
        spec.write_text('schedule = "constant"\nalpha = [0.0, 0.1]\npopulation = 2\niterations = 1\n'
                        'steps_per_iteration = 64\neval_episodes = 1\nnum_workers = 0\n'
                        '[env_kwargs]\nmax_episode_steps = 60\n'
                        '[ppo]\nnum_envs = 2\nnum_minibatches = 2\nupdate_epochs = 1\n')
    else:
        spec = None
    fields = {"ppo": {"learning_rate": 1e-3}, "seed": 3}
    if kind == "none":
        fields = {**base, "ppo": {**base["ppo"], "learning_rate": 1e-3}, "seed": 3}
    r = assistrl.train(spec, tmp_path / "run", progress=False, tensorboard=False, **fields)
    assert r.config.ppo["learning_rate"] == 1e-3 and r.config.ppo["num_envs"] == 2  # a table merged key by key
    assert r.config.seed == 3 and r.config.alpha == [0.0, 0.1]
    assert r.results["alpha"].tolist() == [0.0, 0.1]


def test_errors_are_the_cli_lines_as_one_class(tmp_path, capsys, pbt_run):
    with pytest.raises(assistrl.AssistRLError) as bad:
        assistrl.train(TINY, tmp_path / "x", population=0)
    assert str(bad.value) == "population = 0 is not allowed: must be >= 1"
    assert main(["train", "--population", "0", "--out", str(tmp_path / "y")]) == 2
    assert capsys.readouterr().err.strip() == f"assistrl train: error: {bad.value}"
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    with pytest.raises(assistrl.AssistRLError, match="already holds a run"):
        assistrl.train(TINY, pbt_run.path)
    with pytest.raises(assistrl.AssistRLError, match="must be an ExperimentConfig, a dict"):
        assistrl.train(3)  # type: ignore[arg-type]
    with pytest.raises(assistrl.AssistRLError, match="has no config.json"):
        assistrl.load(tmp_path)
    assert issubclass(assistrl.AssistRLError, ValueError)


def test_load_an_unfinished_run(tmp_path):
    cfg = ExperimentConfig.from_dict({**TINY, "schedule": "constant", "alpha": [0.0, 0.1], "iterations": 3})
    run(cfg, tmp_path / "run", progress=False, tensorboard=False, stop_after=1)
    r = assistrl.load(tmp_path / "run")
    assert not r.finished and len(r.results) == 2 and len(r.schedule()) == 1
    assert r.best_member().member in (0, 1)


def test_import_assistrl_stays_light():
    code = "import sys, assistrl; print(sorted(m for m in ('torch', 'pandas', 'assistrl.api') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    assert callable(assistrl.train) and assistrl.Run.__name__ == "Run"


def test_every_command_describes_itself_and_every_argument_in_its_help():
    """``assistrl CMD --help`` says what CMD does and what each argument is: a user finds out there."""
    import argparse

    from assistrl.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        assert parser.description, f"assistrl {name} --help has no description"
        assert parser.format_help().startswith(f"usage: assistrl {name}")  # a bad % in a help text raises here
        for action in parser._actions:
            if not isinstance(action, argparse._HelpAction):
                assert action.help, f"assistrl {name}: {action.dest} has no help text"


def test_reproduce_help_names_every_preset():
    """``assistrl reproduce --help`` lists every preset this version ships, so a user finds each there."""
    import argparse

    from assistrl.cli import build_parser
    from assistrl.reproduce import available_presets

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    figure = next(a for a in sub.choices["reproduce"]._actions if a.dest == "figure")
    named = set(re.findall(r"[a-z0-9]+(?:-[a-z0-9]+)*", figure.help.replace("-\n", "-")))
    assert "fig1 ... fig6" in figure.help
    paper = {f"fig{i}" for i in range(1, 7)}
    ablations = {f"{base}-{kind}" for base in ("fig1", "fig3", "fig4") for kind in ("plain", "impulse")}
    missing = [f for f in available_presets() if f not in named | paper | ablations]
    assert not missing, f"assistrl reproduce --help does not name: {missing}"


def test_one_train_validates_its_spec_once_and_resume_too(tmp_path, monkeypatch):
    """The one gate (driver.experiment.run): a spec is checked once per command, from the API and the CLI, for
    a new run and for a resume (``assistrl.resume``)."""
    from tiny_specs import PPO

    from assistrl.cli import main
    from assistrl.spec.config import ExperimentConfig

    calls = []
    real = ExperimentConfig.from_dict.__func__

    def counted(cls, *args, **kwargs):
        calls.append(1)
        return real(cls, *args, **kwargs)

    monkeypatch.setattr(ExperimentConfig, "from_dict", classmethod(counted))
    assistrl.train(dict(PPO, iterations=2), tmp_path / "api", progress=False, tensorboard=False)
    assert len(calls) == 1
    calls.clear()
    flags = ["--population", "4", "--iterations", "2", "--steps-per-iteration", "64", "--eval-episodes", "1",
             "--num-workers", "0", "--set", "ppo.num_envs=2", "--set", "ppo.num_minibatches=2",
             "--set", "env_kwargs.max_episode_steps=60", "--quiet", "--no-tensorboard"]
    assert main(["train", *flags, "--out", str(tmp_path / "cli")]) == 0
    assert len(calls) == 1
    from assistrl.driver.experiment import run

    run(ExperimentConfig.from_dict(dict(PPO, iterations=3)), tmp_path / "cut", progress=False, tensorboard=False,
        stop_after=1)
    calls.clear()
    resumed = assistrl.resume(tmp_path / "cut", progress=False, tensorboard=False)
    assert resumed.finished and len(resumed.results) == 3 * PPO["population"]
    assert len(calls) == 2  # the resume reads config.json once (1); the Run it returns is read back by load (2)
    calls.clear()
    with pytest.raises(assistrl.AssistRLError, match="cannot resume"):
        assistrl.resume(tmp_path / "nothing-here", progress=False)
