"""Plots of run folders in the style of the paper's Figures 1-6.

:func:`plot_runs` writes, for each figure (a figure folder, or runs sharing ``config["figure"]``):

* ``<fig>_eval_return.png``: evaluation return (alpha 0) vs iteration, one line per variant;
* ``<fig>_train_return.png``: training return (with the variant's assist) likewise;
* ``<fig>_eval_success.png``: evaluation success rate, for goal environments (FetchReach);
* ``<fig>_alpha.png``: the assist schedule of every variant whose schedule is ``pbt`` (median alpha of
  the top half, log scale); in an adaptive-schedule figure (``adaptive``, ``adaptive-<env>``, or any
  figure with a variant whose schedule is ``adaptive``) it also draws each ``adaptive`` variant's
  median alpha over all members with a 25-75% band, and alpha 0 is drawn at the axis bottom
  (:data:`ALPHA_FLOOR`);
* ``<fig>_<variant>_eval_return_by_alpha.png`` and ``<fig>_<variant>_train_return_by_alpha.png`` for
  variants whose schedule is ``constant`` or ``step`` (Figures 3 and 4): one line per assigned alpha,
  with a vertical line where a step schedule switches assist off;
* ``<fig>_assist_stage.png`` for a figure whose runs record ``assist_stage`` (FetchPush,
  FetchPickAndPlace): the assist's stage at the end of the training episodes, per variant, its axis
  labelled with the stage names of the runs' assist (:func:`assistrl.assist.stages_of`);
* ``<fig>_learner_success.png`` for a figure with a run whose results.csv has ``learner_success`` (a
  jump-start guide): the learner's own success in training, per variant, beside its train_success, which
  credits the guide's steps too;
* ``<fig>_<variant>_diagnostics.png`` for every variant whose run folder has ``metrics.csv``: the
  training diagnostics (PPO: approx_kl, entropy, explained variance; DDPG/TD3: critic loss, mean Q,
  actor loss) as top-half mean with band, and every member's alpha over iterations (repeat 0) with
  PBT's exploits marked.

Lines and bands are defined in :mod:`assistrl.analysis.stats` (top-half mean, bootstrap 95% CI
pooled over repeats; assigned-alpha groups use all their members). Only matplotlib's Agg canvas is
used (no pyplot, no global state).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..schedules.facts import schedule_facts
from ..spec.presets import read_preset
from .groups import alpha_groups, group_band, population_quantiles, step_switch_iteration
from .io import PathArg, RunData, group_by_figure, load_metrics, load_runs
from .stats import (
    GROUPED_SCHEDULES,
    N_RESAMPLES,
    RANDOM_STATE,
    Band,
    is_grouped,
    top_half_band,
    top_half_mean,
    top_half_median,
)

__all__ = ["ALPHA_FLOOR", "EXTENSION_FIGURES", "GROUPED_SCHEDULES", "PAPER_FIGURES", "PlotFile", "is_adaptive_figure",
           "plot_figures", "plot_runs"]


#: What each of the paper's figures shows (used in titles and captions).
PAPER_FIGURES: dict[str, str] = {
    "fig1": "Figure 1: PPO with and without an assist schedule (PBT)",
    "fig2": "Figure 2: PBT exploitation without assist vs assist",
    "fig3": "Figure 3: naive schedule, assist switched off halfway",
    "fig4": "Figure 4: constant assist (no modulation)",
    "fig5": "Figure 5: PPO with and without assist, sparse FetchReach",
    "fig6": "Figure 6: DDPG with and without assist, sparse FetchReach",
}

#: Experiments beyond the paper (``assistrl reproduce adaptive``), titles as for :data:`PAPER_FIGURES`.
EXTENSION_FIGURES: dict[str, str] = {
    "adaptive": "Adaptive (population-free) assist schedule vs PBT at equal compute",
    "adaptive-fetch": "Adaptive (population-free) assist schedule vs PBT at equal compute, sparse FetchReach",
    "push": "PPO with and without assist (PBT), sparse FetchPush",
    "push-force": "PPO with and without assist (PBT, force reading), sparse FetchPush",
    "her-reach": "DDPG + HER with and without assist (PBT), sparse FetchReach",
    "mountaincar": "PPO with and without assist (PBT), MountainCarContinuous",
    "her-push": "TD3 + HER with and without assist (PBT), sparse FetchPush",
}

#: Alpha plot of an adaptive figure: the log axis is clipped below at this value, where alpha 0 is
#: drawn (tick labelled 0); lowered to a decade below the smallest positive alpha if that is not above it.
ALPHA_FLOOR = 1e-5

_VARIANT_COLORS = {"pbt": "C0", "no-assist": "C1", "pbt-no-assist": "C2", "adaptive": "C3"}
_METRIC_LABEL = {
    "eval_return": "Evaluation return (alpha = 0)",
    "train_return": "Training return (with assist)",
    "eval_success": "Evaluation success rate (alpha = 0)",
    "alpha": "Assist alpha",
}
_METRIC_TITLE = {
    "eval_return": "evaluation return, no assist",
    "train_return": "training return, assist on",
    "eval_success": "evaluation success rate, no assist",
    "alpha": "learned assist schedule",
}


@dataclass(frozen=True)
class PlotFile:
    """One written PNG.

    Attributes:
        path: where it was written.
        figure: the figure label (``"fig1"``, ...).
        kind: ``eval_return``, ``train_return``, ``eval_success``, ``alpha``,
            ``eval_return_by_alpha``, ``train_return_by_alpha``, ``diagnostics``, ``assist_stage`` or
            ``learner_success``.
        caption: a caption describing exactly what is drawn.
        variant: the variant of a by-alpha plot, else ``None``.
    """

    path: Path
    figure: str
    kind: str
    caption: str
    variant: str | None = None


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-") or "run"


def _fig_title(fig: str) -> str:
    """The title of a figure's plots: the paper's or the extension's caption above, else the ``title`` of
    the shipped preset of that name, else the figure label itself."""
    known = PAPER_FIGURES.get(fig) or EXTENSION_FIGURES.get(fig)
    return known or str((read_preset(fig) or {}).get("title") or fig)


def is_adaptive_figure(label: str, runs: Iterable[RunData] = ()) -> bool:
    """True for the adaptive-schedule experiments: label ``adaptive`` or ``adaptive-<...>``, or any of
    ``runs`` with schedule ``adaptive``."""
    return label == "adaptive" or label.startswith("adaptive-") or any(
        schedule_facts(r.schedule).alpha_plot == "members" for r in runs)


def _describe_runs(runs: Sequence[RunData]) -> str:
    """The runs' environments and algorithms, and which runs are unfinished (iterations done of planned)."""
    envs = sorted({r.env for r in runs if r.env})
    algos = sorted({r.algo.upper() for r in runs if r.algo})
    unfinished = [f"{r.name} {r.unfinished_note}" for r in runs if not r.finished]
    return ", ".join(envs + algos) + (f" [{'; '.join(unfinished)}]" if unfinished else "")


