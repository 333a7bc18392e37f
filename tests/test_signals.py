"""SIGTERM the way schedulers send it: ``timeout``, ``docker stop``, Slurm and ``kill -- -PGID`` signal the
whole process group. The environment workers ignore it, the parent handles it once (one line, exit 143,
the resume command), and ``--resume`` then ends with the results of the run left alone; on the Ray backend
too, whose own handler would abort the driver."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from holding import ended, start_held, without_hold_line

from assistrl.cli import main

# two environment workers (the processes that must not print tracebacks), a few quick iterations
FLAGS = ["--population", "2", "--iterations", "5", "--steps-per-iteration", "32", "--eval-episodes", "1",
         "--num-workers", "2", "--schedule", "constant", "--alpha", "0", "0.1",
         "--set", "env_kwargs.max_episode_steps=50", "--set", "ppo.num_envs=2", "--set", "ppo.num_minibatches=2",
         "--set", "ppo.update_epochs=1", "--quiet", "--no-tensorboard"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def table(out: Path, name: str = "results.csv") -> list[dict]:
    """A run table without its wall-clock column (the one thing a resume changes)."""
    with open(out / name, newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_time_s", "steps_per_s")} for r in csv.DictReader(f)]


def terminate_group_mid_run(out: Path, extra: list[str]) -> tuple[int, str]:
    """Start ``assistrl train`` as the leader of a process group of its own (setsid), SIGTERM that group
    while it holds inside iteration 1, and return the exit status and stderr."""
    cmd = [sys.executable, "-m", "assistrl.cli", "train", *FLAGS, *extra, "--out", str(out)]
    # held inside iteration 1 (tests/holding.py): iteration 0's checkpoint is on disk
    p = start_held(cmd, 1, stderr=subprocess.PIPE, text=True, env=ENV, preexec_fn=os.setsid)
    try:
        os.killpg(p.pid, signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return p.returncode, err


def _one_resume_line(err: str, out: Path) -> None:
    assert "ASSISTRL_HOLD" in err  # the held run said it held
    lines = [ln for ln in without_hold_line(err).splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Terminated" not in lines[0].split(":")[0]
    assert f"assistrl train --resume {out}" in lines[0] and "SIGTERM" in lines[0]


@pytest.mark.slow
def test_sigterm_to_the_process_group_is_one_line_and_resume_finishes_the_run(tmp_path):
    ref = tmp_path / "ref"
    assert main(["train", *FLAGS, "--out", str(ref)]) == 0
    out = tmp_path / "cut"
    status, err = terminate_group_mid_run(out, [])
    assert status == 143, err
    _one_resume_line(err, out)
    from assistrl.run.checkpoint import load_checkpoint

    done = len(load_checkpoint(out / "checkpoint.pt")["rows"]) // 2
    assert done == 1, f"the signal should land inside iteration 1, {done} iterations were done"
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0
    for name in ("results.csv", "lineage.csv", "metrics.csv"):
        assert table(out, name) == table(ref, name), name


def _processes_of_sid(sid: int) -> list[int]:
    """The live processes whose SID (field 6 of ``/proc/PID/stat``) is ``sid``: every process the CLI
    started with ``setsid`` started in turn, Ray's included."""
    pids = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if fields[0] != "Z" and int(fields[3]) == sid:
            pids.append(int(d))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_on_the_ray_backend_keeps_the_checkpoint_stops_ray_and_resumes(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]'")
    ref = tmp_path / "ref"
    assert main(["train", *FLAGS, "--out", str(ref)]) == 0  # local: the results do not depend on the backend
    out = tmp_path / "cut"
    cmd = [sys.executable, "-m", "assistrl.cli", "train", *FLAGS, "--backend", "ray", "--out", str(out)]
    p = start_held(cmd, 1, stderr=subprocess.PIPE, text=True, env=ENV, preexec_fn=os.setsid)
    try:
        os.killpg(p.pid, signal.SIGTERM)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 143, err
        _one_resume_line(err, out)
        assert not ended(_processes_of_sid(p.pid)), "Ray's processes outlived the run by 60 s"
        assert not _processes_of_sid(p.pid), "Ray's processes outlived the run"
    finally:
        left = _processes_of_sid(p.pid)
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    assert main(["train", "--resume", str(out), "--quiet", "--no-tensorboard"]) == 0
    for name in ("results.csv", "lineage.csv", "metrics.csv"):
        assert table(out, name) == table(ref, name), name


