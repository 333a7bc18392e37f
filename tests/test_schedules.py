"""Assist schedules (the paper's baselines and ablations) and lineage traces of PBT runs."""

from __future__ import annotations

import csv
import io
import math

import pytest

from assistrl.run.lineage import best_final_member, lineage_members, lineage_trace
from assistrl.schedules.fixed import Constant, Exponential, Linear, NoAssist, Replay, Step

FIGURE4 = (0.0, 1e-4, 1e-3, 1e-2, 0.1, 1.0)

# --- schedules -----------------------------------------------------------------------------------


def test_no_assist():
    s = NoAssist()
    assert all(s(i, m) == 0.0 for i in range(60) for m in range(16))


def test_constant_scalar_and_spread_over_members():
    assert all(Constant(0.01)(i, m) == 0.01 for i in (0, 30, 59) for m in (0, 15))
    s = Constant(FIGURE4)
    assert [s(0, m) for m in range(16)] == [FIGURE4[m % 6] for m in range(16)]
    assert s(59, 7) == 1e-4  # constant in time
    assert Constant([0, 1])(0, 1) == 1.0 and isinstance(Constant([0, 1])(0, 1), float)


def test_step_switches_off_at_until():
    s = Step(FIGURE4, until=30)
    assert s(0, 5) == 1.0 and s(29, 5) == 1.0 and s(29, 2) == 1e-3
    assert s(30, 5) == 0.0 and s(59, 5) == 0.0
    assert Step(0.1, until=0)(0) == 0.0


def test_linear():
    s = Linear(0.1, 0.0, iterations=10)
    assert s(0) == 0.1
    assert s(5) == pytest.approx(0.05)
    assert s(10) == 0.0 and s(100) == 0.0
    up = Linear(0.0, 1.0, iterations=4)
    assert [up(i) for i in range(6)] == [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]
    spread = Linear([1.0, 0.5], 0.0, iterations=2)
    assert [spread(1, m) for m in range(4)] == [0.5, 0.25, 0.5, 0.25]


def test_a_decay_reaches_its_end_at_iteration_decay_iterations():
    """The documented rule: alpha is ``end`` from iteration ``iterations`` (the ramp) on, so a run of ``n``
    iterations trains its last at ``end`` with a ramp of ``n - 1``, and one step above it with the default
    ramp of ``n``."""
    from assistrl.spec.config import ExperimentConfig

    assert Linear(1.0, 0.0, iterations=5)(5) == 0.0 and Linear(1.0, 0.0, iterations=5)(4) > 0.0
    assert Exponential(1.0, 0.0, iterations=5)(5) == 0.0
    for schedule in ("linear", "exponential"):
        run = dict(schedule=schedule, alpha=[1.0], alpha_end=0.0, iterations=6, population=2)
        fitted = ExperimentConfig(**run, decay_iterations=5).make_schedule()
        default = ExperimentConfig(**run).make_schedule()
        assert fitted is not None and default is not None
        assert fitted(5) == 0.0 and fitted(4) > 0.0  # the last of 6 iterations (0-5) trains at alpha_end
        assert default(5) > 0.0
    assert ExperimentConfig(schedule="linear", alpha=[1.0], iterations=6).make_schedule()(5) == pytest.approx(1 / 6)


@pytest.mark.parametrize("schedule", ["linear", "exponential"])
@pytest.mark.parametrize("extra,noted", [([], True), (["--decay-iterations", "6"], True),
                                         (["--decay-iterations", "5"], False), (["--alpha-end", "1"], False)])
def test_train_says_in_one_line_when_a_decay_never_reaches_alpha_end(schedule, extra, noted, monkeypatch, capsys,
                                                                      tmp_path):
    import assistrl.api
    from assistrl.cli import main

    monkeypatch.setattr(assistrl.api, "train", lambda *a, **k: None)  # the spec only: no run
    assert main(["train", "--schedule", schedule, "--alpha", "1", "--iterations", "6", "--population", "2",
                 *extra, "--out", str(tmp_path / "run"), "--quiet"]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("assistrl: note:")]
    if not noted:
        assert notes == []
        return
    assert len(notes) == 1
    assert f"the {schedule} decay reaches alpha_end = 0 at iteration 6" in notes[0]
    assert "last iteration (5)" in notes[0] and "set decay_iterations = 5" in notes[0]
    if schedule == "linear" and not extra:
        assert "(the default, iterations)" in notes[0] and "trains at alpha 0.167" in notes[0]


