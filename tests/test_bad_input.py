"""Hostile input and faults: every refusal is one line naming the field or file, exits 2, writes no
folder for a refused spec and leaves every existing folder byte-identical; workers die with their
parent; SIGTERM and SIGINT keep the last checkpoint; one writer per run folder."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from holding import ended, start_held

from assistrl.cli import main

# a run small enough to finish in seconds
TINY_FLAGS = ["--population", "2", "--iterations", "2", "--steps-per-iteration", "32", "--eval-episodes", "1",
              "--num-workers", "0", "--schedule", "constant", "--alpha", "0", "0.1",
              "--set", "env_kwargs.max_episode_steps=50", "--set", "ppo.num_envs=2", "--set", "ppo.num_minibatches=2",
              "--set", "ppo.update_epochs=1", "--quiet", "--no-tensorboard"]


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with the hash of its bytes."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(capsys, argv: list[str], *needles: str, status: int = 2) -> str:
    """Run ``assistrl argv``: it exits ``status`` with one line on stderr holding every needle; that line."""
    assert main(argv) == status
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1, err  # one line, no traceback
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["train", *TINY_FLAGS, "--out", str(out)]) == 0
    return out


# ------------------------------------------------------------------------------ spec refusals
BAD_SPECS = [
    (["--population", "0"], "population"),
    (["--population", "-3"], "population"),
    (["--iterations", "0"], "iterations"),
    (["--eval-episodes", "0"], "eval_episodes"),
    (["--repeats", "0"], "repeats"),
    (["--steps-per-iteration", "3"], "steps_per_iteration"),
    (["--seed", "-1"], "seed"),
    (["--seed", str(2**64)], "seed"),
    (["--num-workers", "-1"], "num_workers"),
    (["--env", "Nope-v0"], "env"),
    (["--algo", "sac"], "algo"),
    (["--schedule", "magic"], "schedule"),
    (["--schedule", "constant", "--alpha", "-1"], "alpha"),
    (["--schedule", "constant", "--alpha", "nan"], "alpha"),
    (["--schedule", "constant", "--alpha", "1e308"], "alpha"),  # past LunarLander's max_alpha
    (["--schedule", "pbt", "--alpha-high", "50"], "pbt.high"),
    (["--schedule", "pbt", "--alpha", "0.1"], "alpha"),  # ignored by pbt
    (["--schedule", "pbt-no-assist", "--alpha", "0.1"], "alpha"),
    (["--schedule", "none", "--alpha", "0.1"], "alpha"),
    (["--schedule", "constant", "--alpha", "0.1", "--alpha-end", "0.5"], "alpha_end"),
    (["--schedule", "constant", "--alpha", "0.1", "--step-until", "3"], "step_until"),
    (["--schedule", "pbt", "--replay-from", "runs/x"], "replay_from"),
    (["--schedule", "constant", "--alpha", "0", "0.1", "0.2", "--population", "2"], "alpha"),
    (["--schedule", "step", "--alpha", "0.1", "--step-until", "60", "--iterations", "60"], "step_until"),
    (["--set", "ddpg.batch_size=64"], "ddpg"),  # algo is ppo
    (["--algo", "ddpg", "--set", "env_kwargs.continuous=true", "--set", "ppo.learning_rate=0.001"], "ppo"),
    (["--name", "../../x"], "name"),
    # resource bounds: refused with the estimate before anything is allocated (allocating them would crash)
    (["--population", "200000"], "needs about"),
    (["--steps-per-iteration", "4000000000", "--num-envs", "4"], "needs about"),
    (["--env", "FetchReach-v4", "--alpha-high", "10", "--population", "20000"], "needs about"),
    (["--name", "a/b"], "name"),
    (["--name", ".hidden"], "name"),
    (["--set", "ppo.learning_rate=.001"], "0.001"),  # a TOML hint
    (["--set", "ppo.learning_rate=-1"], "learning_rate"),
    (["--set", "ppo.no_such_option=1"], "no_such_option"),
    (["--set", "ppo.target_kl=0"], "target_kl"),
    (["--set", "garbage"], "KEY=VALUE"),
    (["--set", "env_kwargs.no_such_kwarg=1"], "env_kwargs"),
    (["--algo", "ddpg"], "continuous"),  # LunarLander is discrete by default
    (["--algo", "ddpg", "--set", "env_kwargs.continuous=true", "--set", "ddpg.her=true"], "her"),  # not a goal env
    (["--schedule", "replay", "--replay-from", "no/such/run"], "replay_from"),
    # PBT's selection rule: an unknown rule, a level outside (0, 1), an unknown test, and the evidence rule
    # with one evaluation episode (no spread to test; the base flags give --eval-episodes 1)
    (["--set", "pbt.selection=tournament"], "pbt.selection"),
    (["--set", "pbt.level=0"], "pbt.level"),
    (["--set", "pbt.level=1"], "pbt.level"),
    (["--set", "pbt.level=-0.5"], "pbt.level"),
    (["--set", "pbt.test=student"], "pbt.test"),
    (["--set", "pbt.selection=evidence"], "eval_episodes"),
]


@pytest.mark.parametrize("flags,field", BAD_SPECS, ids=[" ".join(f) for f, _ in BAD_SPECS])
def test_a_bad_spec_is_one_line_and_leaves_no_folder(tmp_path, capsys, flags, field):
    out = tmp_path / "run"
    base = ["--population", "4", "--iterations", "2", "--steps-per-iteration", "32", "--eval-episodes", "1",
            "--num-workers", "0", "--quiet", "--no-tensorboard"]
    refused(capsys, ["train", *base, *flags, "--out", str(out)], field)
    assert not out.exists()


def test_bad_config_files_name_the_file(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    refused(capsys, ["train", "--config", str(missing)], "missing.toml")
    refused(capsys, ["train", "--config", str(tmp_path)], str(tmp_path))  # a folder
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\x00\xff\xfe garbage \x80")
    refused(capsys, ["train", "--config", str(binary)], "binary.toml")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("populaton = 4\n")
    refused(capsys, ["train", "--config", str(unknown)], "populaton")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["binary.toml", "unknown.toml"]


# ------------------------------------------------------------------------------ folders that exist
@pytest.mark.parametrize("existing", ["results.csv", "lineage.csv", "metrics.csv", "final_repeat0.pt", "checkpoint.pt",
                                      "config.json"])
def test_a_new_run_never_overwrites_an_earlier_runs_files(tmp_path, capsys, existing):
    out = tmp_path / "run"
    out.mkdir()
    (out / existing).write_bytes(b"earlier run")
    before = snapshot(out)
    refused(capsys, ["train", *TINY_FLAGS, "--out", str(out)], existing, "--resume")
    assert snapshot(out) == before and sorted(p.name for p in out.iterdir()) == [existing]


def _copy_run(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    (dst / ".lock").unlink(missing_ok=True)
    return dst


@pytest.mark.parametrize("damage,needle", [
    ("truncate", "checkpoint.pt"), ("empty", "checkpoint.pt"), ("garbage", "checkpoint.pt"),
    ("config-not-json", "config.json"), ("config-list", "config.json"), ("config-population", "checkpoint.pt"),
    ("no-checkpoint", "--restart"),
])
def test_a_damaged_run_folder_is_named_and_left_as_it_is(tmp_path, capsys, damage, needle):
    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    out = tmp_path / "run"
    cfg = ExperimentConfig.from_dict(dict(population=2, iterations=3, steps_per_iteration=32, eval_episodes=1,
                                          num_workers=0, schedule="constant", alpha=[0.0, 0.1],
                                          env_kwargs={"max_episode_steps": 50},
                                          ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}))
    run(cfg, out, progress=False, stop_after=1, tensorboard=False)
    ckpt, conf = out / "checkpoint.pt", out / "config.json"
    if damage == "truncate":
        ckpt.write_bytes(ckpt.read_bytes()[:1000])
    elif damage == "empty":
        ckpt.write_bytes(b"")
    elif damage == "garbage":
        ckpt.write_bytes(os.urandom(5000))
    elif damage == "config-not-json":
        conf.write_text("{not json")
    elif damage == "config-list":
        conf.write_text("[1, 2]")
    elif damage == "config-population":
        d = json.loads(conf.read_text())
        d["population"] = 3
        d["alpha"] = [0.0, 0.1]
        conf.write_text(json.dumps(d))
    elif damage == "no-checkpoint":
        ckpt.unlink()
    before = snapshot(out)
    refused(capsys, ["train", "--resume", str(out), "--quiet", "--no-tensorboard"], needle)
    assert snapshot(out) == before


def test_restart_starts_a_run_without_checkpoint_over(tmp_path, capsys, finished_run):
    out = _copy_run(finished_run, tmp_path / "run")
    (out / "checkpoint.pt").unlink()
    assert main(["train", "--resume", str(out), "--restart", "--quiet", "--no-tensorboard"]) == 0

    def no_clock(path):
        import csv

        with open(path, newline="") as f:
            return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]

    assert no_clock(out / "results.csv") == no_clock(finished_run / "results.csv")


def test_resuming_a_finished_run_changes_no_file(tmp_path, capsys, finished_run):
    out = _copy_run(finished_run, tmp_path / "run")
    before = snapshot(out)
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0
    after = snapshot(out)
    after.pop(".lock", None)
    assert after == before
    assert "already finished" in capsys.readouterr().err


def test_ray_options_without_ray_backend_and_restart_without_resume_are_refused(tmp_path, capsys, finished_run):
    # (resuming on the other backend is allowed: the results do not depend on it; tests/test_ray_executor.py)
    out = _copy_run(finished_run, tmp_path / "run")
    before = snapshot(out)
    refused(capsys, ["train", "--resume", str(out), "--actors", "2"], "--actors", "--backend ray")
    refused(capsys, ["train", *TINY_FLAGS, "--restart", "--out", str(tmp_path / "new")], "--restart")
    refused(capsys, ["train", "--resume", str(tmp_path / "nothing-here")], "nothing-here")
    assert snapshot(out) == before and not (tmp_path / "new").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_an_unwritable_out_is_one_line(tmp_path, capsys):  # pragma: no cover - CI runs as root
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    refused(capsys, ["train", *TINY_FLAGS, "--out", str(ro / "run")], str(ro))


def test_an_out_below_a_file_or_in_proc_is_one_line(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    refused(capsys, ["train", *TINY_FLAGS, "--out", str(f / "run")], str(f))
    refused(capsys, ["train", *TINY_FLAGS, "--out", "/proc/assistrl-run"], "/proc")
    assert f.read_text() == "x"


def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(tmp_path, capsys, monkeypatch):
    from assistrl.run import atomic

    real = os.replace
    calls = {"n": 0}

    def replace(src, dst):
        calls["n"] += 1
        if str(dst).endswith("checkpoint.pt"):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    out = tmp_path / "run"
    refused(capsys, ["train", *TINY_FLAGS, "--out", str(out)], "disk is full", "checkpoint.pt")
    leftovers = [p.name for p in out.rglob("*")] if out.exists() else []
    assert not [n for n in leftovers if ".tmp" in n], leftovers


# ------------------------------------------------------------------------------ processes and signals
_HOLD = """
import sys, time
from pathlib import Path
from assistrl.run.lock import lock_run_folder
f = lock_run_folder(Path(sys.argv[1]))
print("locked", flush=True)
time.sleep(60)
"""


def test_a_second_writer_is_refused_at_once_naming_the_holder(tmp_path, capsys, finished_run):
    out = _copy_run(finished_run, tmp_path / "run")
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = snapshot(out)
        t = time.monotonic()
        line = refused(capsys, ["train", "--resume", str(out), "--quiet"], "in use", str(holder.pid))
        assert time.monotonic() - t < 10, line
        refused(capsys, ["train", *TINY_FLAGS, "--out", str(out)], "in use")
        assert snapshot(out) == before
    finally:
        holder.kill()
        holder.wait()
    # the OS released the lock with the process: the folder is free again
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0


_WORKERS = """
import time
from assistrl.trainer.population_env import PopulationVecEnv
from assistrl.trainer.vec_env import EnvSpec
a = PopulationVecEnv(EnvSpec("LunarLander-v3"), 4, num_workers=2)
b = PopulationVecEnv(EnvSpec("LunarLander-v3"), 4, num_workers=2, autoreset=False)
print(" ".join(str(p.pid) for p in a._procs + b._procs), flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_die_with_their_parent(sig):
    p = subprocess.Popen([sys.executable, "-c", _WORKERS], stdout=subprocess.PIPE, text=True)
    pids = [int(x) for x in p.stdout.readline().split()]
    assert len(pids) == 4 and all(_alive(q) for q in pids)
    os.kill(p.pid, sig)
    p.wait()
    assert not ended(pids)


def _train_cmd(out: Path, iterations: int = 40) -> list[str]:
    flags = list(TINY_FLAGS)
    flags[flags.index("--iterations") + 1] = str(iterations)
    flags[flags.index("--num-workers") + 1] = "2"
    flags[flags.index("--population") + 1] = "4"
    flags[flags.index("--alpha") + 1: flags.index("--alpha") + 3] = ["0", "0.1"]
    return [sys.executable, "-m", "assistrl.cli", "train", *flags, "--out", str(out)]


@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_sigint_keep_the_last_checkpoint_and_say_how_to_resume(tmp_path, sig, status):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    def own_group():  # a process group of its own (what a terminal gives a command), Ctrl-C not ignored
        os.setpgrp()
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    # held inside iteration 1 (tests/holding.py): iteration 0's checkpoint is on disk
    p = start_held(_train_cmd(out), 1, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=own_group)
    assert (out / "checkpoint.pt").exists()
    # SIGINT goes to the whole process group, as Ctrl-C does
    os.killpg(p.pid, sig) if sig == signal.SIGINT else os.kill(p.pid, sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == status, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert f"assistrl train --resume {out}" in err.strip().splitlines()[-1]
    from assistrl.run.checkpoint import load_checkpoint

    assert load_checkpoint(out / "checkpoint.pt")["rows"]  # the last finished iteration is kept


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


# ------------------------------------------------------------------------------ non-finite members
def _register_nan_env():
    """A test environment: CartPole whose members trained with alpha >= 0.5 get NaN observations and
    rewards from step 20 of every episode on (below 0.5 it is plain CartPole)."""
    import gymnasium as gym
    import numpy as np

    import assistrl
    from assistrl.assist.base import Assist

    class PoisonAssist(Assist):
        dim = 0

        def before_step(self, env, action, alpha):
            env.poisoned = alpha >= 0.5
            return action

    class NaNAfter(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            self.t = 0

        def reset(self, **kw):
            self.t = 0
            return self.env.reset(**kw)

        def step(self, action):
            obs, r, term, trunc, info = self.env.step(action)
            self.t += 1
            if getattr(self.env.unwrapped, "poisoned", False) and self.t >= 20:
                obs, r = obs * np.nan, float("nan")
            return obs, r, term, trunc, info

    assistrl.register_assist("PoisonedCartPole-v1", PoisonAssist,
                             make_env=lambda **kw: NaNAfter(gym.make("CartPole-v1", **kw)), overwrite=True)


NAN_SPEC = dict(env="PoisonedCartPole-v1", population=4, iterations=3, steps_per_iteration=64, eval_episodes=2,
                num_workers=0, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1}, seed=3)


def test_a_member_that_goes_nan_fails_alone_and_its_neighbours_are_untouched(tmp_path):
    """Member 1 is fed NaN observations and rewards: its eval_return and train_return are empty (never a
    made-up number), and the other members' rows are exactly those of a run where member 1 is healthy."""
    import pandas as pd

    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    _register_nan_env()
    tables = {}
    for name, alpha1 in (("poisoned", 0.9), ("healthy", 0.4)):
        spec = dict(NAN_SPEC, schedule="constant", alpha=[0.0, alpha1, 0.0, 0.1])
        out = run(ExperimentConfig.from_dict(spec), tmp_path / name, progress=False, tensorboard=False, stop_after=2)
        run(None, out, resume=True, progress=False, tensorboard=False)  # the failed mark survives a resume
        tables[name] = pd.read_csv(out / "results.csv").drop(columns="wall_time_s")
    bad = tables["poisoned"]
    assert bad[bad.member == 1].eval_return.isna().all() and bad[bad.member == 1].train_return.isna().all()
    assert tables["healthy"].eval_return.notna().all()
    others = [t[t.member != 1].reset_index(drop=True) for t in (bad, tables["healthy"])]
    pd.testing.assert_frame_equal(others[0].drop(columns="alpha"), others[1].drop(columns="alpha"))


def test_pbt_replaces_a_failed_member(tmp_path):
    import pandas as pd

    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    _register_nan_env()
    # initial alphas log-uniform on [0.3, 1]: some members start poisoned (>= 0.5), some do not
    spec = dict(NAN_SPEC, schedule="pbt", pbt={"init_low": 0.3, "low": 0.3, "high": 1.0, "quantile_fraction": 0.25,
                                               "resample_probability": 0.0})
    out = run(ExperimentConfig.from_dict(spec), tmp_path / "run", progress=False, tensorboard=False)
    rows = pd.read_csv(out / "results.csv")
    first = rows[rows.iteration == 0]
    assert first.eval_return.isna().any() and first.eval_return.notna().any(), "seed 3 must start mixed"
    lineage = pd.read_csv(out / "lineage.csv")
    cloned = set(lineage[lineage.iteration == 0].member)
    # the bottom quarter (1 of 4) is a failed member, ranked below every real score, and it is replaced
    assert cloned and cloned <= set(first[first.eval_return.isna()].member)
    assert rows[rows.iteration == 0].cloned_from.notna().sum() == len(cloned)


# ------------------------------------------------------------------------ the Python API and analysis
def test_train_refuses_an_empty_out_in_one_line_as_the_cli_does(tmp_path, monkeypatch):
    import assistrl

    monkeypatch.chdir(tmp_path)
    for out in ("", "  "):
        with pytest.raises(assistrl.AssistRLError, match=r"out = .* is not allowed: must be the path of the run "):
            assistrl.train(out=out, progress=False)
    assert list(tmp_path.iterdir()) == []


def _all_failed_copy(src: Path, dst: Path) -> Path:
    """A copy of the run folder ``src`` in which every member failed at every iteration."""
    import shutil

    import pandas as pd

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("*.pt", "tb"))
    table = pd.read_csv(dst / "results.csv", dtype=str, keep_default_na=False)
    table[["train_return", "eval_return", "eval_success", "train_success"]] = ""
    table["failed"] = "1"
    table.to_csv(dst / "results.csv", index=False)
    (dst / "episodes.csv").unlink(missing_ok=True)
    return dst


def test_best_member_of_a_run_whose_members_all_failed_is_one_line(finished_run, tmp_path):
    import assistrl

    run = assistrl.load(_all_failed_copy(finished_run, tmp_path / "failed"))
    with pytest.raises(assistrl.AssistRLError, match="no member has a finite evaluation return") as err:
        run.best_member()
    assert "\n" not in str(err.value)


def test_report_and_plot_of_an_all_nan_run_print_only_their_own_lines(finished_run, tmp_path, capfd):
    folder = _all_failed_copy(finished_run, tmp_path / "failed")
    assert main(["report", str(folder), "--out", str(tmp_path / "REPORT.md")]) == 0
    assert main(["plot", str(folder), "--out", str(tmp_path)]) == 0
    out, err = capfd.readouterr()
    assert err == "" and "Warning" not in out


def test_resume_names_the_hand_edited_rows_it_rewrites(tmp_path, capsys):
    import pandas as pd

    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    out = tmp_path / "run"
    spec = dict(population=2, iterations=3, steps_per_iteration=32, eval_episodes=1, num_workers=0,
                schedule="constant", alpha=[0.0, 0.1], env_kwargs={"max_episode_steps": 50},
                ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})
    run(ExperimentConfig.from_dict(spec), out, progress=False, tensorboard=False, stop_after=2)
    edited = pd.read_csv(out / "results.csv", dtype=str, keep_default_na=False)
    kept = edited.loc[1, "eval_return"]
    edited.loc[1, "eval_return"] = "999.0"
    edited.to_csv(out / "results.csv", index=False)
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0
    err = capsys.readouterr().err
    assert "1 row(s)" in err and "repeat 0 iteration 0 member 1" in err and "rewritten from the checkpoint" in err
    assert "results.csv" in err
    assert pd.read_csv(out / "results.csv", dtype=str, keep_default_na=False).loc[1, "eval_return"] == kept
    # a finished run is left as it is, and says nothing of rows it does not rewrite
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0
    assert "differ" not in capsys.readouterr().err


