"""Input at the edges, each refused in one line naming the value and what is allowed: a run folder through a
symbolic link loop, a plugin that raises or exits, ``ASSISTRL_HOLD`` set by mistake, bad arguments of
``assistrl.resume``; and the Ray executor's pure choices (the cluster it joins, the processes its watchdog
ends)."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_bad_input import refused  # one line on stderr naming every needle, that line

import assistrl
from assistrl.cli import main

# a run small enough to finish in seconds
TINY_FLAGS = ["--population", "2", "--iterations", "2", "--steps-per-iteration", "32", "--eval-episodes", "1",
              "--num-workers", "0", "--schedule", "constant", "--alpha", "0", "0.1",
              "--set", "env_kwargs.max_episode_steps=50", "--set", "ppo.num_envs=2", "--set", "ppo.num_minibatches=2",
              "--set", "ppo.update_epochs=1", "--quiet", "--no-tensorboard"]


# ------------------------------------------------------------------------------ run folders
@pytest.mark.parametrize("flag", ["--out", "--resume"])
def test_a_run_folder_through_a_symlink_loop_is_one_line(tmp_path, monkeypatch, capsys, flag):
    monkeypatch.chdir(tmp_path)
    Path("loop").symlink_to("loop")
    value = "loop/run" if flag == "--out" else "loop"
    argv = ["train", *TINY_FLAGS, "--out", value] if flag == "--out" else ["train", "--resume", value]
    line = refused(capsys, argv, f"assistrl train: error: {flag} {value!r} is not allowed", "symbolic link loop")
    assert "RuntimeError" not in line
    with pytest.raises(ValueError, match=r"out = 'loop/run' is not allowed: it passes through a symbolic link loop"):
        assistrl.train(out="loop/run", iterations=1)
    with pytest.raises(ValueError, match=r"'loop' is not allowed: it passes through a symbolic link loop"):
        assistrl.resume("loop")


# ------------------------------------------------------------------------------ plugins
#: a plugin module's text that fails on import, by what it raises
BROKEN = {"RuntimeError": "raise RuntimeError('the plugin is broken')\n",
          "SyntaxError": "def register(:\n",
          "SystemExit": "import sys\nsys.exit(3)\n"}


@pytest.fixture
def plugin_dir(tmp_path, monkeypatch) -> Path:
    """A folder on sys.path for plugin modules written by the test (no bytecode: a rewritten module is read again)."""
    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr("sys.dont_write_bytecode", True)
    return site


def _write_plugin(site: Path, name: str, text: str) -> None:
    import importlib
    import sys

    (site / f"{name}.py").write_text(text)
    sys.modules.pop(name, None)
    importlib.invalidate_caches()


@pytest.mark.parametrize("kind", sorted(BROKEN))
def test_a_plugin_named_with_import_that_fails_is_one_line_naming_it(plugin_dir, tmp_path, capsys, kind):
    _write_plugin(plugin_dir, "edge_broken_plugin", BROKEN[kind])
    refused(capsys, ["train", *TINY_FLAGS, "--out", str(tmp_path / "run"), "--import", "edge_broken_plugin"],
            "assistrl train: error: plugin 'edge_broken_plugin', named by --import, cannot be imported", kind)
    assert not (tmp_path / "run").exists()


def test_a_recorded_plugin_that_now_fails_is_one_line_naming_it_in_every_reader(plugin_dir, tmp_path, capsys):
    import sys

    out = tmp_path / "run"
    _write_plugin(plugin_dir, "edge_recorded_plugin", "")
    assert main(["train", *TINY_FLAGS, "--out", str(out), "--import", "edge_recorded_plugin"]) == 0
    capsys.readouterr()
    for kind, text in BROKEN.items():
        for argv in (["report", str(out)], ["plot", str(out)], ["render", str(out)], ["train", "--resume", str(out)]):
            _write_plugin(plugin_dir, "edge_recorded_plugin", text)
            refused(capsys, argv, f"assistrl {argv[0]}: error:", "plugin 'edge_recorded_plugin'", kind)
        _write_plugin(plugin_dir, "edge_recorded_plugin", text)
        with pytest.raises(ValueError, match=f"plugin 'edge_recorded_plugin'.*{kind}") as info:
            assistrl.load(out)
        assert "\n" not in str(info.value)
    assert "edge_recorded_plugin" not in sys.modules


def test_every_command_that_reads_a_run_accepts_import(plugin_dir, tmp_path, capsys):
    import sys

    out = tmp_path / "run"
    assert main(["train", *TINY_FLAGS, "--out", str(out)]) == 0
    for argv in (["report", str(out)], ["plot", str(out)], ["render", str(out), "--out", str(tmp_path / "ep.gif")]):
        _write_plugin(plugin_dir, "edge_reader_plugin", "IMPORTED = True\n")
        _write_plugin(plugin_dir, "edge_reader_plugin2", "IMPORTED = True\n")
        capsys.readouterr()
        code = main([*argv, "--import", "edge_reader_plugin", "--import=edge_reader_plugin2"])
        assert code == 0, capsys.readouterr().err
        assert sys.modules["edge_reader_plugin"].IMPORTED and sys.modules["edge_reader_plugin2"].IMPORTED
        with pytest.raises(SystemExit):
            main([argv[0], "--help"])
        assert "--import MODULE" in capsys.readouterr().out


# ------------------------------------------------------------------------------ ASSISTRL_HOLD
@pytest.mark.parametrize("value,needle", [
    ("1", "must be ITERATION:PATH"),
    ("soon:/tmp/held", "must be ITERATION:PATH"),
    ("3:/nonexistent/dir/f", "cannot write /nonexistent/dir/f (the folder /nonexistent/dir does not exist)"),
    ("2:{tmp}", "(it is a folder)"),
])
def test_a_bad_assistrl_hold_is_refused_when_the_run_starts(tmp_path, monkeypatch, capsys, value, needle):
    value = value.format(tmp=tmp_path)
    monkeypatch.setenv("ASSISTRL_HOLD", value)
    out = tmp_path / "run"
    line = refused(capsys, ["train", *TINY_FLAGS, "--out", str(out)], f"ASSISTRL_HOLD = {value!r}", needle)
    assert "unset it to run without holds" in line
    assert not out.exists()  # refused before the first iteration, not when it reaches the hold
    with pytest.raises(ValueError, match="ASSISTRL_HOLD"):
        assistrl.train(out=tmp_path / "api", progress=False, iterations=1)
    assert not (tmp_path / "api").exists()


def test_a_hold_whose_path_cannot_be_written_when_reached_names_assistrl_hold(tmp_path, monkeypatch):
    from assistrl.run import holdpoint

    monkeypatch.setattr(holdpoint, "_HELD", False)
    monkeypatch.setenv("ASSISTRL_HOLD", f"4:{tmp_path}/gone/held")  # its folder removed after the run started
    with pytest.raises(ValueError, match=r"ASSISTRL_HOLD = '4:.*/gone/held': cannot write .*gone/held"):
        holdpoint.hold_point(0, 4)


def test_a_hold_says_so_on_stderr_and_sigusr1_releases_it(tmp_path):
    import os
    import select
    import signal
    import subprocess
    import sys

    from holding import start_held

    out = tmp_path / "run"
    flags = list(TINY_FLAGS)
    flags[flags.index("--iterations") + 1] = "3"
    p = start_held([sys.executable, "-m", "assistrl.cli", "train", *flags, "--out", str(out)], 1,
                   stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    try:
        assert p.stderr is not None
        said = b""
        while b"\n" not in said and select.select([p.stderr], [], [], 30)[0]:  # written before the hold's line
            chunk = os.read(p.stderr.fileno(), 4096)
            if not chunk:
                break
            said += chunk
        line = said.decode().splitlines()[0] if said else ""
        assert "ASSISTRL_HOLD = '1:/dev/fd/" in line and "holds this run inside iteration 1" in line, said
        assert f"kill -USR1 {p.pid}" in line and "unset ASSISTRL_HOLD" in line, line
        p.send_signal(signal.SIGUSR1)
        rest = p.communicate(timeout=120)[1]
        assert p.returncode == 0, rest
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 3 * 2  # it went on to the end


# ------------------------------------------------------------------------------ assistrl.resume
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["train", *TINY_FLAGS, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("args,kwargs,needle", [
    ((3,), {}, "path = 3 is not allowed: must be the path of the run folder"),
    ((None,), {}, "path = None is not allowed: must be the path of the run folder"),
    (("afile.txt",), {}, "path = 'afile.txt' is not allowed: it is a file, not a folder"),
    (("afile.txt/run",), {}, "path = 'afile.txt/run' is not allowed: afile.txt is a file, not a folder"),
    (("RUN",), {"executor": "ray"}, "executor = 'ray' is not allowed: must be an ExecutorSpec"),
    (("RUN",), {"executor": {"backend": "ray"}}, "is not allowed: must be an ExecutorSpec"),
    (("RUN",), {"restart": "yes"}, "restart = 'yes' is not allowed: must be True or False"),
    (("RUN",), {"progress": None}, "progress = None is not allowed: must be True or False"),
    (("RUN",), {"tensorboard": 1}, "tensorboard = 1 is not allowed: must be True or False"),
    (("RUN",), {"device": 3}, "device = 3 is not allowed"),
])
def test_resume_refuses_every_bad_argument_in_one_line(finished_run, tmp_path, monkeypatch, args, kwargs, needle):
    import hashlib

    def snapshot(folder: Path) -> dict[str, str]:
        return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(folder.rglob("*")) if p.is_file()}

    monkeypatch.chdir(tmp_path)
    Path("afile.txt").write_text("the user's own file")
    before = snapshot(finished_run)
    args = tuple(finished_run if a == "RUN" else a for a in args)
    with pytest.raises(ValueError) as info:
        assistrl.resume(*args, **kwargs)
    assert isinstance(info.value, assistrl.AssistRLError) and needle in str(info.value), str(info.value)
    assert "\n" not in str(info.value)
    assert snapshot(finished_run) == before and Path("afile.txt").read_text() == "the user's own file"


def test_a_file_as_run_folder_and_a_bad_executor_of_train_are_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    Path("afile.txt").write_text("the user's own file")
    for flag in ("--resume", "--out"):
        argv = ["train", flag, "afile.txt"] + (TINY_FLAGS if flag == "--out" else [])
        refused(capsys, argv, f"assistrl train: error: {flag} 'afile.txt' is not allowed: it is a file, not a folder")
    with pytest.raises(assistrl.AssistRLError, match="executor = 'ray' is not allowed: must be an ExecutorSpec"):
        assistrl.train(out="run", executor="ray", iterations=1)
    assert Path("afile.txt").read_text() == "the user's own file" and not Path("run").exists()


# ------------------------------------------------------------------------------ Ray: the cluster a run joins
@pytest.mark.parametrize("cli,environ,address", [
    (None, {}, "local"),  # a Ray of its own, never a cluster `ray start` left on the machine
    ("", {"RAY_ADDRESS": ""}, "local"),
    (None, {"RAY_ADDRESS": "10.0.0.2:6379"}, "10.0.0.2:6379"),
    (None, {"RAY_ADDRESS": "auto"}, "auto"),
    ("10.0.0.1:6379", {"RAY_ADDRESS": "10.0.0.2:6379"}, "10.0.0.1:6379"),  # --address first
    ("auto", {}, "auto"),
])
def test_the_ray_a_run_joins_is_the_one_it_was_told_to_join(cli, environ, address):
    from assistrl.executors.ray import _ray_address

    assert _ray_address(cli, environ) == address


def test_ray_init_is_asked_for_a_local_ray_unless_a_cluster_is_named(monkeypatch):
    from types import SimpleNamespace

    from assistrl.executors import ray as ray_executor
    from assistrl.spec.config import ExperimentConfig

    class Stop(Exception):
        pass

    calls: list[dict] = []

    def init(**kwargs):
        calls.append(kwargs)
        raise Stop

    fake = SimpleNamespace(is_initialized=lambda: False, init=init)
    monkeypatch.setattr(ray_executor, "require_ray", lambda: fake)
    monkeypatch.setattr(ray_executor, "check_address", lambda address: None)
    cfg = ExperimentConfig.from_dict({"population": 2, "iterations": 1})
    for environ, address in (({}, "local"), ({"RAY_ADDRESS": "10.0.0.2:6379"}, "10.0.0.2:6379")):
        monkeypatch.delenv("RAY_ADDRESS", raising=False)
        for k, v in environ.items():
            monkeypatch.setenv(k, v)
        with pytest.raises(Stop):
            ray_executor.RayExecutor(cfg, 0)
        assert calls[-1]["address"] == address
    assert ray_executor._REAPER is None  # the watchdog of the Ray that did not start is stopped


def test_a_ray_address_from_the_environment_is_checked_naming_it(monkeypatch):
    from assistrl.executors.ray import check_address

    monkeypatch.setenv("RAY_ADDRESS", "nowhere")
    with pytest.raises(ValueError, match=r"RAY_ADDRESS = 'nowhere' is not allowed: give HOST:PORT"):
        check_address(None)
    with pytest.raises(ValueError, match=r"--address 'nowhere2' is not allowed"):
        check_address("nowhere2")


# ------------------------------------------------------------------------------ Ray: the processes its watchdog ends
SITE = "/venv/lib/python3.11/site-packages"


@pytest.mark.parametrize("argv", [
    ["/usr/bin/python3", "-u", f"{SITE}/ray/_private/runtime_env/agent/main.py", "--node-ip-address=10.0.0.1"],
    ["/usr/bin/python3", "-u", f"{SITE}/ray/dashboard/agent.py", "--node-ip-address=10.0.0.1"],
    ["python3", "-X", "faulthandler", "-u", f"{SITE}/ray/dashboard/agent.py"],  # the script past argv[2]
    [f"{SITE}/ray/core/src/ray/gcs/gcs_server", "--gcs_server_port=6379"],
    [f"{SITE}/ray/core/src/ray/raylet/raylet", "--raylet_socket_name=/tmp/ray/raylet"],
    ["/usr/bin/python3", f"{SITE}/ray/_private/workers/default_worker.py", "--node-ip-address=10.0.0.1"],
    ["ray::RuntimeEnvAgent"],
    ["ray::ShardActor.call"],
])
def test_the_watchdog_knows_a_ray_process_before_it_renames_itself(argv):
    from assistrl.executors.reaper import _is_ray

    assert _is_ray(argv)


@pytest.mark.parametrize("argv", [
    [],
    ["/usr/bin/python3", "-m", "assistrl.cli", "train", "--out", "/data/ray/run"],
    ["/usr/bin/python3", "-c", "from multiprocessing.forkserver import main; main(3, 4)"],
    ["/bin/sh", "-c", "sleep 1"],
])
def test_the_watchdog_leaves_other_processes_alone(argv):
    from assistrl.executors.reaper import _is_ray

    assert not _is_ray(argv)


# ------------------------------------------------------------------------------ Ray: actors that cannot build
UNBUILDABLE = '''
from typing import ClassVar

from assistrl.algorithms import Algorithm, register_algorithm
from assistrl.trainer.ppo import PPOConfig, PPOPopulation


class UnbuildableConfig(PPOConfig):
    _label: ClassVar[str] = "unbuildable"


class UnbuildablePopulation(PPOPopulation):
    def __init__(self, *args, **kwargs):
        raise RuntimeError("this algorithm cannot be built")


register_algorithm(Algorithm(name="unbuildable", config=UnbuildableConfig, population=UnbuildablePopulation,
                             metrics="assistrl.trainer.ppo:PPO_METRICS", default_steps=64,
                             memory="assistrl.trainer.ppo:estimate_memory"))
'''


@pytest.mark.slow
def test_ray_actors_that_cannot_build_the_algorithm_are_one_line_naming_the_cause(tmp_path):
    import os
    import subprocess
    import sys

    pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]'")
    site = tmp_path / "site"
    site.mkdir()
    (site / "unbuildable_algo.py").write_text(UNBUILDABLE)
    argv = ["train", *[a.replace("ppo.", "unbuildable.") for a in TINY_FLAGS], "--import", "unbuildable_algo",
            "--algo", "unbuildable", "--backend", "ray", "--actors", "2"]
    code = (  # the API, then the command line on the same Ray
        "import sys, assistrl\n"
        "from assistrl.cli import main\n"
        "from assistrl.executors import ExecutorSpec\n"
        "try:\n"
        "    assistrl.train(out='api', progress=False, tensorboard=False, plugins=['unbuildable_algo'],\n"
        "                   algo='unbuildable', population=2, iterations=1, steps_per_iteration=32,\n"
        "                   eval_episodes=1, num_workers=0, executor=ExecutorSpec('ray', actors=2))\n"
        "except assistrl.AssistRLError as exc:\n"
        "    print(type(exc.__cause__).__name__)\n"
        "    print(exc)\n"
        f"sys.exit(main({[*argv, '--out', 'cli']!r}))\n")
    env = {**os.environ, "PYTHONPATH": str(site)}
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    out = p.stdout.splitlines()
    assert out[:1] == ["ShardLost"] and len(out) == 2, p.stdout + p.stderr
    assert out[1] == "the Ray actor of shard 0 cannot build its members: RuntimeError: this algorithm cannot be built"
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0] == f"assistrl train: error: {out[1]}"
    assert not (tmp_path / "api").exists() and not (tmp_path / "cli").exists()
