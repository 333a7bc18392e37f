"""Analysis of run folders: load, summarise, plot and report (paper Figures 1-6 and their claims).

This package reads only the files a run writes (``config.json``, ``results.csv``, ``figure.json``);
it never imports the trainer.

=======================================  ======================================================================
``io``                                   run folders and figure folders, read through :mod:`assistrl.run`
``stats``, ``groups``                    the statistics (top half, bootstrap, final window; assigned-alpha
                                         groups and whole populations)
``selection``                            PBT's selection signal, replayed from a run's tables
``claims``, ``evidence``                 the paper's claims, their rules and the numbers they are decided on
``attribution_claims``, ``beyond``,      the claims beyond the paper, each family in its module
``guide_claims``, ``selection_claims``
``plots``                                the figures
``report``, ``readings``, ``summary``,   ``REPORT.md`` and its sections; ``fmt`` how a number is written
``adaptive_report``, ``fmt``
=======================================  ======================================================================

The analysis reads what the spec (:mod:`assistrl.spec`), the schedules' facts
(:mod:`assistrl.schedules.facts`) and the run folder (:mod:`assistrl.run`) say a run is, and imports the
algorithm registry, the assists and the plugins only inside the functions that need them (a run's
metric names, its environment's facts, the plugins its ``config.json`` names); it imports no torch
(``tests/test_imports.py``). Only the front ends (``api``, ``cli``, ``reproduce``) import it. Inside,
``io`` is the base, ``stats`` imports ``io``, ``groups`` imports ``stats``, the claims import the
statistics and ``report`` imports them all.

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