def _nothing_to_draw(ax: Axes, runs: Sequence[RunData], column: str) -> str:
    """Say on the axes, and return for the caption, why a figure has no curve: every member failed, or
    ``column`` has no finite value (no training episode finished, for ``train_return``)."""
    all_failed = all(r.failed_at_end()[0] == r.failed_at_end()[1] for r in runs)
    why = ("every member failed (non-finite loss, weights or returns; results.csv's failed column)" if all_failed
           else f"no finite {column} in any run")
    ax.text(0.5, 0.5, f"nothing to draw: {why}", transform=ax.transAxes, ha="center", va="center", fontsize=9,
            wrap=True)
    return f"Nothing to draw: {why}. "


def _format_alpha(a: float) -> str:
    return "0" if a == 0 else f"{a:g}"


def _draw_band(ax: Axes, b: Band, label: str, color: str | tuple[float, ...]) -> None:
    ok = np.isfinite(b.center)
    ax.plot(b.iterations[ok], b.center[ok], color=color, lw=2.0, label=label)
    okb = ok & np.isfinite(b.low) & np.isfinite(b.high)
    ax.fill_between(b.iterations, np.where(okb, b.low, np.nan), np.where(okb, b.high, np.nan), color=color, alpha=0.25,
                    lw=0)


def _new_axes(title: str, ylabel: str) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(7.0, 4.4), dpi=110, layout="constrained")
    ax = fig.subplots()
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("Iteration")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    return fig, ax


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def _variant_color(name: str, i: int) -> str:
    return _VARIANT_COLORS.get(name, f"C{(i + 3) % 10}")


