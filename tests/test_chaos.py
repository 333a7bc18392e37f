"""Chaos: a small run killed at random moments (SIGKILL, then SIGTERM to the process group) and resumed
each time ends exactly as the run left alone: results, lineage, metrics (clock columns aside) and every
tensor of the final weights. The machinery is ``benchmarks/chaos.py``'s (which prints the full figure,
25 kills of each and a 60-iteration memory soak); this runs a few kills of each."""

from __future__ import annotations

import importlib.util
import random
import signal
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")]

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "chaos.py"


@pytest.fixture(scope="module")
def chaos():
    spec = importlib.util.spec_from_file_location("assistrl_chaos", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def alone(chaos, tmp_path_factory):
    out = tmp_path_factory.mktemp("chaos") / "alone"
    startup, total = chaos.run_alone(out, 8)
    return out, startup, (total - startup) / 7


@pytest.mark.parametrize("sig,kills,seed", [(signal.SIGKILL, 3, 1), (signal.SIGTERM, 2, 2)])
def test_killed_at_random_moments_and_resumed_the_run_ends_as_if_left_alone(chaos, alone, tmp_path, sig, kills,
                                                                             seed):
    ref, startup, per_iteration = alone
    out = tmp_path / "run"
    info = chaos.kill_and_resume(out, 8, kills, sig, random.Random(seed), startup, per_iteration)
    assert info["kills"] >= 1, info
    assert chaos.differences(out, ref) == []
    if sig == signal.SIGTERM:  # handled once: one line and 143, or the signal itself before the handler exists
        assert set(info["statuses"]) <= {0, 143, -signal.SIGTERM}, info["statuses"]
        assert chaos.traceback_count(info["stderr"]) == 0
        assert all(len([ln for ln in e.splitlines() if ln.strip()]) <= 1 for e in info["stderr"]), info["stderr"]
    else:
        assert set(info["statuses"]) == {-signal.SIGKILL}


def test_the_comparison_sees_a_changed_weight(chaos, alone, tmp_path):
    import shutil

    ref = alone[0]
    other = tmp_path / "other"
    shutil.copytree(ref, other)
    from assistrl.run.checkpoint import load_checkpoint, save_checkpoint

    state = load_checkpoint(other / "final_repeat0.pt")
    name = sorted(state["population"]["tensors"])[0]
    changed = state["population"]["tensors"][name].clone()
    changed.view(-1)[0] += 1
    state["population"]["tensors"][name] = changed
    save_checkpoint(other / "final_repeat0.pt", state)
    assert chaos.differences(other, ref) == [f"final_repeat0.pt.population.tensors.{name}: tensors differ"]
