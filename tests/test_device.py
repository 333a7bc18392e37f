"""The ``device`` option: every tensor on the device asked for, the numbers on CPU those of a spec
without the option, ``auto``, a GPU this machine lacks refused in one line, portable checkpoints.

Without a GPU, what they check is the CPU path with the device passed everywhere; on a machine with
one, the tests that need its absence are skipped, and ``benchmarks/device.py`` compares the devices.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from assistrl.cli import main
from assistrl.driver.experiment import run
from assistrl.reproduce import _spec_key
from assistrl.run.checkpoint import load_checkpoint, save_checkpoint
from assistrl.spec.config import ExperimentConfig
from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation, PPOConfig, PPOPopulation
from assistrl.trainer.device import check_device_name, resolve_device

NO_GPU = not torch.cuda.is_available()
needs_no_gpu = pytest.mark.skipif(not NO_GPU, reason="this machine has a GPU")

SPEC = dict(schedule="pbt", population=2, iterations=2, steps_per_iteration=32, eval_episodes=1, num_workers=0,
            env_kwargs={"max_episode_steps": 60}, ppo={"num_envs": 2, "num_minibatches": 2, "update_epochs": 1},
            pbt={"perturbation_interval": 1})


def _ppo() -> PPOPopulation:
    cfg = PPOConfig(steps_per_iteration=32, num_envs=2, num_minibatches=2, update_epochs=2, normalize_obs=True)
    return PPOPopulation("LunarLander-v3", 2, cfg, seed=3, eval_episodes=2, deterministic_eval=False, device="cpu")


def _ddpg_her() -> OffPolicyPopulation:
    cfg = OffPolicyConfig(steps_per_iteration=20, num_envs=1, learning_starts=10, batch_size=8, buffer_size=200,
                          hidden_sizes=(16,), her=True, normalize_obs=True)
    return OffPolicyPopulation("FetchReach-v4", 2, cfg, seed=3, eval_episodes=1, device="cpu")


def _exercise(make) -> dict:
    """One iteration, an evaluation, a member copied (PBT's exploit), a state saved and loaded into a
    new population, and a second iteration there: the numbers of each step."""
    out = {}
    with make() as pop:
        pop.set_alphas([0.0, 0.2])
        stats = pop.train_iteration()
        ev = pop.evaluate()
        out["train"], out["eval"] = stats.train_return, ev.returns
        pop.copy_member(0, 1)
        state = pop.state_dict()
    with make() as again:
        again.load_state_dict(state)
        out["train2"] = again.train_iteration().train_return
        out["state"] = again.state_dict()
    return out


def _flat(state, prefix: str = "") -> dict[str, torch.Tensor]:
    if isinstance(state, dict):
        return {k: v for key, item in state.items() for k, v in _flat(item, f"{prefix}{key}.").items()}
    if isinstance(state, list):
        return {k: v for i, item in enumerate(state) for k, v in _flat(item, f"{prefix}{i}.").items()}
    return {prefix: state} if isinstance(state, torch.Tensor) else {}


@pytest.mark.parametrize("make", [_ppo, _ddpg_her], ids=["ppo", "ddpg-her"])
def test_no_tensor_is_made_without_the_device(make):
    """With ``meta`` as torch's default device, a tensor created without an explicit device would hold
    no data: an operation with it fails, or gives numbers other than the CPU's."""
    expected = _exercise(make)
    default = torch.get_default_device()
    torch.set_default_device("meta")
    try:
        assert torch.empty(1).device.type == "meta"
        got = _exercise(make)
    finally:
        torch.set_default_device(default)
    for key in ("train", "eval", "train2"):
        np.testing.assert_array_equal(got[key], expected[key])
    saved, want = _flat(got["state"]), _flat(expected["state"])
    assert saved.keys() == want.keys()
    for k, t in saved.items():
        assert t.device.type == "cpu", k  # a state leaves the population as CPU tensors
        assert torch.equal(t, want[k]), k


def _table(out: Path) -> list[list[str]]:
    """results.csv as written, cell by cell, without its wall-clock column."""
    rows = [line.split(",") for line in (out / "results.csv").read_text().splitlines()]
    wall = rows[0].index("wall_time_s")
    return [row[:wall] + row[wall + 1:] for row in rows]


def test_device_cpu_and_auto_here_give_the_numbers_of_a_spec_without_the_field(tmp_path):
    base = run(ExperimentConfig.from_dict(SPEC), tmp_path / "default", progress=False, tensorboard=False)
    cpu = run(ExperimentConfig.from_dict({**SPEC, "device": "cpu"}), tmp_path / "cpu", progress=False,
              tensorboard=False)
    assert _table(cpu) == _table(base)
    assert json.loads((base / "config.json").read_text())["device"] == "cpu"
    if NO_GPU:
        auto = run(ExperimentConfig.from_dict({**SPEC, "device": "auto"}), tmp_path / "auto", progress=False,
                   tensorboard=False)
        assert _table(auto) == _table(base)
        assert json.loads((auto / "config.json").read_text())["device"] == "auto"  # what was asked
        backend = json.loads((auto / "backend.json").read_text())
        assert backend["device"] == "cpu" and backend["parts"][0]["device"] == "cpu"  # what it became


def test_auto_is_cuda_where_torch_sees_a_gpu_else_cpu():
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match=r"^device = 'gpu' is not allowed: must be cpu, cuda, cuda:N"):
        check_device_name("gpu")


