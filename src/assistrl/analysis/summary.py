"""The report's table of final numbers: every variant of every figure, claim or no claim.

A claim row reports only the numbers its rule reads. A figure without a claim (``her-push``) or a
variant no claim reads (``fig4``'s constant alphas besides the one claim 4 names) would otherwise
leave the reader with plots alone, so the report also gives, for each variant, the top-half and the
population's final evaluation return (and success rate on goal environments) with their bootstrap
intervals, and the first iteration at which the top half reaches the speed threshold.

The statistics are :mod:`assistrl.analysis.stats`' (the same top half, final window and bootstrap the
claims use); this module only picks the threshold and writes the Markdown.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..pbt import Evidence, PBTConfig, parent_is_better, rank_members
from ..runfolder import parse_float, read_episodes_table, read_lineage_table, read_selection_table
from .evidence import Figures
from .fmt import fmt_ci, fmt_num
from .io import RunData
from .stats import (
    N_RESAMPLES,
    RANDOM_STATE,
    alpha_groups,
    final_window,
    first_reach,
    group_final,
    group_mean,
    population_final,
    threshold_for,
    top_half_final,
    top_half_mean,
)

__all__ = ["GOAL_THRESHOLD", "GROUPED_SCHEDULES", "SelectionSignal", "exploit_quantiles", "selection_signal",
           "summary_threshold", "variants_section"]

#: The success rate a goal environment's top half is timed to when no threshold is given for its env
#: (the FetchReach threshold, :data:`~assistrl.analysis.stats.DEFAULT_THRESHOLDS`).
GOAL_THRESHOLD = ("eval_success", 0.5)
#: Schedules whose members keep the alpha they were assigned (no exploit): each alpha is a group of
#: independent runs, reported in a row of its own.
GROUPED_SCHEDULES = ("constant", "step")


def summary_threshold(run: RunData,
                      thresholds: Mapping[str, tuple[str, float]] | None = None) -> tuple[str, float] | None:
    """``(column, threshold)`` the table times ``run`` to: the speed threshold of its env
    (:func:`~assistrl.analysis.stats.threshold_for`); for a goal env without one, :data:`GOAL_THRESHOLD`;
    else ``None`` (no threshold, the column reads ``n/a``)."""
    column, thr = threshold_for(run.env, thresholds)
    if thr is not None:
        return column, thr
    return GOAL_THRESHOLD if run.is_goal_env else None


def _cells(run: RunData, group: np.ndarray | None, thresholds: Mapping[str, tuple[str, float]] | None,
           boot: dict) -> list[str]:
    """A row's numbers: over the top half and the population (``group is None``), or over every
    member of ``group`` (a ``(repeats, members)`` mask; the top-half cells are ``n/a``)."""
    ev, its = run.grid("eval_return"), run.iterations

    def finals(values: np.ndarray, digits: int) -> list[str]:
        if group is None:
            return [fmt_ci(top_half_final(values, ev, iterations=its, **boot), digits),
                    fmt_ci(population_final(values, iterations=its, **boot), digits)]
        return ["n/a", fmt_ci(group_final(values, group, iterations=its, **boot), digits)]

    out = finals(ev, 1) + (finals(run.grid("eval_success"), 2) if run.is_goal_env else ["n/a", "n/a"])
    target = summary_threshold(run, thresholds)
    if target is None:
        return [*out, "n/a"]
    column, thr = target
    curve = top_half_mean(run.grid(column), ev) if group is None else group_mean(run.grid(column), group)
    reach = first_reach(curve, thr, its)
    return [*out, f"{'never' if reach is None else reach} ({column} >= {fmt_num(thr, 1)})"]


def _rows(fig: str, run: RunData, thresholds: Mapping[str, tuple[str, float]] | None, boot: dict) -> list[str]:
    """The variant's row; for ``constant`` and ``step`` also a row per assigned-alpha group."""
    def line(variant: str, group: np.ndarray | None) -> str:
        cells = [fig, variant, run.schedule, str(run.shape[0]), *_cells(run, group, thresholds, boot)]
        return "| " + " | ".join(cells) + " |"

    lines = [line(run.name, None)]
    if run.schedule in GROUPED_SCHEDULES:
        lines += [line(f"{run.name}, alpha {alpha:g}", members) for alpha, members in alpha_groups(run).items()]
    return lines


