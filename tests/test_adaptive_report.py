"""REPORT.md's "Adaptive schedule vs PBT at equal compute" section on hand-written run folders.

Every number is noise-free and known: 4 members x 10 iterations x 2 repeats, eval return
``base(t) + offset(m)``, members 0 and 1 (tied) above members 2 and 3 (tied), so the top half is
members 0 and 1 with the same value (its bootstrap CI collapses to it) and the population mean is
``base(t)``. The final window of 10 iterations is iteration 9 alone.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from assistrl.analysis import write_report
from assistrl.analysis.adaptive_report import ADAPTIVE_SECTION, adaptive_section
from assistrl.analysis.stats import bootstrap_ci

NR = 100  # bootstrap resamples (speed)
MEMBERS, ITERATIONS, REPEATS = 4, 10, 2
COLUMNS = ["repeat", "iteration", "member", "alpha", "train_return", "train_success", "eval_return", "eval_success",
           "env_steps", "wall_time_s", "cloned_from"]
Fn = Callable[[int, int], float]


def write_run(path: Path, *, name: str, figure: str, schedule: str, eval_fn: Fn, alpha_fn: Fn = lambda t, m: 0.0,
              success_fn: Fn | None = None, env: str = "LunarLander-v3") -> Path:
    """config.json and results.csv of one variant; the functions take (iteration, member), equal in every repeat."""
    path.mkdir(parents=True, exist_ok=True)
    cfg = {"name": name, "figure": figure, "env": env, "algo": "ppo", "schedule": schedule, "population": MEMBERS,
           "iterations": ITERATIONS, "steps_per_iteration": 4000, "eval_episodes": 10, "repeats": REPEATS, "seed": 0}
    (path / "config.json").write_text(json.dumps(cfg))
    with (path / "results.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in range(REPEATS):
            for t in range(ITERATIONS):
                for m in range(MEMBERS):
                    ev = eval_fn(t, m)
                    succ = "" if success_fn is None else f"{success_fn(t, m):g}"
                    w.writerow([r, t, m, f"{alpha_fn(t, m):g}", f"{ev - 10:g}", succ, f"{ev:g}", succ,
                                (t + 1) * 4000, t + 1, ""])
    return path


def spread(rate: float, offset: float) -> Fn:
    """Eval return ``rate * t`` plus ``offset`` for members 0-1, minus it for members 2-3."""
    return lambda t, m: rate * t + (offset if m < 2 else -offset)


# no-assist: top half 10t + 15 (reaches 100 at t = 9), population 10t (never); final top 105, population 90
# adaptive:  top half 20t + 15 (reaches at t = 5),      population 20t (t = 5); final top 195, population 180
# pbt:       top half 20t + 115 (t = 0),                population 20t (t = 5); final top 295, population 180
def adaptive_folder(root: Path, variants: tuple[str, ...] = ("no-assist", "adaptive", "pbt")) -> Path:
    fig = root / "adaptive"
    specs = {
        "no-assist": dict(schedule="none", eval_fn=spread(10, 15)),
        "adaptive": dict(schedule="adaptive", eval_fn=spread(20, 15), alpha_fn=lambda t, m: (0.0, 1e-4, 1e-2, 1.0)[m]),
        "pbt": dict(schedule="pbt", eval_fn=spread(20, 115), alpha_fn=lambda t, m: 1e-3 * (1 + t)),
    }
    for v in variants:
        write_run(fig / v, name=v, figure="adaptive", **specs[v])
    (fig / "figure.json").write_text(json.dumps({"figure": "adaptive", "budget": "paper", "wall_time_s": 1.0}))
    return fig


def section(text: str) -> str:
    start = text.index(f"## {ADAPTIVE_SECTION}")
    end = text.index("\n## ", start + 3)
    return text[start:end]


def table_rows(text: str) -> dict[str, list[str]]:
    rows = [ln for ln in section(text).splitlines() if ln.startswith("| ") and not ln.startswith("| variant")]
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in rows if not ln.startswith("| ---")]
    return {c[0]: c[1:] for c in cells}


def ci_text(sample: list[float]) -> str:
    lo, hi = bootstrap_ci(np.array(sample), n_resamples=NR)
    return f"{np.mean(sample):.1f} [{lo:.1f}, {hi:.1f}]"


def test_adaptive_section_table_sentences_and_plot(tmp_path: Path) -> None:
    fig = adaptive_folder(tmp_path)
    report = write_report([fig], fig / "REPORT.md", n_resamples=NR)
    text = report.read_text()

    # the claims are untouched and come first; the section sits between them and the figures
    assert text.index("## Claims") < text.index(f"## {ADAPTIVE_SECTION}") < text.index("## Figures")
    assert "No claim is checked on adaptive." in text  # none of the claims reads the adaptive figure
    sec = section(text)
    assert "### adaptive (LunarLander-v3, PPO)" in sec
    assert "| variant | schedule | top half: first iteration with eval return >= 100 |" in sec
    assert ("eval return >= 100 (\"never\" if it does not). Final: the mean eval return over iteration 9 "
            "(the last 10%") in sec
    assert ("Equal compute: every variant present ran 4 members x 10 iterations x 4000 steps per iteration, "
            "2 repeat(s).") in sec

    rows = table_rows(text)
    assert list(rows) == ["no-assist", "adaptive", "pbt-no-assist", "pbt"]
    # final-window samples in pooled order (repeat 0 members 0-3, repeat 1 members 0-3)
    assert rows["no-assist"] == ["none", "9", "105.0 [105.0, 105.0]", "never", ci_text([105, 105, 75, 75] * 2)]
    assert rows["adaptive"] == ["adaptive", "5", "195.0 [195.0, 195.0]", "5", ci_text([195, 195, 165, 165] * 2)]
    assert rows["pbt"] == ["pbt", "0", "295.0 [295.0, 295.0]", "5", ci_text([295, 295, 65, 65] * 2)]
    assert rows["pbt-no-assist"] == ["not run"] * 5

    pop = {"adaptive": ci_text([195, 195, 165, 165] * 2), "pbt": ci_text([295, 295, 65, 65] * 2),
           "no-assist": ci_text([105, 105, 75, 75] * 2)}
    lines = [ln[2:] for ln in sec.splitlines() if ln.startswith("- ")]
    assert lines[0] == ("Top half, final eval return: adaptive 195.0 [195.0, 195.0] is worse than "
                        "pbt 295.0 [295.0, 295.0]: "
                        "its upper bound 195.0 is below pbt's lower bound 295.0.")
    assert lines[1] == ("Top half, final eval return: adaptive 195.0 [195.0, 195.0] is better than no-assist "
                        "105.0 [105.0, 105.0]: its lower bound 195.0 is above no-assist's upper bound 105.0.")
    assert lines[2] == (f"Population mean, final eval return: adaptive {pop['adaptive']} and pbt {pop['pbt']} are not "
                        "distinguishable: their 95% intervals overlap.")
    assert lines[3].startswith(f"Population mean, final eval return: adaptive {pop['adaptive']} "
                               "is better than no-assist "
                               f"{pop['no-assist']}: its lower bound ")
    assert len(lines) == 4

    # the plots: the schedule plot and the usual eval-return plot, in the figure folder, embedded
    assert (fig / "adaptive_alpha.png").stat().st_size > 0
    assert (fig / "adaptive_eval_return.png").stat().st_size > 0
    assert "Assist schedules: [adaptive_alpha.png](adaptive_alpha.png)" in sec
    assert "![adaptive alpha](adaptive_alpha.png)" in text
    caption = re.search(r"!\[adaptive alpha\]\(adaptive_alpha.png\)\n\n\*(.*)\*", text).group(1)
    assert "median alpha over all members of all repeats" in caption and "25-75%" in caption
    assert "clipped below at 1e-05: alpha 0 is drawn at 1e-05" in caption
    assert "Not drawn: no-assist (schedule none)." in caption


def test_missing_variants_and_fetch_metric(tmp_path: Path) -> None:
    """FetchReach: eval_success >= 0.5; pbt and pbt-no-assist absent give "not run" rows, no error."""
    fig = tmp_path / "adaptive-fetch"
    # success = 0.1 t for members 0-1, 0 for members 2-3: top half 0.1 t (reaches 0.5 at t = 5),
    # population 0.05 t (t = 10: never)
    succ: Fn = lambda t, m: 0.1 * t if m < 2 else 0.0  # noqa: E731
    write_run(fig / "no-assist", name="no-assist", figure="adaptive-fetch", schedule="none", env="FetchReach-v4",
              eval_fn=lambda t, m: -50.0 + (5 * t if m < 2 else 0), success_fn=lambda t, m: 0.0)
    write_run(fig / "adaptive", name="adaptive", figure="adaptive-fetch", schedule="adaptive", env="FetchReach-v4",
              eval_fn=lambda t, m: -50.0 + (5 * t if m < 2 else 0), success_fn=succ, alpha_fn=lambda t, m: 0.1 * m)
    report = write_report([fig], tmp_path / "REPORT.md", n_resamples=NR, make_plots=False)
    text = report.read_text()
    sec = section(text)
    assert "### adaptive-fetch (FetchReach-v4, PPO)" in sec
    assert "top half: first iteration with eval success >= 0.5" in sec
    rows = table_rows(text)
    assert rows["no-assist"][:4] == ["none", "never", "0.00 [0.00, 0.00]", "never"]
    assert rows["adaptive"][:3] == ["adaptive", "5", "0.90 [0.90, 0.90]"]
    assert rows["adaptive"][3] == "never"
    assert rows["adaptive"][4].startswith("0.45 [")
    assert rows["pbt"] == ["not run"] * 5 and rows["pbt-no-assist"] == ["not run"] * 5
    lines = [ln[2:] for ln in sec.splitlines() if ln.startswith("- ")]
    assert lines[0] == "Top half, final eval success: adaptive vs pbt: not compared (pbt not run)."
    assert lines[1].startswith("Top half, final eval success: adaptive 0.90 [0.90, 0.90] is better than no-assist")
    assert lines[2] == "Population mean, final eval success: adaptive vs pbt: not compared (pbt not run)."


def test_no_adaptive_figure_no_section(tmp_path: Path) -> None:
    assert adaptive_section({"fig1": {}}) == []
    fig = adaptive_folder(tmp_path, variants=("no-assist",))
    sec = section(write_report([fig], fig / "REPORT.md", n_resamples=NR, make_plots=False).read_text())
    assert "adaptive vs pbt: not compared (adaptive and pbt not run)." in sec
    assert table_rows(sec + "\n## end")["adaptive"] == ["not run"] * 5