def _stopped_evidence_run(out):
    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    spec = dict(population=4, iterations=4, steps_per_iteration=32, eval_episodes=4, num_workers=0,
                schedule="pbt", pbt={"selection": "evidence"}, env_kwargs={"max_episode_steps": 50},
                ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1})
    run(ExperimentConfig.from_dict(spec), out, progress=False, tensorboard=False, stop_after=2)


@pytest.mark.parametrize("table,edit", [
    ("episodes.csv", "value"), ("selection.csv", "value"), ("metrics.csv", "value"),
    ("selection.csv", "append"), ("results.csv", "append"), ("lineage.csv", "append"),
])
def test_resume_names_every_table_it_rewrites_or_drops_rows_of(tmp_path, capsys, table, edit):
    """A value edited in, or a row appended to, any table a checkpoint holds is named on resume in one line
    per table (the file, the line, what happens to it), and the table is the checkpoint's again."""
    out = tmp_path / "run"
    _stopped_evidence_run(out)
    path = out / table
    original = path.read_text()
    lines = original.splitlines()
    if edit == "value":
        cells = lines[1].split(",")
        cells[-1] = "12345.5" if table != "selection.csv" else cells[-1] + "1"
        lines[1] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
    else:
        path.write_text(original + (lines[-1] if len(lines) > 1 else ",".join(["0"] * len(lines[0].split(",")))) + "\n")
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if str(path) in ln]
    assert len(err) == 1, err
    if edit == "value":
        assert "1 row(s) differ from checkpoint.pt (line 2" in err[0] and "rewritten from the checkpoint" in err[0]
    else:
        assert f"1 row(s) after line {len(lines)} are not in checkpoint.pt and are dropped" in err[0], err[0]
    assert path.read_text().startswith(original.splitlines()[0])