@dataclass(frozen=True)
class SelectionSignal:
    """How much PBT's exploit steps of a run were decided by the scores (pooled over its repeats).

    Attributes:
        steps: the exploit steps after which training went on (those the run's ``lineage.csv`` records,
            or under the evidence rule ``selection.csv``, but for one after the last iteration, which a run
            trained by an older trainer may hold).
        decided: the paper rule: the steps at which the scores alone picked the top and the bottom quantile:
            every member of the top quantile scored above every other member that had not failed, and every
            member of the bottom quantile by score below every member not replaced. At any other step some
            parent or some replaced member was chosen by member index among equal scores. The evidence rule:
            the steps with at least one copy decided by evidence.
        all_tied: the steps at which every member that had not failed had the same score (no signal at
            all; under the evidence rule the score the rule ranks by: success, then final distance on a goal
            environment, else the mean return).
        rule: ``"paper"`` or ``"evidence"`` (the run's ``pbt.selection``).
        by_evidence: the evidence rule: copies whose parent the test, replayed from ``episodes.csv``, finds
            better (every copy other than a failed member's, when the files are the run's own).
        explored: the evidence rule: bottom-quantile members that no parent beat, which kept their weights
            and explored their own alpha.
        failed: the evidence rule: failed members replaced.
        by_index: the decisions member index made: the paper rule, the steps not ``decided``; the evidence
            rule, the copies the replayed test does not support (0 for a run folder as its run wrote it).
    """

    steps: int
    decided: int
    all_tied: int
    rule: str = "paper"
    by_evidence: int = 0
    explored: int = 0
    failed: int = 0
    by_index: int = 0


def exploit_quantiles(scores: np.ndarray, failed: np.ndarray, q: int) -> tuple[list[int], list[int]]:
    """``(top, bottom)``: the possible parents and the replaced members of one exploit step, as
    :meth:`assistrl.pbt.PBT.step` picks them from the members' scores and failed flags."""
    order = rank_members([float(x) for x in scores])
    dead = {int(m) for m in np.flatnonzero(failed)}
    top = [m for m in order if m not in dead][:q]
    return top, sorted((set(order[-q:]) - set(top)) | dead)


def _decided(scores: np.ndarray, failed: np.ndarray, q: int) -> tuple[bool, bool]:
    """``(decided, all_tied)`` of one exploit step (see :class:`SelectionSignal`)."""
    keys = np.where(np.isfinite(scores), scores, -np.inf)
    top, bottom = exploit_quantiles(scores, failed, q)
    dead = {int(m) for m in np.flatnonzero(failed)}
    live = [m for m in range(len(keys)) if m not in dead]
    if not live:
        return False, False
    all_tied = bool(np.ptp(keys[live]) == 0)
    rest = [m for m in live if m not in top]
    above = not rest or min(keys[top]) > max(keys[rest])
    # the bottom quantile by score (failed members in it included: where one ties a member above it, the
    # index decides whether that member is replaced too); the failed members outside it are replaced anyway
    low = [m for m in rank_members([float(x) for x in scores])[-q:] if m not in top]
    high = [m for m in range(len(keys)) if m not in set(bottom)]
    below = not low or not high or max(keys[low]) < min(keys[high])
    return bool(above and below), all_tied


#: the schedules whose members PBT's exploit selects (``pbt-no-assist``: the same selection, alpha held at 0)
PBT_SCHEDULES = ("pbt", "pbt-no-assist")