def _population_text(runs: Sequence[RunData]) -> str:
    parts = []
    for r in runs:
        n_rep, _, n_mem = r.shape
        parts.append(f"{r.name}: {n_rep} repeat(s) x {n_mem} members")
    return "; ".join(parts)


def _plot_variants(
    fig_label: str, runs: Sequence[RunData], column: str, out_dir: Path, n_resamples: int, random_state: int
) -> PlotFile | None:
    """Top-half mean of ``column`` per variant (ranked by eval_return), with bootstrap bands."""
    fig, ax = _new_axes(f"{_fig_title(fig_label)}\n{_describe_runs(runs)}: {_METRIC_TITLE[column]}",
                        _METRIC_LABEL[column])
    drawn = 0
    for i, run in enumerate(runs):
        values = run.grid(column)
        if not np.isfinite(values).any():
            continue
        b = top_half_band(values, run.grid("eval_return"), "mean", iterations=run.iterations, n_resamples=n_resamples,
                          random_state=random_state)
        _draw_band(ax, b, run.name, _variant_color(run.name, i))
        drawn += 1
    empty = "" if drawn else _nothing_to_draw(ax, runs, column)
    if column == "eval_success":
        ax.set_ylim(-0.05, 1.05)
    if drawn:
        ax.legend(fontsize=8)
    path = _save(fig, out_dir / f"{fig_label}_{column}.png")
    caption = empty + (
        f"{_fig_title(fig_label)} — {_METRIC_LABEL[column].lower()} vs iteration ({_describe_runs(runs)}). "
        f"Thick line: mean of the top half of the population (ranked by evaluation return at each iteration); "
        f"shaded: bootstrapped 95% CI pooled over repeats ({_population_text(runs)}). "
        + ("Evaluation is always without assist. " if column.startswith("eval")
           else "Training returns are with the variant's assist on. ")
    )
    return PlotFile(path, fig_label, column, caption)


def _plot_alpha(fig_label: str, runs: Sequence[RunData], out_dir: Path, n_resamples: int,
                random_state: int) -> PlotFile | None:
    """Median alpha of the top half for the PBT variants, log scale."""
    pbt = [r for r in runs if schedule_facts(r.schedule).alpha_plot == "top-half"]
    if not pbt:
        return None
    fig, ax = _new_axes(f"{_fig_title(fig_label)}\n{_describe_runs(pbt)}: {_METRIC_TITLE['alpha']}",
                        _METRIC_LABEL["alpha"])
    positive = False
    for i, run in enumerate(runs):
        if schedule_facts(run.schedule).alpha_plot != "top-half":
            continue
        alpha, ev = run.grid("alpha"), run.grid("eval_return")
        color = _variant_color(run.name, i)
        b = top_half_band(alpha, ev, "median", iterations=run.iterations, n_resamples=n_resamples,
                          random_state=random_state)
        _draw_band(ax, b, f"{run.name} (median of top half, all repeats)", color)
        if alpha.shape[0] > 1:
            for r in range(alpha.shape[0]):
                ax.plot(run.iterations, top_half_median(alpha[r], ev[r]), color=color, lw=0.7, alpha=0.5)
        positive = positive or bool((np.isfinite(b.center) & (b.center > 0)).any())
    if positive:
        ax.set_yscale("log", nonpositive="mask")
    ax.legend(fontsize=8)
    path = _save(fig, out_dir / f"{fig_label}_alpha.png")
    caption = (
        f"{_fig_title(fig_label)} — assist schedule learned by PBT ({_describe_runs(pbt)}). "
        "Thick line: median alpha of the top half of the population (ranked by evaluation return at each iteration), "
        "pooled over repeats; shaded: bootstrapped 95% CI of that median; thin lines: the same median for each repeat. "
        "Alpha at an iteration is the alpha the member trained with during it. Log scale."
    )
    return PlotFile(path, fig_label, "alpha", caption)


def _alpha_floor(curves: Iterable[np.ndarray]) -> float:
    """:data:`ALPHA_FLOOR`, or a decade below the smallest positive finite value if that is lower."""
    pos = [c[np.isfinite(c) & (c > 0)] for c in curves]
    pos = [p for p in pos if p.size]
    smallest = min(float(p.min()) for p in pos) if pos else ALPHA_FLOOR
    if smallest > ALPHA_FLOOR:
        return ALPHA_FLOOR
    return 10.0 ** (math.floor(math.log10(smallest)) - 1)