def test_exponential():
    s = Exponential(1.0, 1e-4, iterations=4)
    assert [s(i) for i in range(7)] == pytest.approx([1.0, 0.1, 0.01, 1e-3, 1e-4, 1e-4, 1e-4])
    assert s(4) == 1e-4  # exactly end
    grow = Exponential(1e-3, 1e-1, iterations=2)
    assert grow(1) == pytest.approx(1e-2)


def test_exponential_to_zero():
    s = Exponential(0.1, 0.0, iterations=3)
    assert [s(i) for i in range(3)] == pytest.approx([0.1, 0.01, 0.001])
    assert s(3) == 0.0 and s(10) == 0.0
    t = Exponential(0.1, 0.0, iterations=2, zero_ratio=0.5)
    assert [t(i) for i in range(4)] == pytest.approx([0.1, 0.1 * 0.5**0.5, 0.0, 0.0])


def test_replay():
    r = Replay([0.0, 0.2, 0.1])
    assert [r(i, m) for i in range(5) for m in (0, 9)] == [0.0, 0.0, 0.2, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]


def test_trace_and_repr():
    assert Linear(1.0, 0.0, 2).trace(4) == [1.0, 0.5, 0.0, 0.0]
    assert repr(Constant(FIGURE4)) == f"Constant({list(FIGURE4)!r})"
    assert repr(Exponential(1.0, 0.0, 3)) == "Exponential(1.0, 0.0, iterations=3)"


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: Constant(-0.1), r"alphas = -0\.1 is not allowed: must be a finite number >= 0"),
        (lambda: Constant(math.nan), r"alphas = nan is not allowed: must be a finite number >= 0"),
        (lambda: Constant(math.inf), r"alphas = inf is not allowed: must be a finite number >= 0"),
        (lambda: Constant([]), r"alphas.*empty"),
        (lambda: Constant([0.1, -1]), r"alphas\[1\] = -1 is not allowed: must be a finite number >= 0"),
        (lambda: Constant("0.1"), r"alphas"),
        (lambda: Constant(True), r"alphas"),
        (lambda: Step(0.1, until=-1), r"until = -1 is not allowed: must be an integer >= 0"),
        (lambda: Step(0.1, until=2.5), r"until = 2\.5 is not allowed: must be an integer >= 0"),
        (lambda: Linear(0.1, 0.0, iterations=0), r"iterations = 0 is not allowed: must be an integer >= 1"),
        (lambda: Linear(0.1, -0.5, iterations=10), r"end = -0\.5 is not allowed: must be a finite number >= 0"),
        (lambda: Exponential(0.0, 0.1, iterations=10), r"start = 0\.0 is not allowed: must be a finite number > 0"),
        (lambda: Exponential(0.1, 0.0, iterations=10, zero_ratio=1.0),
         r"zero_ratio = 1\.0 is not allowed: must be a finite number in \(0, 1\)"),
        (lambda: Replay([]), r"trace.*empty"),
        (lambda: Replay(0.1), r"trace = 0\.1 is not allowed: must be a non-empty sequence"),
        (lambda: Replay([0.1, math.nan]), r"trace\[1\]"),
    ],
)
def test_bad_parameters_are_refused(build, match):
    with pytest.raises(ValueError, match=match):
        build()


@pytest.mark.parametrize("iteration, member, match",
                         [(-1, 0, "iteration"), (1.5, 0, "iteration"), (0, -2, "member"), (True, 0, "iteration")])
def test_bad_call_arguments_are_refused(iteration, member, match):
    with pytest.raises(ValueError, match=match):
        Constant(0.1)(iteration, member)


# --- the one schedule registry: the spec's --------------------------------------------------------


def test_every_built_in_schedule_is_registered_once_in_the_spec():
    from assistrl.spec.config import SCHEDULES

    assert SCHEDULES == ("none", "constant", "step", "linear", "exponential", "pbt", "pbt-no-assist", "replay",
                         "adaptive", "handover")


# --- lineage -------------------------------------------------------------------------------------

