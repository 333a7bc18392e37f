"""One validation for the command line and the Python API: the same strict types everywhere (no boolean
for an integer, no string for a number, numpy scalars wherever Python numbers are) and the same one-line
errors; and the smaller refusals of the command line (an empty --out, a negative render seed,
--resume --restart over a checkpoint)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

import assistrl
from assistrl.cli import main
from assistrl.driver.experiment import run
from assistrl.spec.config import ExperimentConfig
from assistrl.validation import SpecError, check_alpha, check_int, check_real

TINY = dict(population=2, iterations=2, steps_per_iteration=32, eval_episodes=1, num_workers=0,
            schedule="constant", alpha=[0.0, 0.1], env_kwargs={"max_episode_steps": 50},
            ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})
FLAGS = ["--population", "2", "--iterations", "2", "--steps-per-iteration", "32", "--eval-episodes", "1",
         "--num-workers", "0", "--schedule", "constant", "--alpha", "0", "0.1",
         "--set", "env_kwargs.max_episode_steps=50", "--set", "ppo.num_envs=2", "--set", "ppo.num_minibatches=2",
         "--set", "ppo.update_epochs=1", "--quiet", "--no-tensorboard"]


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("value", [True, False, "3", 3.0, None, [3], np.bool_(True)])
def test_check_int_refuses_what_is_not_an_integer(value):
    with pytest.raises(SpecError, match=r"^n = .* is not allowed: must be an integer >= 1"):
        check_int("n", value, minimum=1)


@pytest.mark.parametrize("value", [True, "0.5", None, math.nan, math.inf, np.float32("nan"), [0.5]])
def test_check_real_refuses_what_is_not_a_finite_number(value):
    with pytest.raises(SpecError, match=r"^x = .* is not allowed: must be a finite number"):
        check_real("x", value)


def test_numpy_scalars_are_numbers_everywhere():
    assert check_int("n", np.int64(3)) == 3 and type(check_int("n", np.int32(3))) is int
    assert check_real("x", np.float32(0.5)) == 0.5 and type(check_real("x", np.float16(1))) is float
    assert check_alpha(np.float32(0.25)) == 0.25
    cfg = ExperimentConfig(**{**TINY, "population": np.int64(2), "seed": np.int64(7), "iterations": np.int32(2),
                              "alpha": np.array([0.0, 0.1], dtype=np.float32),
                              "ppo": {**TINY["ppo"], "learning_rate": np.float32(1e-3), "num_envs": np.int64(2)}})
    d = cfg.to_dict()
    json.dumps(d)  # config.json holds Python numbers
    assert d["population"] == 2 and type(d["seed"]) is int and type(d["ppo"]["learning_rate"]) is float
    from assistrl.schedules.adaptive import Adaptive
    from assistrl.schedules.fixed import Constant, Step
    from assistrl.schedules.pbt import PBT
    from assistrl.schedules.pbt_config import LogUniform

    assert Constant(np.float32(0.5))(0) == 0.5 and Step([np.float64(0.1)], until=np.int64(1))(0) == 0.1
    assert Adaptive(grid=np.array([0.0, 0.1]), patience=np.int64(2)).patience == 2
    assert PBT({"alpha": LogUniform(1e-4, 1.0)}, seed=np.int64(3)).seed == 3
    env = assistrl.make("LunarLander-v3", alpha=np.float32(0.5))
    assert env.alpha == 0.5
    env.close()


@pytest.mark.parametrize("field,value,flag", [
    ("population", True, "population=true"), ("iterations", "5", 'iterations="5"'),
    ("seed", -1, "seed=-1"), ("eval_episodes", 1.5, "eval_episodes=1.5"),
])
def test_the_api_and_the_command_line_give_the_same_line(tmp_path, capsys, field, value, flag):
    with pytest.raises(ValueError) as api:
        ExperimentConfig(**{**TINY, field: value})
    assert main(["train", *FLAGS, "--set", flag, "--out", str(tmp_path / "run")]) == 2
    assert one_line(capsys) == f"assistrl train: error: {api.value}"
    with pytest.raises(ValueError) as from_dict:
        ExperimentConfig.from_dict({**TINY, field: value})
    assert str(from_dict.value) == str(api.value)


def test_schedules_assist_and_spec_word_a_bad_alpha_alike():
    from assistrl.schedules.fixed import Constant

    messages = []
    for build in (lambda: Constant(-1), lambda: assistrl.make("LunarLander-v3", alpha=-1),
                  lambda: check_alpha(-1, "alphas")):
        with pytest.raises(ValueError) as exc:
            build()
        messages.append(str(exc.value).split(" = ", 1)[1])
    assert messages == ["-1 is not allowed: must be a finite number >= 0"] * 3


def test_run_takes_a_dict_or_a_spec(tmp_path):
    out = run(TINY, tmp_path / "from-dict", progress=False, tensorboard=False)
    assert (out / "results.csv").is_file()
    with pytest.raises(ValueError, match="population = True is not allowed"):
        run({**TINY, "population": True}, tmp_path / "bad", progress=False)
    with pytest.raises(ValueError, match="run\\(\\) takes an ExperimentConfig or a dict of its fields, got int"):
        run(42, tmp_path / "bad", progress=False)
    with pytest.raises(ValueError, match="out = '' is not allowed"):
        run(TINY, "", progress=False)
    assert not (tmp_path / "bad").exists()


def test_population_and_executor_options_are_checked_alike():
    from assistrl.executors import ExecutorSpec
    from assistrl.trainer import PPOConfig
    from assistrl.trainer.ppo import PPOPopulation

    cfg = PPOConfig(steps_per_iteration=32, num_envs=2, num_minibatches=2, update_epochs=1)
    with pytest.raises(ValueError, match="population = True is not allowed: must be an integer >= 1"):
        PPOPopulation("CartPole-v1", True, cfg)
    with pytest.raises(ValueError, match="--actors True is not allowed"):
        ExecutorSpec("ray", actors=True).validate(4)
    with pytest.raises(ValueError, match="--cpus-per-actor .2. is not allowed"):
        ExecutorSpec("ray", cpus_per_actor="2").validate(4)
    ExecutorSpec("ray", actors=np.int64(2), cpus_per_actor=np.float32(1.0)).validate(4)


def test_tune_refuses_an_alpha_exponent_past_the_largest_alpha():
    from assistrl.tune import trial_alpha

    cfg = ExperimentConfig(population=1, schedule="none")
    with pytest.raises(ValueError, match=r"config\['log10_alpha'\] = 400 is not allowed: must be a finite number "
                                         r"<= 1 \(alpha = 10 \*\* log10_alpha is at most 10, LunarLander-v3's "):
        trial_alpha({"log10_alpha": 400}, cfg)
    with pytest.raises(ValueError, match=r"config\['alpha'\] = True is not allowed"):
        trial_alpha({"alpha": True}, cfg)
    assert trial_alpha({"log10_alpha": np.float32(-2)}, cfg) == pytest.approx(0.01)
    assert trial_alpha({"alpha": np.float64(0.5), "member": np.int64(3)}, cfg) == 0.5
    assert trial_alpha({"log10_alpha": -400}, cfg) == 0.0


# ------------------------------------------------------------------------------------- command line
def test_an_empty_out_or_resume_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (["train", *FLAGS, "--out", ""], ["train", "--resume", " "]):
        assert main(argv) == 2
        assert "is not allowed: must be the path of a run folder" in one_line(capsys)
    assert list(tmp_path.iterdir()) == []  # no default folder made


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("v") / "run"
    assert main(["train", *FLAGS, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("flags,needle", [(["--seed", "-1"], "seed = -1 is not allowed: must be an integer in [0, "),
                                          (["--seed", str(2**32)], "seed = 4294967296 is not allowed"),
                                          (["--repeat", "-1"], "repeat = -1 is not allowed"),
                                          (["--member", "-2"], "member = -2 is not allowed")])
def test_render_refuses_bad_numbers_in_one_line(tmp_path, capsys, finished, flags, needle):
    assert main(["render", str(finished), "--out", str(tmp_path / "x.gif"), *flags]) == 2
    assert needle in one_line(capsys)
    assert not (tmp_path / "x.gif").exists()


def test_resume_restart_over_a_checkpoint_is_refused_and_changes_nothing(tmp_path, capsys, finished):
    import hashlib

    cut = tmp_path / "cut"
    run(TINY, cut, progress=False, tensorboard=False, stop_after=1)

    def snap():
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in cut.iterdir() if p.name != ".lock"}

    before = snap()
    assert main(["train", "--resume", str(cut), "--restart", "--quiet", "--no-tensorboard"]) == 2
    line = one_line(capsys)
    assert "--restart starts over a run whose checkpoint.pt is gone" in line and "(1 of 2 iterations done)" in line
    assert snap() == before
    shutil.rmtree(cut)
