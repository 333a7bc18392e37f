"""The experiment spec as one model: each schedule takes exactly its own options, config.json round
trips, recorded runs stay loadable, and the CLI's flags come from the fields."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from assistrl.cli import build_parser, main
from assistrl.reproduce import _spec_key, preset_configs
from assistrl.run.json_files import read_run_config
from assistrl.schedules.pbt_config import PBTConfig
from assistrl.spec.config import OPTION_KEYS, SCHEDULES, ExperimentConfig, schedules_using
from assistrl.spec.flags import spec_flags
from assistrl.spec.schedule import DEFAULT_SELECTION

REPO = Path(__file__).resolve().parents[1]

#: a valid non-default value of every schedule option
NON_DEFAULT = {"alpha": [0.1], "alpha_end": 0.01, "step_until": 2, "decay_iterations": 3,
               "replay_from": "runs/somewhere", "pbt": {"high": 0.5}, "adaptive": {"rule": "progress"},
               "handover": {"stages": 4}}
USES = {
    "none": set(), "constant": {"alpha"}, "step": {"alpha", "step_until"},
    "linear": {"alpha", "alpha_end", "decay_iterations"}, "exponential": {"alpha", "alpha_end", "decay_iterations"},
    "pbt": {"pbt", "handover"}, "pbt-no-assist": {"pbt"}, "replay": {"replay_from"}, "adaptive": {"adaptive"},
    "handover": {"handover"},
}
#: what a schedule needs besides its options: the handover schedule reads the learner's success (a goal
#: environment), and PBT takes a handover table only as the rule of its handover explore
NEEDS = {"handover": {"env": "FetchReach-v4"}}


def test_the_schedules_and_their_options_are_the_documented_ones():
    assert set(SCHEDULES) == set(USES) and set(OPTION_KEYS) == set(NON_DEFAULT)
    for option in OPTION_KEYS:
        assert set(schedules_using(option)) == {s for s, used in USES.items() if option in used}


@pytest.mark.parametrize("schedule", sorted(USES))
@pytest.mark.parametrize("option", sorted(NON_DEFAULT))
def test_each_schedule_refuses_the_options_it_would_ignore(schedule, option):
    spec = {"schedule": schedule, "population": 4, "iterations": 4, option: NON_DEFAULT[option],
            **NEEDS.get(schedule, {})}
    if schedule == "exponential" and option != "alpha":
        spec["alpha"] = [0.1]  # its default, 0, cannot start a geometric decay
    if schedule == "pbt" and option == "handover":
        spec.update(env="FetchReach-v4", pbt={"explore": "handover"})
    if option in USES[schedule]:
        if option == "replay_from":
            with pytest.raises(ValueError, match="replay_from = 'runs/somewhere'.*results.csv"):
                ExperimentConfig.from_dict(spec)
            return
        cfg = ExperimentConfig.from_dict(spec)
        value = getattr(cfg, option)
        if option == "handover":  # a table: the options given, beside the defaults of the others
            assert value.model_dump().items() >= NON_DEFAULT[option].items()
            return
        # a [pbt] table that names no rule gets the spec's default one (eval_episodes is 10 here)
        assert (value.to_dict() if isinstance(value, PBTConfig) else value) == (
            PBTConfig.from_dict({"selection": DEFAULT_SELECTION, **NON_DEFAULT[option]}).to_dict() if option == "pbt"
            else NON_DEFAULT[option])
    else:
        with pytest.raises(ValueError) as info:
            ExperimentConfig.from_dict({**spec, **({"replay_from": "x"} if schedule == "replay" else {})})
        msg = str(info.value)
        assert msg.startswith(f"{option} = ") and f"not used by schedule {schedule!r}" in msg
        assert all(s in msg for s in schedules_using(option))


def test_an_option_left_at_its_default_is_not_an_error():
    """What older config.json files and ``to_dict`` of other tools write for every option."""
    cfg = ExperimentConfig.from_dict({"schedule": "none", "alpha": [0.0], "alpha_end": 0.0, "step_until": None,
                                      "pbt": PBTConfig().to_dict(), "adaptive": {}})
    assert cfg.schedule == "none" and "alpha" not in cfg.to_dict() and "pbt" not in cfg.to_dict()


def test_config_json_round_trips_and_holds_the_resolved_algorithm_table():
    cfg = ExperimentConfig.from_dict({"schedule": "step", "alpha": [0.0, 0.1], "step_until": 3, "population": 4,
                                      "iterations": 6, "ppo": {"learning_rate": 1e-3}})
    d = cfg.to_dict()
    assert d["schedule"] == "step" and d["alpha"] == [0.0, 0.1] and d["step_until"] == 3
    assert not {"alpha_end", "decay_iterations", "replay_from", "pbt", "adaptive", "ddpg", "td3"} & set(d)
    assert d["ppo"]["learning_rate"] == 1e-3 and d["ppo"]["num_minibatches"] == 32  # defaults recorded too
    again = ExperimentConfig.from_dict(json.loads(json.dumps(d)))
    assert again.to_dict() == d and again.algo_config() == cfg.algo_config()


def test_a_recorded_config_drops_options_its_schedule_never_used():
    """Figure 5's no-assist run recorded PBT's bounds, which no-assist never reads."""
    recorded = {"schedule": "none", "population": 4, "pbt": {**PBTConfig().to_dict(), "high": 10.0}}
    with pytest.raises(ValueError, match="pbt = .* not used by schedule 'none'"):
        ExperimentConfig.from_dict(recorded)
    cfg = ExperimentConfig.from_dict(recorded, recorded=True)
    assert "pbt" not in cfg.to_dict() and cfg.pbt == PBTConfig()


def test_every_committed_result_loads_and_matches_its_preset():
    """``reproduce`` skips and reuses committed runs only if their config.json still equals the preset."""
    found = sorted((REPO / "docs" / "results").glob("*/*/config.json"))
    if not found:
        pytest.skip("no committed results in this checkout")
    for path in found:
        figure, variant = path.parts[-3], path.parts[-2]
        recorded = ExperimentConfig.from_dict(read_run_config(path), source=str(path), recorded=True)
        preset = {c.name: c for c in preset_configs(figure, "paper")}
        assert _spec_key(recorded) == _spec_key(preset[variant]), path


def test_every_field_has_a_flag_or_goes_through_set():
    flags = {f.flag: f for f in spec_flags()}
    options = {a for action in build_parser()._subparsers._group_actions[0].choices["train"]._actions
               for a in action.option_strings}
    assert set(flags) <= options
    paths = {f.path for f in flags.values()}
    for name in ExperimentConfig.spec_keys():
        settable_by_set = name in ("figure", "env_kwargs", "eval_deterministic", "ppo", "ddpg", "td3", "pbt",
                                   "adaptive", "plugins")  # plugins: --import MODULE
        assert (name,) in paths or settable_by_set, name
    for name in PBTConfig.model_fields:
        assert ("pbt", name) in paths
    assert flags["--alpha-high"].path == ("pbt", "high") and flags["--alpha"].nargs == "+"
    assert all(f.help for f in flags.values())


def test_flags_toml_and_set_give_one_spec(tmp_path):
    from assistrl.cli import train_config

    parser = build_parser()
    spec = tmp_path / "spec.toml"
    spec.write_text('schedule = "pbt"\npopulation = 8\n[pbt]\nhigh = 0.5\n[ppo]\nnum_envs = 2\n')
    a = train_config(parser.parse_args(["train", "--config", str(spec)]))
    b = train_config(parser.parse_args(["train", "--schedule", "pbt", "--population", "8", "--alpha-high", "0.5",
                                        "--num-envs", "2"]))
    c = train_config(parser.parse_args(["train", "--set", "population=8", "--set", "pbt.high=0.5",
                                        "--set", "ppo.num_envs=2"]))
    assert a.to_dict() == b.to_dict() == c.to_dict()


def test_a_flag_the_schedule_ignores_is_one_line_naming_it(capsys, tmp_path):
    argv = ["train", "--schedule", "linear", "--alpha", "0.1", "--step-until", "3", "--out", str(tmp_path / "r")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "step_until = 3" in err and "only step uses it" in err
    assert not (tmp_path / "r").exists()


def test_the_spec_has_a_json_schema():
    schema = ExperimentConfig.model_json_schema()
    assert "options" in schema["properties"] and "population" in schema["properties"]


def test_a_field_changed_after_construction_is_what_trains_and_what_config_json_records():
    cfg = ExperimentConfig(population=2, steps_per_iteration=32, ppo={"num_envs": 2, "num_minibatches": 2})
    cfg.steps_per_iteration = 64
    cfg.ppo = {"num_envs": 4, "num_minibatches": 4, "learning_rate": 1e-2}
    cfg.validate()
    assert cfg.algo_config().steps_per_iteration == 64 and cfg.algo_config().num_envs == 4
    d = cfg.to_dict()
    assert d["steps_per_iteration"] == 64 and d["ppo"]["num_envs"] == 4 and d["ppo"]["learning_rate"] == 1e-2
    cfg.ppo = {"num_envs": 0}
    with pytest.raises(ValueError, match="ppo.num_envs = 0"):
        cfg.validate()
    step = ExperimentConfig(schedule="step", alpha=[0.1], population=2, iterations=4)
    step.step_until = 2
    assert step.to_dict()["step_until"] == 2
    with pytest.raises(AttributeError, match="schedule 'step' has no option 'alpha_end'"):
        step.alpha_end = 0.5


@pytest.mark.parametrize("spec, message", [
    ({"options": {"schedule": "none"}}, r"unknown key\(s\): \['options'\]"),
    ({"env_kwargs": {"continuous": "False"}}, r"env_kwargs.continuous = 'False' .* write false without quotes"),
    ({"iterations": "30"},
     r"iterations = '30' is not allowed: must be an integer \(a number, written without quotes: 30\)"),
    ({"ppo": {"learning_rate": ".001"}}, r"digit before the point: write 0.001"),
    ({"steps_per_iteration": 30}, r"^steps_per_iteration = 30 is not allowed: must be a positive multiple of num_envs"),
    ({"schedule": 3}, r"^schedule = 3 is not allowed"),
    ({"name": "a\nb"}, r"name = 'a\\nb' is not allowed"),
    ({"algo": "ddpg", "env_kwargs": {"continuous": True}, "ddpg": {"policy_delay": 1}},
     r"ddpg.policy_delay = 1 is not allowed: it is used with td3 only"),
    ({"algo": "td3", "env_kwargs": {"continuous": True}, "td3": {"ou_theta": 0.3}},
     r"td3.ou_theta = 0.3 is not allowed: it is used with noise = \"ou\" only"),
    ({"algo": "td3", "env_kwargs": {"continuous": True}, "td3": {"target_policy_noise": -0.1}},
     r"td3.target_policy_noise = -0.1 is not allowed: must be >= 0"),
])
def test_more_bad_values_are_named(spec, message):
    with pytest.raises(ValueError, match=message):
        ExperimentConfig.from_dict(spec)


def test_each_schedule_builds_the_curriculum_of_its_name(tmp_path):
    """One registry: every schedule a spec takes is built by its options model into a curriculum, PBT's
    for the PBT schedules, else one that drives the :class:`assistrl.schedules.fixed.Schedule` of that name."""
    from assistrl.run.folder import RESULTS_COLUMNS
    from assistrl.schedules.curriculum import PBTCurriculum, ScheduleCurriculum
    from assistrl.schedules.pbt import PBT

    source = tmp_path / "pbt-run"
    source.mkdir()
    columns = ["repeat", "iteration", "member", "alpha", "train_return", "train_success", "eval_return",
               "eval_success", "env_steps", "wall_time_s", "cloned_from"]
    assert RESULTS_COLUMNS[:len(columns)] == columns  # a table without the later columns (failed) reads too
    rows = [",".join(map(str, [0, i, m, 0.1 * (m + 1), 1.0, "", 2.0 * m, "", 64, 0.1, ""])) for i in range(3)
            for m in range(2)]
    (source / "results.csv").write_text(",".join(columns) + "\n" + "\n".join(rows) + "\n")
    for name in SCHEDULES:
        extra = {"replay": {"replay_from": str(source)}, "exponential": {"alpha": [0.1]}, **NEEDS}.get(name, {})
        cfg = ExperimentConfig(schedule=name, population=2, iterations=3, **extra)
        plan = cfg.make_curriculum(0)
        if name.startswith("pbt"):
            assert isinstance(plan, PBTCurriculum) and isinstance(plan.pbt, PBT), name
        else:
            assert isinstance(plan, ScheduleCurriculum) and plan.schedule.name == name, name
    assert ExperimentConfig(schedule="replay", population=2, iterations=3,
                            replay_from=str(source)).make_schedule().trace(3) == [0.2, 0.2, 0.2]


def test_an_exponential_schedule_needs_a_starting_alpha_above_zero(tmp_path, capsys):
    from assistrl.cli import main

    out = tmp_path / "run"
    assert main(["train", "--schedule", "exponential", "--population", "2", "--out", str(out)]) != 0
    err = capsys.readouterr().err
    assert "alpha = [0.0] is not allowed: every value must be > 0 for an exponential schedule" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    assert ExperimentConfig(schedule="exponential", alpha=[0.1], population=2).alpha == [0.1]
