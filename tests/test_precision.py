"""``td3.precision`` / ``ddpg.precision``: bf16 matrix products in the update, refused where the hardware
would emulate them, recorded, resumed exactly, and a member's numbers independent of its grouping.

The bf16 runs here tell the population that the CPU has bf16 instructions (``cpu_bf16_missing`` patched
to None), so that they run on any CI machine: without the instructions torch computes the same bf16
products in software, only slower."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import assistrl
from assistrl.errors import AssistRLError
from assistrl.trainer import OffPolicyConfig, OffPolicyPopulation
from assistrl.trainer import device as device_mod
from assistrl.trainer.base import torch_threads
from assistrl.trainer.device import check_precision, cpu_bf16_missing

X86_WITH = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512f avx512_bf16 avx512_vnni\n"
X86_WITHOUT = "processor\t: 0\nflags\t\t: fpu sse avx2 fma avx512f\n"
ARM_WITH = "processor\t: 0\nFeatures\t: fp asimd bf16 i8mm\n"


@pytest.fixture
def has_bf16(monkeypatch):
    monkeypatch.setattr(device_mod, "cpu_bf16_missing", lambda cpuinfo="/proc/cpuinfo": None)


@pytest.fixture
def no_bf16(monkeypatch, tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text(X86_WITHOUT)
    real = cpu_bf16_missing
    monkeypatch.setattr(device_mod, "cpu_bf16_missing", lambda cpuinfo="/proc/cpuinfo": real(str(info)))


def test_the_cpu_flags_decide_native_bf16(tmp_path):
    for text, native in ((X86_WITH, True), (X86_WITHOUT, False), (ARM_WITH, True)):
        (tmp_path / "info").write_text(text)
        missing = cpu_bf16_missing(str(tmp_path / "info"))
        assert (missing is None) is native
        if not native:
            assert "avx512_bf16" in missing and "slower than fp32" in missing
    assert "cannot be read" in cpu_bf16_missing(str(tmp_path / "absent"))


def test_bf16_is_refused_in_one_line_where_it_would_be_emulated(no_bf16, monkeypatch):
    with pytest.raises(ValueError, match=r"^td3.precision = 'bf16' is not allowed on this machine: this CPU has no "
                                         r"bf16 dot-product instructions .*; use \"fp32\"$"):
        check_precision("bf16", "cpu", field="td3.precision")
    check_precision("fp32", "cpu")  # fp32 runs anywhere
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: False)
    with pytest.raises(ValueError, match=r"is not allowed on cuda: torch.cuda.is_bf16_supported\(\) is False"):
        check_precision("bf16", torch.device("cuda"))
    with pytest.raises(ValueError, match="^precision = 'fp16' is not allowed: must be \"fp32\" or \"bf16\"$"):
        check_precision("fp16", "cpu")


def test_a_spec_asking_bf16_without_the_instructions_is_refused_before_any_file(no_bf16, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(AssistRLError, match="td3.precision = 'bf16' is not allowed on this machine") as err:
        assistrl.train(algo="td3", env="FetchReach-v4", population=2, iterations=1, steps_per_iteration=50,
                       td3={"precision": "bf16", "num_envs": 1}, out=out, progress=False, tensorboard=False)
    assert "\n" not in str(err.value)
    assert not out.exists()
    with pytest.raises(ValueError, match="td3.precision = 'bf16' is not allowed on this machine"):
        OffPolicyPopulation("FetchReach-v4", 1, OffPolicyConfig(algo="td3", precision="bf16", num_envs=1))


def test_a_bad_precision_is_refused_by_the_spec():
    with pytest.raises(ValueError, match="precision"):
        OffPolicyConfig(algo="ddpg", precision="fp16")


def _pop(precision, P=3, members=None, seed=5, algo="td3"):
    cfg = OffPolicyConfig(algo=algo, steps_per_iteration=120, num_envs=2, learning_starts=60, batch_size=32,
                          buffer_size=1000, hidden_sizes=(48, 32), her=True, precision=precision)
    pop = OffPolicyPopulation("FetchReach-v4", P, cfg, seed=seed, members=members)
    pop.set_alphas([0.0] * P)
    return pop


def _train(pop, iterations=2):
    for _ in range(iterations):
        pop.train_iteration()
    state = {k: v.clone() for k, v in pop._member_tensors().items()}
    metrics = {k: np.array(v) for k, v in pop.metrics.items()}
    pop.close()
    return state, metrics


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_bf16_runs_the_products_in_bf16_and_keeps_the_rest_in_fp32(has_bf16, algo, monkeypatch):
    seen = []
    real = torch.baddbmm

    def spy(b, x, w, *a, **k):
        out = real(b, x, w, *a, **k)
        seen.append(out.dtype)
        return out

    s32, m32 = _train(_pop("fp32", algo=algo))
    monkeypatch.setattr(torch, "baddbmm", spy)
    s16, m16 = _train(_pop("bf16", algo=algo))
    assert torch.bfloat16 in seen  # the update's products ran in bf16 ...
    assert torch.float32 in seen  # ... and acting's in fp32
    # master weights, Adam's moments and every other state stay float32 (float64 where they were)
    assert {k: v.dtype for k, v in s16.items()} == {k: v.dtype for k, v in s32.items()}
    assert all(v.dtype != torch.bfloat16 for v in s16.values())
    # the same learning to bf16's rounding: the weights moved alike, not identically
    w32, w16 = s32["actor.weights.0"], s16["actor.weights.0"]
    assert not torch.equal(w32, w16)
    assert (w32 - w16).abs().max() < 0.1 * w32.abs().max()
    np.testing.assert_allclose(m16["critic_loss"], m32["critic_loss"], rtol=0.2)
    assert np.isfinite(m16["actor_loss"]).all()


def test_in_bf16_a_members_numbers_do_not_depend_on_its_grouping_or_threads(has_bf16):
    with torch_threads(1):
        together, _ = _train(_pop("bf16", P=3))
        alone, _ = _train(_pop("bf16", P=1, members=[2]))
    with torch_threads(2):
        two_threads, _ = _train(_pop("bf16", P=3))
    for k, v in together.items():
        if v.dim() and v.shape[0] == 3:
            assert torch.equal(v[2], alone[k][0]), k
            assert torch.equal(v, two_threads[k]), k


def test_bf16_is_recorded_and_resumes_exactly(has_bf16, tmp_path):
    spec = dict(algo="td3", env="FetchReach-v4", population=2, iterations=3, steps_per_iteration=50,
                eval_episodes=1, num_workers=0, td3={"num_envs": 1, "learning_starts": 25, "batch_size": 16,
                                                     "buffer_size": 400, "her": True, "hidden_sizes": [32],
                                                     "precision": "bf16"})
    straight = assistrl.train(spec, tmp_path / "straight", progress=False, tensorboard=False)
    assert json.loads((tmp_path / "straight" / "config.json").read_text())["td3"]["precision"] == "bf16"
    from assistrl.driver.experiment import run

    run(spec, tmp_path / "cut", progress=False, tensorboard=False, stop_after=1)
    run(None, tmp_path / "cut", resume=True, progress=False, tensorboard=False)
    a = straight.results.drop(columns="wall_time_s")
    b = assistrl.load(tmp_path / "cut").results.drop(columns="wall_time_s")
    assert len(a) == 6
    assert a.equals(b)
