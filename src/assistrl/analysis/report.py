"""``REPORT.md``: what was run, the plots, a verdict on each of the paper's claims, and the sections
that compare readings of the assist and the adaptive schedule.

This module only writes Markdown; it composes:

* :mod:`assistrl.analysis.claims`: the claims and the pure rules that decide them;
* :mod:`assistrl.analysis.evidence`: the numbers each claim is decided on, from the run folders;
* :mod:`assistrl.analysis.summary`: every variant's final numbers, claim or no claim;
* :mod:`assistrl.analysis.readings`: the claims side by side per reading of the assist (ablations);
* :mod:`assistrl.analysis.adaptive_report`: the adaptive schedule against PBT (not a claim);
* :mod:`assistrl.analysis.plots`: the figures it embeds.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from .adaptive_report import adaptive_section
from .attribution_claims import ATTRIBUTION_RULES
from .beyond import BEYOND_RULES
from .claims import CLAIM_DEFINITIONS, CLAIMS, HELD, NOT_HELD, NOT_RUN, RETURN_MARGIN, ClaimResult
from .evidence import Figures, evaluate_claims
from .fmt import md_cell
from .guide_claims import GUIDE_RULES
from .io import PathArg, base_figure, group_by_figure, load_figure_meta, load_runs
from .plots import PlotFile, plot_figures
from .readings import readings_section
from .selection_claims import SELECTION_RULES
from .stats import N_RESAMPLES, RANDOM_STATE, STATISTIC_DEFINITIONS
from .summary import variants_section

__all__ = ["write_report"]


def _rst_to_md(text: str) -> str:
    """Turn the reST markup of a docstring (``x``, :func:`x`) into Markdown code spans."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)
    return text.replace("``", "`")