def _plot_adaptive_alpha(fig_label: str, runs: Sequence[RunData], out_dir: Path, n_resamples: int,
                         random_state: int) -> PlotFile | None:
    """Adaptive figure: median alpha over all members (25-75% band) of each ``adaptive`` variant and
    the median top-half alpha (bootstrap band) of each ``pbt`` variant, log axis with alpha 0 at the
    bottom."""
    drawn = [r for r in runs if schedule_facts(r.schedule).alpha_plot is not None]
    if not drawn:
        return None
    curves: list[tuple[RunData, np.ndarray, np.ndarray, np.ndarray, str, str]] = []
    for i, run in enumerate(runs):
        if schedule_facts(run.schedule).alpha_plot is None:
            continue
        color = _variant_color(run.name, i)
        alpha = run.grid("alpha")
        if schedule_facts(run.schedule).alpha_plot == "members":
            q = population_quantiles(alpha)
            curves.append((run, q[:, 1], q[:, 0], q[:, 2], f"{run.name} (median of all members, 25-75% band)", color))
        else:
            b = top_half_band(alpha, run.grid("eval_return"), "median", iterations=run.iterations,
                              n_resamples=n_resamples, random_state=random_state)
            curves.append((run, b.center, b.low, b.high, f"{run.name} (median of top half, 95% CI)", color))
    floor = _alpha_floor(c for _, center, lo, hi, _, _ in curves for c in (center, lo, hi))
    fig, ax = _new_axes(f"{_fig_title(fig_label)}\n{_describe_runs(drawn)}: assist schedules", _METRIC_LABEL["alpha"])
    top = floor
    for run, center, lo, hi, label, color in curves:
        clip = [np.where(np.isfinite(c), np.maximum(c, floor), np.nan) for c in (center, lo, hi)]
        top = max([top] + [float(np.nanmax(c)) for c in clip if np.isfinite(c).any()])
        band = Band(run.iterations.astype(float), clip[0], clip[1], clip[2], np.zeros(len(center), dtype=int))
        _draw_band(ax, band, label, color)
    ax.set_yscale("log")
    hi_exp = max(math.ceil(math.log10(top)), math.floor(math.log10(floor)) + 1)
    lo_exp = round(math.log10(floor))
    ticks = [10.0 ** k for k in range(lo_exp, hi_exp + 1)]
    ax.set_yticks(ticks, ["0"] + [f"{t:g}" for t in ticks[1:]])
    ax.minorticks_off()
    ax.set_ylim(floor / 10 ** 0.15, ticks[-1] * 10 ** 0.15)
    ax.legend(fontsize=8)
    path = _save(fig, out_dir / f"{fig_label}_alpha.png")
    others = ", ".join(f"{r.name} (schedule {r.schedule})" for r in runs
                       if schedule_facts(r.schedule).alpha_plot is None)
    parts = []
    if any(schedule_facts(r.schedule).alpha_plot == "members" for r in drawn):
        parts.append("adaptive schedule: thick line the median alpha over all members of all repeats at each "
                     "iteration (every member follows its own schedule, none is selected), shaded the 25-75% "
                     "range of those alphas")
    if any(schedule_facts(r.schedule).alpha_plot == "top-half" for r in drawn):
        parts.append("PBT: thick line the median alpha of the top half of the population (ranked by evaluation "
                     "return at each iteration) pooled over repeats, shaded the bootstrapped 95% CI of that median")
    what = "; ".join(parts)
    caption = (
        f"{_fig_title(fig_label)} — assist schedules ({_describe_runs(drawn)}). {what[0].upper()}{what[1:]}. "
        "Alpha at an iteration is the alpha the member trained with during it. "
        f"Log y axis, clipped below at {floor:g}: alpha 0 is drawn at {floor:g}, the axis bottom (tick labelled 0)."
        + (f" Not drawn: {others}." if others else "")
    )
    return PlotFile(path, fig_label, "alpha", caption)


