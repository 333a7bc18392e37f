"""Extensions in every process a run uses (src/assistrl/plugins.py): the example plugin package
(examples/plugin, an assisted Pendulum-v1) installed as a distribution with an ``assistrl.plugins``
entry point, or named with ``--import``, trains, and each fresh process (``load``, ``render``,
``--resume``, ``report``, ``plot``, spawn shards, Ray actors) finds it again from ``config.json``; a
run whose plugin is missing is refused in one line naming it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "plugin" / "assistrl_pendulum"
TINY = ["--env", "Pendulum-v1", "--algo", "td3", "--population", "2", "--iterations", "2",
        "--steps-per-iteration", "40", "--eval-episodes", "1", "--num-workers", "0", "--schedule", "constant",
        "--alpha", "0", "1", "--set", "td3.learning_starts=20", "--set", "td3.batch_size=8",
        "--set", "td3.hidden_sizes=[8]", "--set", "env_kwargs.max_episode_steps=20", "--quiet", "--no-tensorboard"]


def _site(tmp_path: Path, entry_point: bool) -> Path:
    """A folder for PYTHONPATH with the example plugin; with ``entry_point`` also its distribution's
    metadata (what ``pip install examples/plugin`` writes), so that importlib.metadata finds the entry point."""
    site = tmp_path / "site"
    shutil.copytree(EXAMPLE, site / "assistrl_pendulum")
    if entry_point:
        info = site / "assistrl_pendulum-0.1.0.dist-info"
        info.mkdir()
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: assistrl-pendulum\nVersion: 0.1.0\n")
        (info / "entry_points.txt").write_text("[assistrl.plugins]\npendulum = assistrl_pendulum\n")
    return site


def rows(folder: Path) -> list[list[str]]:
    """``results.csv`` of ``folder`` without its clock column (the one thing a resume or backend changes)."""
    lines = (folder / "results.csv").read_text().splitlines()
    drop = lines[0].split(",").index("wall_time_s")
    return [[c for i, c in enumerate(r.split(",")) if i != drop] for r in lines]


def _run(args: list[str], site: Path | None, cwd: Path, check: bool = True, code: str | None = None):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if site is not None:
        env["PYTHONPATH"] = str(site)
    cmd = [sys.executable, "-c", code] if code is not None else [sys.executable, "-m", "assistrl.cli", *args]
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    if check:
        assert p.returncode == 0, p.stderr[-3000:]
    return p


@pytest.mark.slow
def test_an_installed_plugin_is_found_by_every_fresh_process(tmp_path):
    site = _site(tmp_path, entry_point=True)
    out = tmp_path / "run"
    _run(["train", *TINY, "--out", str(out)], site, tmp_path)  # no --import: the entry point loads it
    assert json.loads((out / "config.json").read_text())["plugins"] == ["assistrl_pendulum"]
    # load, in a fresh process
    p = _run([], site, tmp_path, code=f"import assistrl; r = assistrl.load({str(out)!r}); print(r.config.env)")
    assert p.stdout.strip() == "Pendulum-v1"
    # report: the environment's threshold and the algorithm's diagnostics plot are there
    _run(["report", str(out)], site, tmp_path)
    report = (out / "REPORT.md").read_text()
    assert "never (>= -300)" in report or ">= -300" in report
    assert any(p.name.endswith("_diagnostics.png") for p in out.iterdir())
    _run(["plot", str(out)], site, tmp_path)
    _run(["render", str(out), "--out", str(tmp_path / "ep.gif")], site, tmp_path)
    assert (tmp_path / "ep.gif").stat().st_size > 0


@pytest.mark.slow
def test_a_plugin_named_with_import_is_recorded_and_resumed_in_a_fresh_process(tmp_path):
    site = _site(tmp_path, entry_point=False)
    out = tmp_path / "run"
    _run(["train", *TINY, "--out", str(out), "--import", "assistrl_pendulum", "--iterations", "3"], site, tmp_path)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["plugins"] == ["assistrl_pendulum"]
    # the same run stopped after one iteration, then resumed by a fresh process that names no plugin
    cut = tmp_path / "cut"
    _run([], site, tmp_path, code=(
        "import json, sys; import assistrl_pendulum; from assistrl.driver.experiment import run, ExperimentConfig; "
        f"cfg = ExperimentConfig.from_dict(json.load(open({str(out / 'config.json')!r})), recorded=True); "
        f"run(cfg, {str(cut)!r}, progress=False, tensorboard=False, stop_after=1)"))
    _run(["train", "--resume", str(cut), "--quiet", "--no-tensorboard"], site, tmp_path)

    assert rows(cut) == rows(out)
    # two spawn shards (what device=cuda uses) import the plugin from the spec they are sent
    _run([], site, tmp_path, code=(
        "import json; from assistrl.spec.config import ExperimentConfig; "
        "from assistrl.executors.process import ProcessExecutor; "
        f"cfg = ExperimentConfig.from_dict(json.load(open({str(out / 'config.json')!r})), recorded=True); "
        "ex = ProcessExecutor(cfg, 0, shards=2, start_method='spawn'); "
        "ex.set_alphas([0.0, 1.0]); print(len(ex.train_iteration().train_return)); ex.close()"))


def test_a_run_whose_plugin_is_missing_is_refused_in_one_line(tmp_path):
    site = _site(tmp_path, entry_point=False)
    out = tmp_path / "run"
    _run(["train", *TINY, "--iterations", "1", "--out", str(out), "--import", "assistrl_pendulum"], site, tmp_path)
    for args in (["report", str(out)], ["train", "--resume", str(out)], ["plot", str(out)]):
        p = _run(args, None, tmp_path, check=False)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert p.returncode == 2 and len(lines) == 1, p.stderr
        assert "plugin 'assistrl_pendulum'" in lines[0] and "cannot be imported" in lines[0], lines[0]
    p = _run(["train", *TINY, "--out", str(tmp_path / "x"), "--import", "no_such_plugin"], None, tmp_path, check=False)
    assert p.returncode == 2 and "plugin 'no_such_plugin', named by --import, cannot be imported" in p.stderr
    assert not (tmp_path / "x").exists()


def test_a_broken_installed_plugin_is_one_warning_and_assistrl_still_imports(tmp_path):
    site = tmp_path / "site"
    (site / "broken_plugin.py").parent.mkdir(parents=True)
    (site / "broken_plugin.py").write_text("raise RuntimeError('this plugin is broken')\n")
    info = site / "broken_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[assistrl.plugins]\nbroken = broken_plugin\n")
    p = _run([], site, tmp_path, code="import assistrl; print(len(assistrl.assisted_env_ids()))")
    assert int(p.stdout.strip()) >= 5
    assert "assistrl plugin 'broken' (broken_plugin) failed to load" in p.stderr and "this plugin is broken" in p.stderr


def test_an_installed_plugin_that_exits_is_one_warning_line_and_every_command_still_runs(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "exiting_plugin.py").write_text("import sys\nsys.exit(3)\n")
    info = site / "exiting_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: exiting-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[assistrl.plugins]\nexiting = exiting_plugin\n")
    p = _run(["envs"], site, tmp_path, check=False)
    assert p.returncode == 0 and "LunarLander-v3" in p.stdout, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert "assistrl plugin 'exiting' (exiting_plugin) failed to load and is left out: SystemExit(3)" in lines[0]


def test_version_is_the_installed_metadata(tmp_path):
    from importlib.metadata import version

    p = _run(["--version"], None, tmp_path)
    assert p.stdout.strip() == f"assistrl {version('assistrl')}"


@pytest.mark.slow
def test_ray_actors_import_the_plugin_the_spec_names(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'assistrl[ray]'")
    site = _site(tmp_path, entry_point=False)
    local, ray_out = tmp_path / "local", tmp_path / "ray"
    args = [*TINY, "--import", "assistrl_pendulum"]
    _run(["train", *args, "--out", str(local)], site, tmp_path)
    _run(["train", *args, "--out", str(ray_out), "--backend", "ray", "--actors", "2"], site, tmp_path)

    assert rows(ray_out) == rows(local)