def test_a_diverted_core_log_leaves_python_lines_on_the_terminal_and_comes_back_at_shutdown(tmp_path):
    """What Ray's C++ core writes to descriptor 2 while a run stops goes to Ray's log folder; the run's own
    line (Python's ``sys.stderr``) still reaches the terminal, and after :func:`shutdown` descriptor 2 is
    the terminal again."""
    script = (
        "import os, sys\n"
        "from assistrl.executors import ray as r\n"
        "assert r.divert_core_log() is None  # no Ray started here: nothing to divert\n"
        "fds = len(os.listdir('/proc/self/fd'))\n"
        f"assert r.divert_core_log({str(tmp_path / 'missing')!r}) is None  # an unwritable folder\n"
        "assert len(os.listdir('/proc/self/fd')) == fds and not r._DIVERTED  # nothing leaked, nothing held\n"
        f"target = r.divert_core_log({str(tmp_path)!r})\n"
        "assert target is not None and r.divert_core_log() is None  # once per stop\n"
        "os.write(2, b'[E core] actor_task_submitter.cc: CANCELLED\\n')\n"
        "print('assistrl train: terminated (SIGTERM)', file=sys.stderr)\n"
        "r.shutdown()\n"
        "os.write(2, b'after shutdown\\n')\n"
    )
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=ENV, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == ["assistrl train: terminated (SIGTERM)", "after shutdown"]
    from assistrl.executors.ray import STOP_LOG

    assert (tmp_path / STOP_LOG).read_text() == "[E core] actor_task_submitter.cc: CANCELLED\n"


def test_a_diverted_core_log_leaves_a_python_stream_that_is_not_descriptor_2_alone(tmp_path):
    import io

    from assistrl.executors import ray as r

    before, buf = sys.stderr, io.StringIO()
    sys.stderr = buf
    try:
        assert r.divert_core_log(tmp_path) == tmp_path / r.STOP_LOG
        assert sys.stderr is buf  # a capture keeps what the run prints
        print("assistrl train: terminated (SIGTERM)", file=sys.stderr)
        r._restore_stderr()  # what shutdown() ends with (a Ray another test left running here stays up)
        assert sys.stderr is buf and not r._DIVERTED
    finally:
        sys.stderr = before
    assert buf.getvalue() == "assistrl train: terminated (SIGTERM)\n"


def _living_descendants(root: int) -> dict[int, str]:
    """``{pid: start time}`` of every descendant of ``root`` that is not a zombie, from ``/proc``."""
    parent, start = {}, {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            text = Path(f"/proc/{name}/stat").read_text(errors="replace")
        except OSError:
            continue
        fields = text[text.rfind(")") + 2:].split()
        if fields[0] != "Z":
            parent[int(name)], start[int(name)] = int(fields[1]), fields[19]
    out, todo = {}, [root]
    while todo:
        node = todo.pop()
        for pid, ppid in parent.items():
            if ppid == node and pid not in out:
                out[pid] = start[pid]
                todo.append(pid)
    return out


def _still_alive(procs: dict[int, str]) -> list[int]:
    alive = []
    for pid, started in procs.items():
        try:
            text = Path(f"/proc/{pid}/stat").read_text(errors="replace")
        except OSError:
            continue
        fields = text[text.rfind(")") + 2:].split()
        if fields[0] != "Z" and fields[19] == started:
            alive.append(pid)
    return alive


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the watchdog reads /proc")
@pytest.mark.parametrize("point", [1, "ray-started"])
def test_a_ray_this_run_started_does_not_outlive_a_sigkilled_driver(tmp_path, point):
    """SIGKILL leaves the driver no time to stop Ray: the watchdog it started (executors/reaper.py) ends
    Ray's agents, which would otherwise be reparented to init and linger for tens of seconds."""
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]'")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "assistrl.cli", "train", *FLAGS[:2], "--iterations", "200", *FLAGS[4:],
           "--backend", "ray", "--out", str(out)]
    # held inside iteration 1, or as soon as ray.init has returned (Ray's agents up, no actor yet: the driver
    # start-up's window), after the driver's watchdog, started before ray.init, has recorded Ray's processes
    p = start_held(cmd, point, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=ENV, preexec_fn=os.setsid)
    procs: dict[int, str] = {}
    try:
        procs = _living_descendants(p.pid)
        assert len(procs) >= 3  # Ray's GCS, raylet, agents, (the actor,) the watchdog
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        ended(_still_alive(procs), bound=30)
        assert not _still_alive(procs), "Ray's processes outlived the SIGKILLed driver by 30 s"
    finally:
        for pid in _still_alive(procs):
            os.kill(pid, signal.SIGKILL)