def _plot_by_alpha(
    fig_label: str, run: RunData, column: str, out_dir: Path, n_resamples: int, random_state: int
) -> PlotFile | None:
    """One line per assigned alpha (all members of the group), for constant / step schedules."""
    groups = alpha_groups(run)
    values = run.grid(column)
    if not groups:
        return None
    switch = step_switch_iteration(run) if run.schedule == "step" else None
    what = "assist switched off" if run.schedule == "step" else "constant assist"
    fig, ax = _new_axes(f"{_fig_title(fig_label)}\n{_describe_runs([run])}, {run.name}: {_METRIC_TITLE[column]}",
                        _METRIC_LABEL[column])
    empty = "" if np.isfinite(values).any() else _nothing_to_draw(ax, [run], column)
    keys = list(groups)
    pos = [k for k in keys if k > 0]
    norm = Normalize(vmin=math.log10(min(pos)) - 1, vmax=math.log10(max(pos))) if pos else None
    # an ordered palette whose hues stay apart for the paper's six alphas (viridis put 0.01 and 0.1
    # in near-identical greens); the pale-yellow end is left out so every line shows on white
    cmap = colormaps["plasma"]
    for k in keys if not empty else []:
        mask = groups[k]
        color = "black" if k == 0 or norm is None else cmap(0.85 * float(norm(math.log10(k))))
        b = group_band(values, mask, "mean", iterations=run.iterations, n_resamples=n_resamples,
                       random_state=random_state)
        _draw_band(ax, b, f"alpha = {_format_alpha(k)} (n={int(mask.sum())})", color)
    if switch is not None:
        ax.axvline(switch, color="tab:blue", ls="--", lw=1.5, label=f"assist off (iteration {switch})")
    if not empty:
        ax.legend(fontsize=7, ncol=2)
    path = _save(fig, out_dir / f"{fig_label}_{_slug(run.name)}_{column}_by_alpha.png")
    caption = empty + (
        f"{_fig_title(fig_label)} — {_METRIC_LABEL[column].lower()} vs iteration, {what} "
        f"({_describe_runs([run])}, variant {run.name}). "
        "One line per assigned alpha (the member's alpha at the first iteration): mean over all members of the group "
        "pooled over "
        f"{run.shape[0]} repeat(s); shaded: bootstrapped 95% CI."
        + (f" Dashed vertical line: iteration {switch}, where assist is switched off." if switch is not None else "")
    )
    return PlotFile(path, fig_label, f"{column}_by_alpha", caption, run.name)


def _diagnostic_panels(algo: str) -> tuple[tuple[str, str], ...]:
    """The three diagnostics the run's algorithm names (:attr:`assistrl.algorithms.Algorithm.diagnostics`;
    a run folder without ``algo``, from before it was recorded, is PPO's); none for an algorithm not
    registered in this process."""
    from ..algorithms import algorithm, algorithm_names

    name = algo or algorithm_names()[0]
    return algorithm(name).diagnostics[:3] if name in algorithm_names() else ()


def _plot_diagnostics(fig_label: str, run: RunData, out_dir: Path, n_resamples: int,
                      random_state: int) -> PlotFile | None:
    """Three training diagnostics (top-half mean, band) and every member's alpha with exploits marked."""
    metrics = load_metrics(run)
    panels = _diagnostic_panels(run.algo)
    if not any(name in metrics and np.isfinite(metrics[name]).any() for name, _ in panels):
        return None
    fig = Figure(figsize=(11.0, 7.0), dpi=100, layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    fig.suptitle(f"{_fig_title(fig_label)}: training diagnostics\n{_describe_runs([run])}, {run.name}", fontsize=10)
    rank = run.grid("eval_return")
    color = _variant_color(run.name, 0)
    for ax, (name, title) in zip(axes, panels):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("Iteration")
        ax.grid(True, alpha=0.3)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if name in metrics and np.isfinite(metrics[name]).any():
            b = top_half_band(metrics[name], rank, "mean", iterations=run.iterations, n_resamples=n_resamples,
                              random_state=random_state)
            _draw_band(ax, b, "top half (by evaluation return)", color)
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, f"no {name} in metrics.csv", ha="center", va="center", transform=ax.transAxes)
    ax = axes[3]
    ax.set_title("alpha of every member (repeat 0); dots: exploits (the clone's new alpha)", fontsize=9)
    ax.set_xlabel("Iteration")
    ax.grid(True, alpha=0.3)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    alpha, cloned = run.grid("alpha")[0], run.grid("cloned_from")[0]
    cmap = colormaps["tab20"]
    for m in range(alpha.shape[1]):
        ax.plot(run.iterations, alpha[:, m], lw=0.8, color=cmap(m % 20))
        # cloned_from at iteration i: the member took a parent's weights after i and trains with its
        # new alpha in iteration i + 1
        hit = np.flatnonzero(np.isfinite(cloned[:-1, m]))
        ax.scatter(run.iterations[hit + 1], alpha[hit + 1, m], s=10, color=cmap(m % 20), zorder=3)
    if (np.isfinite(alpha) & (alpha > 0)).any():
        ax.set_yscale("log", nonpositive="mask")
    path = _save(fig, out_dir / f"{fig_label}_{_slug(run.name)}_diagnostics.png")
    names = ", ".join(t for _, t in panels)
    caption = (f"{_fig_title(fig_label)}: training diagnostics of variant {run.name} ({_describe_runs([run])}): "
               f"{names}, each the mean over the top half of the population (ranked by evaluation return) with a "
               "bootstrapped 95% CI, from metrics.csv; bottom right: every member's alpha in repeat 0, dots where a "
               "PBT exploit gave it a new alpha.")
    return PlotFile(path, fig_label, "diagnostics", caption, run.name)