# A hand-built PBT table: 4 members, iterations 0..3, alpha = 10 * iteration + member so each value
# says where it came from. Exploits (cloned_from on the row of the iteration they follow):
#   after iteration 0: member 3 takes member 1's weights
#   after iteration 1: member 1 takes member 2's weights
#   after iteration 2: member 0 takes member 3's weights
#   after iteration 3: member 2 takes member 0's weights (after the end: does not change any trace)
CLONES = {(0, 3): 1, (1, 1): 2, (2, 0): 3, (3, 2): 0}


def _table(repeat=0, offset=0.0):
    rows = []
    for it in range(4):
        for m in range(4):
            rows.append(
                {
                    "repeat": repeat,
                    "iteration": it,
                    "member": m,
                    "alpha": float(10 * it + m) + offset,
                    "cloned_from": CLONES.get((it, m)),
                    "eval_return": float(m == 1 or m == 3) if it == 3 else 0.0,
                }
            )
    return rows


def _as_csv(rows):
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return list(csv.DictReader(io.StringIO(buf.getvalue())))


# Traced by hand:
#   member 0: iter 3 member 0 (30); row (2,0) cloned from 3 -> iter 2 member 3 (23); row (1,3) none ->
#             iter 1 member 3 (13); row (0,3) cloned from 1 -> iter 0 member 1 (1)
#   member 1: 31; (2,1) none -> 21; (1,1) from 2 -> 12; (0,2) none -> 2
#   member 2: 32; (2,2) none -> 22; (1,2) none -> 12; (0,2) none -> 2
#   member 3: 33; (2,3) none -> 23; (1,3) none -> 13; (0,3) from 1 -> 1
EXPECTED = {0: [1.0, 13.0, 23.0, 30.0], 1: [2.0, 12.0, 21.0, 31.0], 2: [2.0, 12.0, 22.0, 32.0],
            3: [1.0, 13.0, 23.0, 33.0]}


@pytest.mark.parametrize("member", range(4))
def test_lineage_trace_by_hand(member):
    assert lineage_trace(_table(), member) == EXPECTED[member]


@pytest.mark.parametrize("member", range(4))
def test_lineage_trace_from_csv_strings(member):
    rows = _as_csv(_table())
    assert rows[0]["cloned_from"] == "" and rows[0]["alpha"] == "0.0"
    assert lineage_trace(rows, member) == EXPECTED[member]


def test_lineage_members():
    assert lineage_members(_table(), 0) == [1, 3, 3, 0]
    assert lineage_members(_table(), 2) == [2, 2, 2, 2]


def test_lineage_trace_picks_the_repeat_and_accepts_nan_and_float_strings():
    rows = _table(repeat=0) + _table(repeat=1, offset=0.5)
    for row in rows:
        if row["cloned_from"] is None:
            row["cloned_from"] = math.nan if row["member"] % 2 else "None"
        else:
            row["cloned_from"] = f"{row['cloned_from']}.0"  # as a float column written by pandas
    assert lineage_trace(rows, 0, repeat=0) == EXPECTED[0]
    assert lineage_trace(rows, 0, repeat=1) == [x + 0.5 for x in EXPECTED[0]]
    assert lineage_trace(iter(rows), 3, repeat=1) == [x + 0.5 for x in EXPECTED[3]]  # a one-shot iterable


def test_lineage_trace_errors():
    with pytest.raises(ValueError, match="no rows for repeat 5"):
        lineage_trace(_table(), 0, repeat=5)
    with pytest.raises(ValueError, match="iteration 3, member 7"):
        lineage_trace(_table(), 7)
    holed = [r for r in _table() if (r["iteration"], r["member"]) != (1, 3)]
    with pytest.raises(ValueError, match="iteration 1, member 3"):
        lineage_trace(holed, 0)
    with pytest.raises(ValueError, match="two rows for iteration 0, member 0"):
        lineage_trace(_table() + _table()[:1], 0)
    with pytest.raises(ValueError, match="'cloned_from'"):
        lineage_trace([{k: v for k, v in r.items() if k != "cloned_from"} for r in _table()], 0)


def test_best_final_member():
    rows = _table()
    assert best_final_member(rows) == 1  # members 1 and 3 tie at 1.0: lowest index
    assert best_final_member(_as_csv(rows)) == 1
    for r in rows:
        if r["iteration"] == 3 and r["member"] == 1:
            r["eval_return"] = math.nan
    assert best_final_member(rows) == 3
    assert best_final_member(rows, metric="alpha") == 3
    with pytest.raises(ValueError, match="'train_return'"):
        best_final_member(rows, metric="train_return")