def selection_signal(run: RunData) -> SelectionSignal | None:
    """The :class:`SelectionSignal` of a run of a :data:`PBT_SCHEDULES` schedule (``None`` for another).

    The steps are those its ``lineage.csv`` records before the last iteration; each is replayed from
    ``results.csv`` (the members' ``eval_return``, the score exploit ranks by, and ``failed``) with the
    rule of :mod:`assistrl.pbt` (ties go to the lower member index) and the quantile of the run's ``pbt``
    settings."""
    if run.schedule not in PBT_SCHEDULES:
        return None
    cfg = PBTConfig(**(run.config.get("pbt") or {}))
    if cfg.selection == "evidence":
        return _evidence_signal(run, cfg)
    lineage = read_lineage_table(run.path)
    scores = run.grid("eval_return")
    failed = run.grid("failed") if "failed" in run.columns else np.zeros(scores.shape)
    q = cfg.quantile_size(scores.shape[2])
    last = int(run.config.get("iterations") or (int(run.iterations[-1]) + 1)) - 1
    steps = decided = all_tied = 0
    for rep, it in sorted({(int(r), int(i)) for r, i in zip(lineage["repeat"], lineage["iteration"])}):
        if it >= last:
            continue  # no training followed it: it shaped nothing
        r, t = int(np.searchsorted(run.repeats, rep)), int(np.searchsorted(run.iterations, it))
        if r >= len(run.repeats) or t >= len(run.iterations) or run.iterations[t] != it or run.repeats[r] != rep:
            continue  # a step whose scores results.csv does not hold
        d, tied = _decided(scores[r, t], failed[r, t] == 1, q)
        steps, decided, all_tied = steps + 1, decided + d, all_tied + tied
    return SelectionSignal(steps, decided, all_tied, by_index=steps - decided)


def _episode_evidence(episodes, population: int) -> dict[tuple[int, int], Evidence]:
    """``{(repeat, iteration): Evidence}`` from the rows of ``episodes.csv`` (the table as read)."""
    out: dict[tuple[int, int], Evidence] = {}
    if episodes is None or not len(episodes):
        return out
    cols = {c: np.array([parse_float(x) for x in episodes[c]]) for c in ("return", "success", "distance")}
    keys = [np.array([int(x) for x in episodes[c]]) for c in ("repeat", "iteration", "member", "episode")]
    n_ep = int(keys[3].max()) + 1
    for rep, it in sorted(set(zip(keys[0].tolist(), keys[1].tolist()))):
        sel = (keys[0] == rep) & (keys[1] == it)
        grid = {c: np.full((population, n_ep), np.nan) for c in cols}
        for c, v in cols.items():
            grid[c][keys[2][sel], keys[3][sel]] = v[sel]
        goal = bool(np.isfinite(grid["distance"]).any())
        out[(rep, it)] = Evidence(grid["return"], grid["success"] if goal else None,
                                  grid["distance"] if goal else None)
    return out


def _evidence_signal(run: RunData, cfg: PBTConfig) -> SelectionSignal:
    """The :class:`SelectionSignal` of a run of the evidence rule: its ``selection.csv`` decisions, each copy
    replayed with :func:`~assistrl.pbt.parent_is_better` on the ``episodes.csv`` rows of its step."""
    table = read_selection_table(run.path)
    if table is None or not len(table):
        return SelectionSignal(0, 0, 0, rule="evidence")
    evidence = _episode_evidence(read_episodes_table(run.path), int(run.shape[2]))
    last = int(run.config.get("iterations") or (int(run.iterations[-1]) + 1)) - 1
    counts = {"evidence": 0, "explore": 0, "failed": 0, "index": 0}
    steps: set[tuple[int, int]] = set()
    decided: set[tuple[int, int]] = set()
    for row in table.to_dict("records"):
        key = (int(row["repeat"]), int(row["iteration"]))
        if key[1] >= last:
            continue
        steps.add(key)
        kind = row["decided"].strip()
        if kind == "evidence":
            ev = evidence.get(key)
            ok = ev is not None and parent_is_better(ev, int(row["parent"]), int(row["member"]), cfg.level,
                                                     cfg.test)[0]
            counts["evidence" if ok else "index"] += 1
            if ok:
                decided.add(key)
        else:
            counts[kind] += 1
    tied = 0
    for key in steps:
        ev = evidence.get(key)
        if ev is None:
            continue
        live = [k for k in ev.keys() if k[0] != -np.inf]
        tied += bool(live) and all(k == live[0] for k in live)
    return SelectionSignal(len(steps), len(decided), tied, rule="evidence", by_evidence=counts["evidence"],
                           explored=counts["explore"], failed=counts["failed"], by_index=counts["index"])