def test_resume_refuses_a_config_json_edited_since_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    _stopped_evidence_run(out)
    cfg = json.loads((out / "config.json").read_text())
    cfg["pbt"]["selection"] = "paper"
    (out / "config.json").write_text(json.dumps(cfg))
    before = snapshot(out)
    line = refused(capsys, ["train", "--resume", str(out), "--quiet"], "pbt.selection = 'paper'",
                   "checkpoint.pt was trained with pbt.selection = 'evidence'")
    assert "restore config.json" in line
    assert snapshot(out) == before


@pytest.mark.parametrize("how", ["api-path", "api-dot", "cli-dot", "cli-dot-slash"])
def test_a_run_folder_that_is_the_current_folder_is_refused(tmp_path, monkeypatch, capsys, how):
    import pathlib

    import assistrl

    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.txt").write_text("the user's own file")
    before = snapshot(tmp_path)
    if how.startswith("api"):
        with pytest.raises(assistrl.AssistRLError, match="is the current folder"):
            assistrl.train(out=pathlib.Path("") if how == "api-path" else ".", iterations=1)
    else:
        refused(capsys, ["train", *TINY_FLAGS, "--out", "." if how == "cli-dot" else "./"], "the current folder")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("figure", ["her-pick", "mountaincar-discrete"])
