"""A write that fails in the middle of a run (a full disk, a read-only or vanished folder), from any
writer, the TensorBoard thread included: one line naming the run folder and the resume command, no
traceback, the last checkpoint intact, and the resumed run ends as the run left alone. A temporary file
left by a process killed in the middle of a write is removed at the next start."""

from __future__ import annotations

import csv
import errno
import os
import shutil
from pathlib import Path

import pytest

from assistrl.cli import main
from assistrl.run import atomic, json_files

FLAGS = ["--population", "2", "--iterations", "4", "--steps-per-iteration", "32", "--eval-episodes", "1",
         "--num-workers", "0", "--schedule", "constant", "--alpha", "0", "0.1",
         "--set", "env_kwargs.max_episode_steps=50", "--set", "ppo.num_envs=2", "--set", "ppo.num_minibatches=2",
         "--set", "ppo.update_epochs=1", "--quiet"]


def table(out: Path, name: str = "results.csv") -> list[dict]:
    with open(out / name, newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_time_s", "steps_per_s")} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "run"
    assert main(["train", *FLAGS, "--no-tensorboard", "--out", str(out)]) == 0
    return out


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def resumed_equals_reference(out: Path, reference: Path) -> None:
    from assistrl.run.checkpoint import load_checkpoint

    assert load_checkpoint(out / "checkpoint.pt")["rows"]  # the last checkpoint is intact
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0
    for name in ("results.csv", "lineage.csv", "metrics.csv"):
        assert table(out, name) == table(reference, name), name


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
@pytest.mark.parametrize("target", ["checkpoint.pt", "results.csv", "metrics.csv"])
def test_a_write_error_mid_run_is_one_line_naming_the_folder_and_the_resume(tmp_path, capsys, monkeypatch,
                                                                             reference, code, target):
    out = tmp_path / "run"
    real, writes = atomic.os.replace, {"n": 0}

    def replace(src, dst):  # the third write of ``target`` fails (after two finished iterations)
        if str(dst).endswith(target):
            writes["n"] += 1
            if writes["n"] == 3:
                raise OSError(code, os.strerror(code))
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    assert main(["train", *FLAGS, "--no-tensorboard", "--out", str(out)]) == 2
    line = one_line(capsys)
    assert f"the run folder {out} keeps its last checkpoint" in line, line
    assert f"continue with assistrl train --resume {out}" in line and "--out" not in line, line
    assert str(out / target) in line and "b'" not in line, line
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]
    monkeypatch.undo()
    resumed_equals_reference(out, reference)


def test_a_tensorboard_write_error_is_one_line_without_the_threads_traceback(tmp_path, capsys, monkeypatch,
                                                                            reference):
    from tensorboard.summary.writer import record_writer

    out = tmp_path / "run"
    real, writes = record_writer.RecordWriter.write, {"n": 0}

    def write(self, data):  # runs on TensorBoard's writer thread
        writes["n"] += 1
        if writes["n"] > 30:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, data)

    monkeypatch.setattr(record_writer.RecordWriter, "write", write)
    assert main(["train", *FLAGS, "--out", str(out)]) == 2
    line = one_line(capsys)
    assert "the disk is full" in line and f"{out / 'tb'}" in line and "b'" not in line, line
    assert f"continue with assistrl train --resume {out}" in line, line
    monkeypatch.undo()
    resumed_equals_reference(out, reference)


def test_a_run_folder_removed_mid_run_is_named(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    real, writes = atomic.os.replace, {"n": 0}

    def replace(src, dst):
        writes["n"] += 1
        if str(dst).endswith("results.csv") and (out / "checkpoint.pt").exists() and writes["n"] > 6:
            shutil.rmtree(out)  # the folder vanishes (removed, or its disk unmounted)
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    assert main(["train", *FLAGS, "--no-tensorboard", "--out", str(out)]) == 2
    line = one_line(capsys)
    assert f"the run folder {out} is gone" in line and f"assistrl train --resume {out}" in line, line


def test_stale_temporary_files_are_removed_at_the_next_start(tmp_path, reference):
    from assistrl.driver.experiment import run
    from assistrl.spec.config import ExperimentConfig

    out = tmp_path / "run"
    assert main(["train", *FLAGS, "--no-tensorboard", "--out", str(out), "--iterations", "4"]) == 0
    # a run cut after 2 iterations, with a checkpoint write of a killed process left behind
    cfg = ExperimentConfig.from_dict(json_files.read_run_config(out), recorded=True)
    cut = tmp_path / "cut"
    run(cfg, cut, progress=False, tensorboard=False, stop_after=2)
    stale = [atomic.temporary_name(cut / "checkpoint.pt", 4_000_000),  # no such pid
             atomic.temporary_name(cut / "results.csv", os.getppid())]  # a live pid, but the lock is ours
    for p in stale:
        p.write_bytes(b"half a file")
    keep = cut / ".notes.tmp1"  # not a run file's temporary: left alone
    keep.write_text("mine")
    run(None, cut, resume=True, progress=False, tensorboard=False)
    assert not [p for p in stale if p.exists()] and keep.read_text() == "mine"
    assert table(cut) == table(reference)