#: what each stage of an assist with stages means, keyed by the assist's stage names (the caption of
#: ``<fig>_assist_stage.png``)
_STAGE_MEANING: dict[tuple[str, ...], str] = {
    ("lift", "over", "down", "push"): "0 lift, 1 over the pre-push point, 2 down behind the block, 3 pushing",
    ("over", "down", "close", "carry"): ("0 over the block, 1 down to it with the fingers open, 2 closing the "
                                         "fingers on it, 3 carrying it to the goal"),
}


def _stage_names(runs: Sequence[RunData]) -> tuple[str, ...]:
    """The stage names the runs' assist reports (:func:`assistrl.assist.stages_of`), when all runs that have
    some share them; empty otherwise."""
    from ..assist.core import stages_of

    found = {stages_of(r.env, r.config.get("env_kwargs") or {}) for r in runs} - {()}
    return found.pop() if len(found) == 1 else ()


def _plot_stage(fig_label: str, variants: list[RunData], out_dir: Path, n_resamples: int,
                random_state: int) -> PlotFile | None:
    """The assist's stage at the end of the training episodes (FetchPush: 0 lift ... 3 push;
    FetchPickAndPlace: 0 over ... 3 carry), per variant: the mean over the top half of the population
    (ranked by evaluation return), with its band."""
    logged = [(r, load_metrics(r).get("assist_stage")) for r in variants]
    stages = [(r, m) for r, m in logged if m is not None and np.isfinite(m).any()]
    if not stages:
        return None
    names = _stage_names(variants)
    fig = Figure(figsize=(7.5, 4.5), dpi=100, layout="constrained")
    ax = fig.subplots()
    ax.set_title(f"{_fig_title(fig_label)}: assist stage at the end of the training episodes\n"
                 f"{_describe_runs([r for r, _ in stages])}", fontsize=9)
    for k, (run, m) in enumerate(stages):
        b = top_half_band(m, run.grid("eval_return"), "mean", iterations=run.iterations, n_resamples=n_resamples,
                          random_state=random_state)
        _draw_band(ax, b, run.name, _variant_color(run.name, k))
    ax.set_xlabel("Iteration")
    top = max(len(names), 4) - 1
    ax.set_ylabel(f"stage ({', '.join(f'{i} {n}' for i, n in enumerate(names))})" if names else "stage")
    ax.set_ylim(-0.1, top + 0.1)
    ax.grid(True, alpha=0.3)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    path = _save(fig, out_dir / f"{fig_label}_assist_stage.png")
    meaning = _STAGE_MEANING.get(names) or ", ".join(f"{i} {n}" for i, n in enumerate(names))
    what = f"the stage of the waypoint assist ({meaning})" if meaning else "the stage of the assist"
    caption = (f"{_fig_title(fig_label)}: {what} at the end of the training episodes, from metrics.csv "
               "(assist_stage); mean over the top half of the population (ranked by evaluation return) with a "
               "bootstrapped 95% CI. In the no-assist arm it shows how far the agent's own gripper went along "
               "the assist's path; a run of a reading without stages (FetchPush's force) has no curve.")
    return PlotFile(path, fig_label, "assist_stage", caption, None)