def _signal_lines(runs: list[tuple[str, RunData]]) -> list[str]:
    """The sentence on PBT's selection signal and a line per PBT variant (none without one)."""
    rows = []
    for fig, run in runs:
        sig = selection_signal(run)
        if sig is not None and sig.steps:
            rows.append((fig, run, sig))
    if not rows:
        return []
    lines = []
    if any(sig.rule == "paper" for _, _, sig in rows):
        lines += ["PBT's selection signal: exploit ranks the members by evaluation return and gives ties "
                  "to the lower member index (docs/training.md, \"When PBT has nothing to rank\"). Decided: the "
                  "exploit steps at which the scores alone picked both the parents (top quantile) and the replaced "
                  "members (bottom quantile); all tied: those at which every member (of those that had not failed) "
                  "scored the same. The steps are those after which training went on (none after the last "
                  "iteration).", ""]
        lines += [_signal_line(fig, run, sig) for fig, run, sig in rows if sig.rule == "paper"]
        lines.append("")
    if any(sig.rule == "evidence" for _, _, sig in rows):
        lines += ["PBT's selection signal under the evidence rule (docs/training.md, \"Selection on evidence\"): each "
                  "decision of selection.csv, the copies replayed from episodes.csv with the run's test. "
                  "By evidence: copies whose parent the test finds better; explored: bottom-quantile members that "
                  "no parent beat, which kept their weights and explored their alpha; failed: failed members "
                  "replaced; by index: copies the test does not support. All tied: steps at which every member "
                  "that had not failed had the same score (success, then final distance on a goal environment; "
                  "else the mean return).", ""]
        lines += [_signal_line(fig, run, sig) for fig, run, sig in rows if sig.rule == "evidence"]
        lines.append("")
    return lines


def _signal_line(fig: str, run: RunData, sig: SelectionSignal) -> str:
    """One variant's line of the selection signal."""
    reps = f", {run.shape[0]} repeats pooled" if run.shape[0] > 1 else ""
    if sig.rule == "paper":
        return (f"- {fig} {run.name}: decided {sig.decided} of {sig.steps} exploit steps, all tied in "
                f"{sig.all_tied}{reps}")
    return (f"- {fig} {run.name}: {sig.steps} exploit steps, {sig.decided} with a copy on evidence; decisions: "
            f"{sig.by_evidence} by evidence, {sig.explored} explored without a copy, {sig.failed} failed replaced, "
            f"{sig.by_index} by index; all tied in {sig.all_tied}{reps}")


def variants_section(figs: Figures, *, thresholds: Mapping[str, tuple[str, float]] | None = None,
                     n_resamples: int = N_RESAMPLES, random_state: int = RANDOM_STATE) -> list[str]:
    """The section "Final numbers per variant": one row per variant of every figure (empty: no runs)."""
    runs = [(fig, run) for fig, variants in figs.items() for run in variants.values()]
    if not runs:
        return []
    lengths = sorted({len(run.iterations) for _, run in runs})
    window_text = ", ".join(f"the last {len(range(n)[final_window(n)])} of {n}" for n in lengths)
    lines = [
        "## Final numbers per variant", "",
        "Every variant, whether or not a claim reads it. Evaluation at alpha 0. Top half: the better half of "
        "the population by evaluation return at each iteration (ties: the lower member index). Final: the "
        f"mean over the final window ({window_text} iterations) pooled over repeats, with its 95% bootstrap "
        "interval; population: every member, no selection. First at: the first iteration at which the "
        "top-half mean reaches the threshold shown (`n/a`: none is defined for the env). A `constant` or `step` "
        "variant also has a row per assigned alpha: every member of that group, no selection, as claims 4 and 5 "
        "read them; its first at is the group mean's.", "",
        "| figure | variant | schedule | repeats | top-half final return | population final return "
        "| top-half final success | population final success | first at |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for fig, run in runs:
        lines += _rows(fig, run, thresholds, {"n_resamples": n_resamples, "random_state": random_state})
    lines.append("")
    return lines + _signal_lines(runs)