def test_reproduce_into_an_empty_out_is_refused(tmp_path, monkeypatch, capsys, figure):
    monkeypatch.chdir(tmp_path)
    refused(capsys, ["reproduce", figure, "--budget", "quick", "--out", ""], "--out ''", "default: runs")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sets,needle", [
    (["pbt.selection=paper", "pbt.test=welch"], "pbt.test = 'welch' is not allowed with pbt.selection = 'paper'"),
    (["pbt.selection=paper", "pbt.level=0.2"], "pbt.level = 0.2 is not allowed with pbt.selection = 'paper'"),
    (["pbt.selection=paper", "pbt.evidence_window=5"], "pbt.evidence_window = 5 is not allowed with pbt.selection"),
    (["pbt.test=welch"], "eval_episodes = 1 is not allowed: must be >= 4 with pbt.selection = 'evidence'"),
])
def test_an_option_of_the_evidence_rule_is_never_recorded_and_ignored(tmp_path, capsys, sets, needle):
    """An evidence-rule option under the paper rule is refused; one given without naming a rule names the
    evidence rule (and too few evaluation episodes for it are refused, not run under the paper rule)."""
    out = tmp_path / "run"
    flags = list(TINY_FLAGS)
    i = flags.index("--schedule")
    flags[i:i + 5] = ["--schedule", "pbt"]  # PBT, without the constant schedule's alphas
    argv = ["train", *flags, "--out", str(out)]
    for s in sets:
        argv += ["--set", s]
    refused(capsys, argv, needle)
    assert not out.exists()
