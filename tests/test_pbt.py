"""Population based training's exploit/explore (paper §3.3): who is replaced, by whom, with what."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from assistrl.schedules.evidence import rank_members
from assistrl.schedules.pbt import PBT, Exploit
from assistrl.schedules.pbt_config import LogUniform, PBTConfig, Uniform, paper_alpha_space

# A fixed shuffle of 0..15 used as scores: member i scores SCORES[i].
SCORES = [float(s) for s in np.random.default_rng(123).permutation(16)]
BOTTOM4 = sorted(range(16), key=lambda i: SCORES[i])[:4]
TOP4 = sorted(range(16), key=lambda i: -SCORES[i])[:4]


def _alpha_pbt(seed=0, **cfg):
    search, init = paper_alpha_space()
    return PBT(search, PBTConfig(**cfg), init_space=init, seed=seed)


def _hparams(n, alpha=0.01):
    return [{"alpha": alpha} for _ in range(n)]


# --- spaces ------------------------------------------------------------------------------------


def test_log_uniform_sample_is_log_uniform_and_in_bounds():
    space = LogUniform(1e-4, 1.0)
    rng = np.random.default_rng(0)
    xs = np.array([space.sample(rng) for _ in range(4000)])
    assert xs.min() >= 1e-4 and xs.max() <= 1.0
    # half of the mass below the geometric midpoint 1e-2, a quarter below 1e-3
    assert abs(np.mean(xs < 1e-2) - 0.5) < 0.04
    assert abs(np.mean(xs < 1e-3) - 0.25) < 0.04


def test_uniform_sample_and_clip():
    space = Uniform(-1.0, 3.0)
    rng = np.random.default_rng(0)
    xs = np.array([space.sample(rng) for _ in range(4000)])
    assert xs.min() >= -1.0 and xs.max() <= 3.0
    assert abs(xs.mean() - 1.0) < 0.1
    assert space.clip(5) == 3.0 and space.clip(-7) == -1.0 and space.clip(0.5) == 0.5
    assert space.clip(math.inf) == 3.0
    with pytest.raises(ValueError, match="NaN"):
        space.clip(math.nan)


@pytest.mark.parametrize(
    "cls, low, high, match",
    [
        (LogUniform, -1.0, 1.0, r"LogUniform.*low=-1\.0"),
        (LogUniform, 0.0, 1.0, r"LogUniform.*low=0\.0"),
        (LogUniform, 1.0, 1.0, r"LogUniform needs low < high, got low=1\.0, high=1\.0"),
        (LogUniform, 1e-4, math.inf, r"finite.*high=inf"),
        (LogUniform, math.nan, 1.0, r"finite.*low=nan"),
        (Uniform, 2.0, 1.0, r"Uniform needs low < high, got low=2\.0, high=1\.0"),
        (Uniform, "0", 1.0, r"real numbers.*low='0'"),
    ],
)
def test_bad_bounds_are_refused(cls, low, high, match):
    with pytest.raises(ValueError, match=match):
        cls(low, high)


def test_paper_alpha_space():
    search, init = paper_alpha_space()
    assert search == {"alpha": LogUniform(1e-4, 1.0)}
    assert init == {"alpha": LogUniform(1e-5, 1.0)}
    search, init = paper_alpha_space(upper=10)
    assert search["alpha"].high == 10.0 and init["alpha"].high == 10.0
    with pytest.raises(ValueError, match="upper"):
        paper_alpha_space(1e-5)


# --- config ------------------------------------------------------------------------------------


def test_config_defaults_are_the_papers_and_ray_tunes():
    cfg = PBTConfig()
    assert cfg.quantile_fraction == 0.25
    assert cfg.resample_probability == 0.25
    assert cfg.perturbation_factors == (1.2, 0.8)
    assert cfg.perturbation_interval == 1


@pytest.mark.parametrize("population, expected", [(16, 4), (2, 1), (3, 1), (4, 1), (5, 2), (8, 2), (10, 3), (17, 5)])
def test_quantile_size(population, expected):
    assert PBTConfig().quantile_size(population) == expected


def test_quantile_size_is_capped_at_half_the_population():
    assert PBTConfig(quantile_fraction=0.5).quantile_size(3) == 1  # ceil(1.5) = 2 capped at floor(1.5)
    assert PBTConfig(quantile_fraction=0.3).quantile_size(10) == 3  # not ceil(3.0000000000000004) = 4


@pytest.mark.parametrize(
    "kwargs, population, match",
    [
        ({}, 1, r"population must be an integer >= 2.*got 1"),
        ({}, 0, r"population must be an integer >= 2"),
        ({}, 2.0, r"population must be an integer >= 2"),
        ({"quantile_fraction": 0.6}, 16, r"pbt\.quantile_fraction = 0\.6 is not allowed: must be <= 0\.5"),
        ({"quantile_fraction": 0.0}, 16, r"pbt\.quantile_fraction = 0\.0 is not allowed: must be > 0"),
        ({"resample_probability": 1.5}, 16, r"pbt\.resample_probability = 1\.5 is not allowed: must be <= 1"),
        ({"resample_probability": -0.1}, 16, r"pbt\.resample_probability = -0\.1"),
        ({"perturbation_factors": ()}, 16, r"pbt\.perturbation_factors = \(\) is not allowed: must list at least 1"),
        ({"perturbation_factors": (1.2, -0.8)}, 16,
         r"pbt\.perturbation_factors\[1\] = -0\.8 is not allowed: must be > 0"),
        ({"perturbation_factors": (1.2, math.inf)}, 16,
         r"pbt\.perturbation_factors\[1\] = inf is not allowed: must be a finite"),
        ({"perturbation_interval": 0}, 16, r"pbt\.perturbation_interval = 0 is not allowed: must be >= 1"),
        ({"perturbation_interval": 1.5}, 16, r"pbt\.perturbation_interval = 1\.5 is not allowed: must be an integer"),
    ],
)
def test_config_validation_names_the_field(kwargs, population, match):
    with pytest.raises(ValueError, match=match):
        PBTConfig(**kwargs).validate(population)


def test_bad_config_is_refused_when_building_pbt():
    with pytest.raises(ValueError, match="quantile_fraction"):
        PBT({"alpha": LogUniform(1e-4, 1)}, PBTConfig(quantile_fraction=0.6))
    cfg = PBTConfig()
    cfg.quantile_fraction = 0.7  # assignment is not validated: building PBT checks again
    with pytest.raises(ValueError, match="quantile_fraction = 0.7"):
        PBT({"alpha": LogUniform(1e-4, 1)}, cfg)


def test_step_and_initial_refuse_a_population_of_one():
    pbt = _alpha_pbt()
    with pytest.raises(ValueError, match="population"):
        pbt.initial(1)
    with pytest.raises(ValueError, match="population"):
        pbt.step([1.0], _hparams(1))


def test_pbt_construction_errors():
    with pytest.raises(ValueError, match="init_space must have the same keys"):
        PBT({"alpha": LogUniform(1e-4, 1)}, init_space={"alfa": LogUniform(1e-5, 1)})
    with pytest.raises(ValueError, match="both held and in search_space"):
        PBT({"alpha": LogUniform(1e-4, 1)}, hold={"alpha": 0.0})
    with pytest.raises(ValueError, match=r"hold\['alpha'\] must be a finite number"):
        PBT({}, hold={"alpha": math.nan})
    with pytest.raises(ValueError, match=r"search_space\['alpha'\] must be a LogUniform or Uniform"):
        PBT({"alpha": (1e-4, 1.0)})


def test_step_input_errors():
    pbt = _alpha_pbt()
    with pytest.raises(ValueError, match="4 scores and 3 hparams"):
        pbt.step([1, 2, 3, 4], _hparams(3))
    with pytest.raises(ValueError, match=r"hparams\[2\] has no 'alpha'"):
        pbt.step([1, 2, 3, 4], [{"alpha": 0.1}, {"alpha": 0.1}, {}, {"alpha": 0.1}])
    with pytest.raises(ValueError, match=r"score of member 1"):
        pbt.step([1, "high", 3, 4], _hparams(4))


# --- ready ---------------------------------------------------------------------------------------


def test_ready_every_iteration_by_default():
    pbt = _alpha_pbt()
    assert all(pbt.ready(i) for i in range(60))


def test_ready_with_an_interval():
    pbt = _alpha_pbt(perturbation_interval=4)
    assert [i for i in range(12) if pbt.ready(i)] == [3, 7, 11]
    with pytest.raises(ValueError, match="iteration"):
        pbt.ready(-1)


# --- initial -------------------------------------------------------------------------------------


def test_initial_samples_the_init_space():
    pbt = _alpha_pbt()
    hps = pbt.initial(16)
    assert len(hps) == 16 and all(set(hp) == {"alpha"} for hp in hps)
    assert all(1e-5 <= hp["alpha"] <= 1.0 for hp in hps)
    assert len({hp["alpha"] for hp in hps}) == 16
    # the init space reaches below the search space: some of many draws fall under 1e-4
    many = _alpha_pbt(seed=1).initial(400)
    assert any(hp["alpha"] < 1e-4 for hp in many)


def test_initial_includes_held_values_and_is_seeded():
    a = PBT({"lr": LogUniform(1e-5, 1e-2)}, hold={"alpha": 0.0}, seed=7).initial(4)
    b = PBT({"lr": LogUniform(1e-5, 1e-2)}, hold={"alpha": 0.0}, seed=7).initial(4)
    assert a == b
    assert all(hp["alpha"] == 0.0 and 1e-5 <= hp["lr"] <= 1e-2 for hp in a)


# --- exploit -------------------------------------------------------------------------------------


def test_bottom_quarter_clones_the_top_quarter():
    pbt = _alpha_pbt()
    hps = [{"alpha": 0.001 * (i + 1)} for i in range(16)]
    exploits = pbt.step(SCORES, hps)
    assert all(isinstance(e, Exploit) for e in exploits)
    assert [e.member for e in exploits] == sorted(BOTTOM4)
    assert all(e.parent in TOP4 for e in exploits)
    for e in exploits:
        assert e.old == hps[e.member]


def test_parents_are_drawn_uniformly_from_the_top_quarter():
    pbt = _alpha_pbt(seed=3)
    hps = _hparams(16)
    counts = dict.fromkeys(TOP4, 0)
    for _ in range(1000):
        for e in pbt.step(SCORES, hps):
            assert e.member in BOTTOM4
            counts[e.parent] += 1
    assert sum(counts.values()) == 4000
    assert all(abs(c / 4000 - 0.25) < 0.03 for c in counts.values()), counts


def test_ties_rank_lower_index_higher():
    assert rank_members([1.0] * 5) == [0, 1, 2, 3, 4]
    exploits = _alpha_pbt().step([0.0] * 16, _hparams(16))
    assert [e.member for e in exploits] == [12, 13, 14, 15]
    assert all(e.parent in (0, 1, 2, 3) for e in exploits)


@pytest.mark.parametrize("bad", [math.nan, None, -math.inf, np.float32("nan")])
def test_a_bad_score_is_always_replaced_and_never_a_parent(bad):
    for seed in range(30):
        pbt = _alpha_pbt(seed=seed)
        scores = list(SCORES)
        best = TOP4[0]
        scores[best] = bad  # the would-be best member diverged
        exploits = pbt.step(scores, _hparams(16))
        assert best in [e.member for e in exploits]
        assert all(e.parent != best for e in exploits)
        assert len(exploits) == 4


def test_all_nan_scores_do_not_crash():
    exploits = _alpha_pbt().step([math.nan] * 16, _hparams(16))
    assert [e.member for e in exploits] == [12, 13, 14, 15]


def test_step_does_not_mutate_its_inputs():
    pbt = PBT({"alpha": LogUniform(1e-4, 1.0)}, hold={"gamma": 0.99})
    scores = list(SCORES)
    hps = [{"alpha": 0.01, "gamma": 0.99, "tag": [i]} for i in range(16)]
    before = copy.deepcopy((scores, hps))
    exploits = pbt.step(scores, hps)
    assert (scores, hps) == before
    for e in exploits:
        e.new["tag"].append("x")  # the returned dicts share nothing with the inputs
    assert hps == before[1]


def test_unsearched_keys_are_copied_from_the_parent():
    pbt = PBT({"alpha": LogUniform(1e-4, 1.0)})
    hps = [{"alpha": 0.01, "name": f"m{i}"} for i in range(16)]
    for e in pbt.step(SCORES, hps):
        assert e.new["name"] == f"m{e.parent}" and e.old["name"] == f"m{e.member}"


# --- explore -------------------------------------------------------------------------------------


def test_resample_fraction_and_perturbation_factors():
    pbt = _alpha_pbt(seed=11, quantile_fraction=0.5)  # 8 exploits per step
    old = 0.01  # far from the bounds, so 1.2x and 0.8x are never clipped
    hps = _hparams(16, alpha=old)
    news = [e.new["alpha"] for _ in range(2500) for e in pbt.step(SCORES, hps)]
    assert len(news) == 20_000
    up = sum(x == old * 1.2 for x in news)
    down = sum(x == old * 0.8 for x in news)
    resampled = [x for x in news if x not in (old * 1.2, old * 0.8)]
    assert up + down + len(resampled) == 20_000
    assert abs(len(resampled) / 20_000 - 0.25) < 0.02
    assert abs(up / (up + down) - 0.5) < 0.02
    assert all(1e-4 <= x <= 1.0 for x in resampled)  # resampled from the search space, not init


def test_resample_probability_extremes():
    hps = _hparams(16, alpha=0.01)
    never = _alpha_pbt(resample_probability=0.0)
    assert all(e.new["alpha"] in (0.01 * 1.2, 0.01 * 0.8) for _ in range(50) for e in never.step(SCORES, hps))
    always = _alpha_pbt(resample_probability=1.0)
    assert all(e.new["alpha"] not in (0.01 * 1.2, 0.01 * 0.8) for _ in range(50) for e in always.step(SCORES, hps))


@pytest.mark.parametrize("space", [LogUniform(1e-4, 1.0), Uniform(0.1, 0.9)])
def test_bounds_are_respected_after_explore(space):
    pbt = PBT({"x": space}, seed=5)
    rng = np.random.default_rng(0)
    for _ in range(300):
        # parents sit at, near and beyond the bounds (e.g. an init space wider than the search space)
        values = [space.low, space.high, space.low * 0.5, space.high * 1.1, 0.95 * space.high]
        hps = [{"x": float(v)} for v in rng.choice(values, 16)]
        for e in pbt.step(SCORES, hps):
            assert space.low <= e.new["x"] <= space.high


def test_perturbation_is_clipped_exactly_to_the_bound():
    pbt = PBT({"alpha": LogUniform(1e-4, 1.0)}, PBTConfig(resample_probability=0.0, perturbation_factors=(1.2,)))
    exploits = pbt.step(SCORES, _hparams(16, alpha=0.9))
    assert all(e.new["alpha"] == 1.0 for e in exploits)


def test_held_values_never_change():
    pbt = PBT({"lr": LogUniform(1e-5, 1e-2)}, hold={"alpha": 0.0}, seed=2)
    hps = pbt.initial(16)
    hps[TOP4[0]]["alpha"] = 0.5  # even a parent with a stray value passes on the held one
    for _ in range(100):
        exploits = pbt.step(SCORES, hps)
        for e in exploits:
            assert e.new["alpha"] == 0.0
            assert 1e-5 <= e.new["lr"] <= 1e-2
            hps[e.member] = e.new


def test_pbt_no_assist_copies_the_parent():
    pbt = PBT({}, hold={"alpha": 0.0})
    hps = [{"alpha": 0.0} for _ in range(16)]
    exploits = pbt.step(SCORES, hps)
    assert [e.member for e in exploits] == sorted(BOTTOM4)
    assert all(e.new == {"alpha": 0.0} for e in exploits)


def test_several_hyperparameters_are_explored_independently():
    pbt = PBT({"alpha": LogUniform(1e-4, 1.0), "lr": Uniform(1e-4, 1e-2)}, seed=4)
    hps = [{"alpha": 0.01, "lr": 5e-3} for _ in range(16)]
    exploits = [e for _ in range(200) for e in pbt.step(SCORES, hps)]
    alpha_perturbed = [e.new["alpha"] in (0.01 * 1.2, 0.01 * 0.8) for e in exploits]
    lr_perturbed = [e.new["lr"] in (5e-3 * 1.2, 5e-3 * 0.8) for e in exploits]
    assert 0.65 < np.mean(alpha_perturbed) < 0.85 and 0.65 < np.mean(lr_perturbed) < 0.85
    assert alpha_perturbed != lr_perturbed


# --- determinism ---------------------------------------------------------------------------------


def _run(pbt, steps, hps):
    out = []
    for _ in range(steps):
        exploits = pbt.step(SCORES, hps)
        out.append(exploits)
        hps = list(hps)
        for e in exploits:
            hps[e.member] = e.new
    return out, hps


def test_same_seed_same_decisions():
    a, _ = _run(_alpha_pbt(seed=9), 5, _hparams(16))
    b, _ = _run(_alpha_pbt(seed=9), 5, _hparams(16))
    c, _ = _run(_alpha_pbt(seed=10), 5, _hparams(16))
    assert a == b
    assert a != c


def test_state_dict_round_trip_continues_the_stream():
    pbt = _alpha_pbt(seed=21)
    hps = pbt.initial(16)
    _, hps = _run(pbt, 3, hps)
    state = json.loads(json.dumps(pbt.state_dict()))
    expected, _ = _run(pbt, 4, hps)

    resumed = _alpha_pbt(seed=999)  # the seed is irrelevant: the stream comes from the state
    resumed.load_state_dict(state)
    got, _ = _run(resumed, 4, hps)
    assert got == expected
    assert resumed.steps == pbt.steps == 7


def test_load_state_dict_refuses_garbage():
    pbt = _alpha_pbt()
    with pytest.raises(ValueError, match="not a PBT state dict"):
        pbt.load_state_dict({"bit_generator": {}})
    state = pbt.state_dict()
    state["bit_generator"] = dict(state["bit_generator"], bit_generator="MT19937")
    with pytest.raises(ValueError, match="PCG64"):
        pbt.load_state_dict(state)