@needs_no_gpu
@pytest.mark.parametrize("device", ["cuda", "cuda:1"])
def test_a_gpu_this_machine_lacks_is_refused_in_one_line_before_any_folder(device, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--device", device, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"assistrl train: error: device = {device!r} is not allowed here: torch.cuda.is_available() is "
                   f"False (this torch build: {torch.__version__}); use cpu or auto")
    assert not out.exists()
    with pytest.raises(ValueError, match="is not allowed here"):
        PPOPopulation("LunarLander-v3", 1, device=device)


@pytest.mark.parametrize("value,allowed", [("gpu", "must be cpu, cuda"), (1, "must be a string")])
def test_a_bad_device_name_is_refused_in_one_line(value, allowed, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--set", f"device={json.dumps(value)}", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"device = {value!r} is not allowed: {allowed}" in err
    assert not out.exists()


def test_a_run_folder_without_device_resumes_on_cpu_and_matches_a_cpu_spec(tmp_path):
    whole = run(ExperimentConfig.from_dict(SPEC), tmp_path / "whole", progress=False, tensorboard=False)
    out = tmp_path / "old"
    run(ExperimentConfig.from_dict(SPEC), out, progress=False, tensorboard=False, stop_after=1)
    recorded = json.loads((out / "config.json").read_text())
    del recorded["device"]  # a config.json that does not name a device
    (out / "config.json").write_text(json.dumps(recorded))
    old = ExperimentConfig.from_dict(recorded, recorded=True)
    assert old.device == "cpu"
    # reproduce reuses a finished variant of another figure when the specs are the same: they are
    assert _spec_key(old) == _spec_key(ExperimentConfig.from_dict({**SPEC, "device": "cpu"}))
    assert _spec_key(old) != _spec_key(ExperimentConfig.from_dict({**SPEC, "device": "auto"}))
    run(None, out, resume=True, progress=False, tensorboard=False)
    assert _table(out) == _table(whole)
    assert [p["device"] for p in json.loads((out / "backend.json").read_text())["parts"]] == ["cpu", "cpu"]


@needs_no_gpu
def test_resume_takes_device_and_refuses_a_missing_gpu_without_touching_the_folder(tmp_path, capsys):
    whole = run(ExperimentConfig.from_dict(SPEC), tmp_path / "whole", progress=False, tensorboard=False)
    out = tmp_path / "run"
    run(ExperimentConfig.from_dict(SPEC), out, progress=False, tensorboard=False, stop_after=1)
    def files() -> dict[str, bytes]:  # the run's files (not the lock, which holds the last holder's pid)
        return {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"}

    before = files()
    assert main(["train", "--resume", str(out), "--device", "cuda", "--quiet", "--no-tensorboard"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "device = 'cuda' is not allowed here" in err
    assert files() == before
    assert main(["train", "--resume", str(out), "--device", "auto", "--quiet", "--no-tensorboard"]) == 0
    assert _table(out) == _table(whole)
    assert json.loads((out / "config.json").read_text())["device"] == "cpu"  # the spec the run started with
    assert [p["device"] for p in json.loads((out / "backend.json").read_text())["parts"]] == ["cpu", "cpu"]


def test_a_checkpoint_written_on_a_gpu_opens_on_cpu(tmp_path, monkeypatch):
    """A checkpoint whose tensors are tagged ``cuda:0`` (as torch.save writes a GPU tensor) opens with
    ``load_checkpoint`` (map_location CPU) on a machine without a GPU, and continues as it would have."""
    with _ppo() as pop:
        pop.set_alphas([0.0, 0.2])
        pop.train_iteration()
        state = pop.state_dict()
        expected = pop.train_iteration().train_return
    path = tmp_path / "checkpoint.pt"
    import torch.serialization

    with monkeypatch.context() as m:
        m.setattr(torch.serialization, "location_tag", lambda storage: "cuda:0")
        save_checkpoint(path, {"population": state})
    if NO_GPU:
        with pytest.raises(RuntimeError, match="CUDA"):
            torch.load(path, weights_only=True)  # what map_location is for
    loaded = load_checkpoint(path)["population"]
    assert all(t.device.type == "cpu" for t in _flat(loaded).values())
    with _ppo() as again:
        again.load_state_dict(loaded)
        np.testing.assert_array_equal(again.train_iteration().train_return, expected)
