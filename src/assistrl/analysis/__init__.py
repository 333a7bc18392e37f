"""Analysis of run folders: load, summarise, plot and report (paper Figures 1-6 and their claims).

This package reads only the files a run writes (``config.json``, ``results.csv``, ``figure.json``);
it never imports the trainer.

>>> from assistrl.analysis import plot_runs, write_report          # doctest: +SKIP
>>> plot_runs(["runs/fig1", "runs/fig3"], "report/")                # doctest: +SKIP
>>> write_report(["runs/fig1", "runs/fig3"], "report/REPORT.md")    # doctest: +SKIP
"""

from __future__ import annotations

from .claims import HELD, NOT_HELD, NOT_RUN, ClaimResult
from .evidence import evaluate_claims
from .io import RunData, expand_run_dirs, group_by_figure, is_figure_dir, is_run_dir, load_run, load_runs
from .plots import PlotFile, plot_figures, plot_runs
from .report import write_report
from .stats import (
    STATISTIC_DEFINITIONS,
    Band,
    FinalStat,
    VariantSummary,
    beats,
    bootstrap_ci,
    first_reach,
    summarize_variant,
    top_half_band,
    top_half_mask,
    top_half_mean,
    top_half_median,
)

__all__ = [
    "HELD",
    "NOT_HELD",
    "NOT_RUN",
    "STATISTIC_DEFINITIONS",
    "Band",
    "ClaimResult",
    "FinalStat",
    "PlotFile",
    "RunData",
    "VariantSummary",
    "beats",
    "bootstrap_ci",
    "evaluate_claims",
    "expand_run_dirs",
    "first_reach",
    "group_by_figure",
    "is_figure_dir",
    "is_run_dir",
    "load_run",
    "load_runs",
    "plot_figures",
    "plot_runs",
    "summarize_variant",
    "top_half_band",
    "top_half_mask",
    "top_half_mean",
    "top_half_median",
    "write_report",
]