def _plot_learner_success(fig_label: str, variants: list[RunData], out_dir: Path, n_resamples: int,
                          random_state: int) -> PlotFile | None:
    """Under a jump-start guide, the learner's own success in training (results.csv's ``learner_success``)
    beside train_success, which credits the guide's steps too: per variant whose results.csv has the
    column, the top-half mean of each (ranked by evaluation return), the learner's with its band."""
    runs = [r for r in variants if "learner_success" in r.columns and np.isfinite(r.grid("learner_success")).any()]
    if not runs:
        return None
    fig, ax = _new_axes(f"{_fig_title(fig_label)}\n{_describe_runs(runs)}: training success, the learner's own "
                        "and with the guide's", "Training success rate")
    for k, run in enumerate(runs):
        color, ev = _variant_color(run.name, k), run.grid("eval_return")
        b = top_half_band(run.grid("learner_success"), ev, "mean", iterations=run.iterations,
                          n_resamples=n_resamples, random_state=random_state)
        _draw_band(ax, b, f"{run.name}: learner_success", color)
        if "train_success" in run.columns:
            train = top_half_mean(run.grid("train_success"), ev)
            ok = np.isfinite(train)
            ax.plot(run.iterations[ok], train[ok], color=color, lw=1.2, ls="--", label=f"{run.name}: train_success")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=8)
    path = _save(fig, out_dir / f"{fig_label}_learner_success.png")
    caption = (f"{_fig_title(fig_label)}: training success under the jump-start guide ({_describe_runs(runs)}). "
               "Thick line: learner_success, the success of the training episodes in which the learner took a step "
               "(its own credit; an iteration the guide left it no episode has none), mean of the top half of the "
               "population (ranked by evaluation return at each iteration), shaded: bootstrapped 95% CI pooled over "
               "repeats; dashed: train_success over every training episode, the ones the guide had already solved "
               "included, over the same top half.")
    return PlotFile(path, fig_label, "learner_success", caption, None)


def plot_figures(
    runs: Iterable[RunData],
    out_dir: PathArg,
    *,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> list[PlotFile]:
    """Write every plot for already-loaded runs and describe each (see the module docstring)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[PlotFile] = []
    for fig_label, variants in group_by_figure(list(runs)).items():
        plain = [r for r in variants.values() if not is_grouped(r.schedule)]
        grouped = [r for r in variants.values() if is_grouped(r.schedule)]
        if plain:
            columns = ["eval_return", "train_return"]
            if any(r.is_goal_env for r in plain):
                columns.append("eval_success")
            for col in columns:
                pf = _plot_variants(fig_label, plain, col, out, n_resamples, random_state)
                if pf is not None:
                    files.append(pf)
            alpha_plot = _plot_adaptive_alpha if is_adaptive_figure(fig_label, plain) else _plot_alpha
            pf = alpha_plot(fig_label, plain, out, n_resamples, random_state)
            if pf is not None:
                files.append(pf)
            pf = _plot_stage(fig_label, plain, out, n_resamples, random_state)
            if pf is not None:
                files.append(pf)
            pf = _plot_learner_success(fig_label, plain, out, n_resamples, random_state)
            if pf is not None:
                files.append(pf)
        for run in grouped:
            for col in ("eval_return", "train_return"):
                pf = _plot_by_alpha(fig_label, run, col, out, n_resamples, random_state)
                if pf is not None:
                    files.append(pf)
        for run in variants.values():
            pf = _plot_diagnostics(fig_label, run, out, n_resamples, random_state)
            if pf is not None:
                files.append(pf)
    return files


def plot_runs(
    run_dirs: PathArg | Iterable[PathArg],
    out_dir: PathArg,
    *,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> list[Path]:
    """Write the PNGs for run folders and/or figure folders into ``out_dir``; return their paths.

    Args:
        run_dirs: run folders, figure folders, or a mix (see :func:`assistrl.analysis.io.expand_run_dirs`).
        out_dir: created if needed.
        n_resamples: bootstrap resamples per band (lower it for speed in tests).
        random_state: bootstrap seed.
    """
    return [p.path for p in plot_figures(load_runs(run_dirs), out_dir, n_resamples=n_resamples,
                                         random_state=random_state)]
