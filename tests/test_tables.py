"""The run folder's tables are checked when read: a damaged ``results.csv``, ``lineage.csv`` or
``metrics.csv`` (a row cut in the middle, a missing column, a non-number where a number belongs) is
refused in one line naming the file and the line, by every command that reads it (``plot``, ``report``,
``render``, ``--schedule replay``); on resume, where the checkpoint holds every row, the tables are
rewritten from it, and the run ends as if nothing had happened."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from assistrl.cli import main
from assistrl.run.tables import read_csv_table

FLAGS = ["--population", "2", "--iterations", "3", "--steps-per-iteration", "32", "--eval-episodes", "1",
         "--num-workers", "0", "--set", "env_kwargs.max_episode_steps=50", "--set", "ppo.num_envs=2",
         "--set", "ppo.num_minibatches=2", "--set", "ppo.update_epochs=1", "--quiet", "--no-tensorboard"]


@pytest.fixture(scope="module")
def pbt_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tables") / "pbt"
    assert main(["train", *FLAGS, "--out", str(out)]) == 0
    return out


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True)


def cut_last_row(path: Path) -> int:
    """The file ends in the middle of its last row; returns that row's line number."""
    text = path.read_text()
    path.write_text(text[:-6])
    return len(_lines(path))


def cut_a_row(path: Path) -> int:
    """Line 3 loses its last cells (a row cut in the middle, the file going on after it)."""
    lines = _lines(path)
    lines[2] = ",".join(lines[2].rstrip("\n").split(",")[:4]) + "\n"
    path.write_text("".join(lines))
    return 3


def drop_column(path: Path, column: str) -> None:
    lines = [ln.rstrip("\n").split(",") for ln in _lines(path)]
    j = lines[0].index(column)
    path.write_text("".join(",".join(c[:j] + c[j + 1:]) + "\n" for c in lines))


def set_cell(path: Path, line: int, column: str, value: str) -> None:
    lines = [ln.rstrip("\n").split(",") for ln in _lines(path)]
    lines[line - 1][lines[0].index(column)] = value
    path.write_text("".join(",".join(c) + "\n" for c in lines))


DAMAGES = {
    "results-cut-last-row": ("results.csv", lambda p: f"line {cut_last_row(p)}"),
    "results-cut-row": ("results.csv", lambda p: f"line {cut_a_row(p)}: 4 cell(s) where the header has 12"),
    "results-missing-column": ("results.csv", lambda p: (drop_column(p, "eval_return"),
                                                         "missing column(s) eval_return")[1]),
    "results-not-a-number": ("results.csv", lambda p: (set_cell(p, 3, "eval_return", "abc"),
                                                       "line 3: column 'eval_return' must hold a number")[1]),
    "results-member-not-an-integer": ("results.csv", lambda p: (set_cell(p, 2, "member", "one"),
                                                                "line 2: column 'member'")[1]),
    "metrics-not-a-number": ("metrics.csv", lambda p: (set_cell(p, 4, "entropy", "x"),
                                                       "line 4: column 'entropy' must hold a number")[1]),
    "metrics-cut-row": ("metrics.csv", lambda p: f"line {cut_a_row(p)}"),
}


def damaged_copy(src: Path, dst: Path, damage: str) -> tuple[Path, str]:
    shutil.copytree(src, dst)
    (dst / ".lock").unlink(missing_ok=True)
    name, how = DAMAGES[damage]
    needle = how(dst / name)
    return dst / name, needle


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_plot_report_and_render_refuse_a_damaged_table_naming_file_and_line(tmp_path, capsys, pbt_run, damage):
    run, needle = damaged_copy(pbt_run, tmp_path / "run", damage)
    commands = [["plot", str(run.parent), "--out", str(tmp_path / "png")],
                ["report", str(run.parent), "--out", str(tmp_path / "REPORT.md")]]
    if run.name == "results.csv":
        commands.append(["render", str(run.parent), "--out", str(tmp_path / "x.gif")])
    for argv in commands:
        assert main(argv) == 2, argv
        line = one_line(capsys)
        assert str(run) in line and needle in line, (argv, line)
    assert not (tmp_path / "png").exists() and not (tmp_path / "REPORT.md").exists()
    assert not (tmp_path / "x.gif").exists()


@pytest.mark.parametrize("damage", ["results-cut-row", "results-not-a-number"])
def test_a_replay_of_a_damaged_run_is_refused_naming_file_and_line(tmp_path, capsys, pbt_run, damage):
    run, needle = damaged_copy(pbt_run, tmp_path / "src", damage)
    out = tmp_path / "replay"
    argv = ["train", *FLAGS, "--schedule", "replay", "--replay-from", str(run.parent), "--out", str(out)]
    assert main(argv) == 2
    line = one_line(capsys)
    assert "replay_from" in line and str(run) in line and needle in line, line
    assert not out.exists()


def _table(out: Path, name: str) -> list[dict]:
    with open(out / name, newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_time_s", "steps_per_s")} for r in csv.DictReader(f)]


@pytest.mark.parametrize("damage", ["results-cut-last-row", "results-missing-column", "metrics-not-a-number"])
def test_resume_rewrites_damaged_tables_from_the_checkpoint(tmp_path, capsys, pbt_run, damage):
    from assistrl.driver.experiment import run
    from assistrl.run.json_files import read_run_config
    from assistrl.spec.config import ExperimentConfig

    cfg = ExperimentConfig.from_dict(read_run_config(pbt_run), recorded=True)
    cut = tmp_path / "cut"
    run(cfg, cut, progress=False, tensorboard=False, stop_after=2)
    name, how = DAMAGES[damage]
    how(cut / name)
    capsys.readouterr()
    assert main(["train", "--resume", str(cut), "--quiet", "--no-tensorboard"]) == 0
    err = capsys.readouterr().err
    assert str(cut / name) in err and "checkpoint.pt holds every row so far: the tables are rewritten" in err, err
    for table in ("results.csv", "lineage.csv", "metrics.csv"):
        assert _table(cut, table) == _table(pbt_run, table), table


def test_resume_without_checkpoint_and_a_damaged_table_says_restart(tmp_path, capsys, pbt_run):
    run, needle = damaged_copy(pbt_run, tmp_path / "run", "results-not-a-number")
    (run.parent / "checkpoint.pt").unlink()
    assert main(["train", "--resume", str(run.parent), "--quiet", "--no-tensorboard"]) == 2
    line = one_line(capsys)
    assert needle in line and "--restart" in line, line


def test_the_reader_accepts_what_the_writer_writes_and_tables_of_other_tools(tmp_path, pbt_run):
    t = read_csv_table(pbt_run / "results.csv")
    assert len(t) == 6 and list(t.columns)[:3] == ["repeat", "iteration", "member"]
    crlf = tmp_path / "crlf.csv"  # csv.writer's default line ends, a blank line, an extra column
    crlf.write_bytes(b"repeat,iteration,member,note\r\n0,0,0,a b\r\n\r\n0,1,0,\r\n")
    t = read_csv_table(crlf, {"repeat": "key"}, ["repeat"])
    assert t.to_dict("records") == [{"repeat": "0", "iteration": "0", "member": "0", "note": "a b"},
                                    {"repeat": "0", "iteration": "1", "member": "0", "note": ""}]
    assert read_csv_table(tmp_path / "crlf.csv").shape == (2, 4)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert read_csv_table(empty).shape == (0, 0)