def _max_finite(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _runs_table(figs: Figures) -> list[str]:
    lines = [
        "| figure | variant | env | algo | schedule | population | iterations | steps/iteration | eval episodes "
        "| repeats | seed | max env_steps | max wall_time_s | failed members |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for fig, variants in figs.items():
        for run in variants.values():
            c = run.config
            n_rep, n_it, n_mem = run.shape
            step_until = c.get("step_until") if run.schedule == "step" else None
            extra = f" (step_until {step_until})" if step_until is not None else ""
            env_steps, wall = _max_finite(run.columns["env_steps"]), _max_finite(run.columns["wall_time_s"])
            failed, members = run.failed_at_end()
            iterations = str(c.get("iterations", n_it))
            if not run.finished:
                iterations += f" ({run.unfinished_note})"
            cells = [
                fig,
                run.name,
                run.env or "?",
                run.algo or "?",
                run.schedule + extra,
                str(c.get("population", n_mem)),
                iterations,
                str(c.get("steps_per_iteration", "?")),
                str(c.get("eval_episodes", "?")),
                str(c.get("repeats", n_rep)),
                str(c.get("seed", "?")),
                "n/a" if env_steps is None else f"{env_steps:.0f}",
                "n/a" if wall is None else f"{wall:.0f}",
                f"{failed} of {members}" if failed else "0",
            ]
            lines.append("| " + " | ".join(md_cell(x) for x in cells) + " |")
    return lines


def _figure_wall_times(figs: Figures) -> list[str]:
    out = []
    for fig, variants in figs.items():
        metas = {json.dumps(m, sort_keys=True): m for r in variants.values() if (m := load_figure_meta(r.path))}
        for m in metas.values():
            if m.get("wall_time_s") is not None:
                line = f"- {fig}: {float(m['wall_time_s']):.0f} s wall time of the reproduce command(s)"
                if m.get("train_time_s") is not None:
                    line += f", {float(m['train_time_s']):.0f} s checkpointed training time of the runs"
                out.append(line + " (figure.json)")
    return out


_HEX = re.compile(r"[0-9a-f]{7}")


def _short_commit(text: str) -> str:
    """A commit's 7-character form when ``text`` starts with one, else ``text`` (e.g. "not recorded ...")."""
    word = text.split()[0] if text.split() else text
    return word[:7] if re.fullmatch(r"[0-9a-f]{7,40}", word) else text


def _trainer_commits(figs: Figures) -> list[str]:
    """Per figure, the commit(s) that trained each variant (``figure.json``), and a warning line when the
    figures were made by more than one commit: a member's numbers may differ between trainer versions,
    so claims that combine figures can compare runs of different trainers."""
    out: list[str] = []
    seen: set[str] = set()
    for fig, variants in figs.items():
        parts = []
        for name, r in variants.items():
            meta = load_figure_meta(r.path) or {}
            commits = (meta.get("variants") or {}).get(name, {}).get("commits") or []
            short = [_short_commit(str(c)) for c in commits]
            seen.update(c for c in short if _HEX.fullmatch(c))
            parts.append(f"{name} {', '.join(short) or 'not recorded'}")
        out.append(f"- {fig}: {'; '.join(parts)}")
    if len(seen) > 1:
        out.append(f"- These figures come from {len(seen)} different commits, not all necessarily the same trainer "
                   "version: where a claim combines figures (claim 3 takes no-assist from fig1), it may compare runs "
                   "of different trainers. docs/results/README.md says which commits share a trainer.")
    return out


def _commands(figs: Figures, command: str | None) -> list[str]:
    out = []
    if command:
        out.append(f"- report: `{command}`")
    for fig, variants in figs.items():
        cmds = {str(r.config["command"]) for r in variants.values() if r.config.get("command")}
        for r in variants.values():
            m = load_figure_meta(r.path)
            if m and m.get("command"):
                cmds.add(str(m["command"]))
        if cmds:
            out.extend(f"- {fig}: `{c}`" for c in sorted(cmds))
        elif fig.startswith("fig"):
            out.append(f"- {fig}: `assistrl reproduce {fig}` (inferred from the folder layout; no command recorded)")
    return out


def _what_was_run(figs: Figures, command: str | None) -> list[str]:
    """The report's title and its section on what was run: figures, runs, wall times, commands."""
    lines = ["# Reproduction report: Automated Dynamics Curriculums for Deep RL", ""]
    lines += ["## What was run", ""]
    variants = "; ".join(f"{f}: {', '.join(v)}" for f, v in figs.items())
    lines.append(f"Figures: {', '.join(figs) or 'none'}. Variants: {variants}.")
    lines.append("")
    lines += _runs_table(figs)
    lines.append("")
    lines.append("`max env_steps` and `max wall_time_s` are the largest values of those columns in the run's "
                 "results.csv; `failed members`: the members whose loss, weights or returns had become non-finite "
                 "by the last iteration of their repeat (results.csv's `failed` column), of all members of all "
                 "repeats.")
    unfinished = [f"{fig} {run.name} ({run.iterations_done} of {run.iterations_planned} iterations)"
                  for fig, variants in figs.items() for run in variants.values() if not run.finished]
    if unfinished:
        lines += ["", f"**Unfinished runs** (iterations done of planned): {'; '.join(unfinished)}. Their figures and "
                      "claims use the iterations done."]
    walls = _figure_wall_times(figs)
    if walls:
        lines += ["", "Wall time per figure:", *walls]
    commits = _trainer_commits(figs)
    if commits:
        lines += ["", "Trainer commits per variant (figure.json):", *commits]
    cmds = _commands(figs, command)
    if cmds:
        lines += ["", "Commands:", *cmds]
    notes = _figure_notes(figs)
    if notes:
        lines += ["", "How the runs were made (figure.json's note):", *notes]
    lines.append("")
    return lines


def _figure_notes(figs: Figures) -> list[str]:
    """Per figure, the ``note`` its ``figure.json`` keeps on how its runs were made (the load on the machine,
    a worktree, a copy, a run stopped on purpose), once per figure folder."""
    out: list[str] = []
    for fig, variants in figs.items():
        seen: set[str] = set()
        for r in variants.values():
            note = " ".join(str((load_figure_meta(r.path) or {}).get("note") or "").split())  # one list line
            if note and note not in seen:
                seen.add(note)
                out.append(f"- {fig}: {note}")
    return out


def _is_ablation(c: ClaimResult) -> bool:
    return base_figure(c.figures) not in (None, c.figures)


def _tally(rows: Sequence[ClaimResult]) -> str:
    counts = {v: sum(c.verdict == v for c in rows) for v in (HELD, NOT_HELD, NOT_RUN)}
    return f"{counts[HELD]} held, {counts[NOT_HELD]} not held, {counts[NOT_RUN]} not run"


def _unchecked_line(rows: Sequence[ClaimResult]) -> str:
    """One sentence naming the claims whose figure the report does not hold, grouped by that figure."""
    by_fig: dict[str, list[str]] = {}
    for c in rows:
        numbers = by_fig.setdefault(c.figure, [])
        if str(c.number) not in numbers:
            numbers.append(str(c.number))
    parts = [f"{' and '.join(n) if len(n) < 3 else ', '.join(n)} ({fig})" for fig, n in by_fig.items()]
    one = len(by_fig) == 1 and len(next(iter(by_fig.values()))) == 1
    return ("Not checked here, " + ("its figure not being among these runs: claim " if one else
            "their figures not being among these runs: claims ") + ", ".join(parts)
            + (". A report over that figure's folder as well checks it." if one else
               ". A report over those figures' folders as well checks them."))


def _claims_lines(claims: Sequence[ClaimResult], figs: Figures | None = None) -> list[str]:
    """The claims section: the verdicts' tally, the claims table and each claim's details.

    A row is listed when the figure it is checked on is in ``figs`` (all rows if ``figs`` is None); the
    other claims are named in one sentence, so a figure no claim reads (``her-push``) does not list the
    paper's claims as not run, and a partial report still says what it leaves out.
    """
    absent = [] if figs is None else [c for c in claims if c.figure not in figs]
    if figs is not None:
        claims = [c for c in claims if c.figure in figs]
    lines = ["## Claims", ""]
    if not claims:
        lines += [f"No claim is checked on {', '.join(figs or ()) or 'these runs'}.", ""]
        if absent:
            lines += [_unchecked_line(absent), ""]
        return lines
    paper_rows = [c for c in claims if not _is_ablation(c)]
    tallies = [f"{_tally(paper_rows)}."] if paper_rows else []
    if len(paper_rows) < len(claims):
        ablations = _tally([c for c in claims if _is_ablation(c)])
        tallies.append(f"Ablation rows (another reading of the assist): {ablations}.")
    lines += [" ".join(tallies) + " (One row per figure and rule a claim is checked on.)", ""]
    if absent:
        lines += [_unchecked_line(absent), ""]
    lines += ["| # | claim (paper) | figure | measured | verdict |", "| --- | --- | --- | --- | --- |"]
    for c in claims:
        lines.append(f"| {c.number} | {md_cell(c.claim)} | {c.figures} | {md_cell(c.measured)} | **{c.verdict}** |")
    lines.append("")
    detailed = [c for c in claims if c.details]
    if detailed:
        lines += ["### Claim details", ""]
        for c in detailed:
            on = f" on {c.figures}" if c.figures != CLAIMS[c.number][0] else ""
            lines.append(f"- Claim {c.number}{on} ({c.verdict}):")
            lines += [f"  - {d}" for d in c.details]
        lines.append("")
    return lines


def _figures_lines(figs: Figures, plots: Sequence[PlotFile], base: Path) -> list[str]:
    """The figures section: each figure's plots, embedded by their path relative to ``base``."""
    if not plots:
        return []
    lines = ["## Figures", ""]
    for fig in figs:
        mine = [p for p in plots if p.figure == fig]
        if not mine:
            continue
        lines += [f"### {fig}", ""]
        for p in mine:
            rel = Path(os.path.relpath(p.path, base)).as_posix()
            lines += [f"![{p.figure} {p.kind}]({rel})", "", f"*{p.caption.strip()}*", ""]
    return lines


def write_report(
    run_dirs: PathArg | Iterable[PathArg],
    out_path: PathArg,
    *,
    command: str | None = None,
    make_plots: bool = True,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    margin: float = RETURN_MARGIN,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> Path:
    """Write ``REPORT.md`` for run and/or figure folders; return its path.

    Args:
        run_dirs: run folders, figure folders, or a mix.
        out_path: the report file, or a directory (then ``<dir>/REPORT.md``). The PNGs are written by
            :func:`~assistrl.analysis.plots.plot_figures` into the same directory and embedded by
            relative path.
        command: the command that produced the report, shown in the header.
        make_plots: write and embed the plots (``False``: claims and tables only).
        thresholds, margin: see :func:`~assistrl.analysis.stats.threshold_for` and :data:`RETURN_MARGIN`.
        n_resamples, random_state: bootstrap settings.
    """
    out = Path(out_path)
    if out.is_dir() or (not out.suffix and not out.exists()):
        out = out / "REPORT.md"
    runs = load_runs(run_dirs)  # a damaged or missing run is refused before anything is written
    out.parent.mkdir(parents=True, exist_ok=True)
    figs = group_by_figure(runs)
    plots: list[PlotFile] = (plot_figures(runs, out.parent, n_resamples=n_resamples, random_state=random_state)
                             if make_plots else [])
    claims = evaluate_claims(runs, thresholds=thresholds, margin=margin, n_resamples=n_resamples,
                             random_state=random_state)

    lines = _what_was_run(figs, command)
    lines += _claims_lines(claims, figs)
    lines += variants_section(figs, thresholds=thresholds, n_resamples=n_resamples, random_state=random_state)
    lines += readings_section(figs, margin=margin, thresholds=thresholds, n_resamples=n_resamples,
                              random_state=random_state)
    lines += adaptive_section(figs, thresholds=thresholds, n_resamples=n_resamples, random_state=random_state,
                              plots=plots, base=out.parent)
    lines += _figures_lines(figs, plots, out.parent)
    definitions = (_rst_to_md(STATISTIC_DEFINITIONS).replace("1000 resamples", f"{n_resamples} resamples")
                   .replace("fixed seed 0", f"fixed seed {random_state}"))
    lines += ["## How the numbers are computed", "", definitions, "", CLAIM_DEFINITIONS]
    # the rules of the claims beyond the paper that have a row here, in claim order
    present = {r.number for r in claims}
    for rules in (BEYOND_RULES, SELECTION_RULES, GUIDE_RULES, ATTRIBUTION_RULES):
        shown = "".join(text for n, text in rules.items() if n in present)
        if shown:
            lines += ["", shown]
    out.write_text("\n".join(lines) + "\n")
    return out
