"""PBT's selection signal, replayed from a run folder: how many exploit decisions the scores made.

Under the paper rule (``pbt.selection = "paper"``) exploit ranks members by evaluation return and gives
ties to the lower member index; :func:`selection_signal` replays that rule from ``results.csv`` at the
steps ``lineage.csv`` records and counts the steps the scores alone decided. Under the evidence rule it
reads every decision from ``selection.csv`` and replays each copy's test on the ``episodes.csv`` rows of
its step (:func:`assistrl.schedules.evidence.parent_is_better`), so a copy member index made would show. The report
prints the counts (:mod:`assistrl.analysis.summary`) and claim E2 reads them
(:mod:`assistrl.analysis.selection_claims`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..run.folder import EPISODES_FILE, SELECTION_FILE
from ..run.tables import parse_float, read_episodes_table, read_lineage_table, read_selection_table
from ..schedules.evidence import Evidence, EvidenceWindow, better_on, parent_is_better, rank_members
from ..schedules.facts import BUILTIN_FACTS, schedule_facts
from ..schedules.pbt_config import PBTConfig
from ..spec.schedule import recorded_pbt
from .io import RunData

__all__ = ["PBT_SCHEDULES", "SelectionSignal", "exploit_quantiles", "selection_signal"]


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
            all; under the evidence rule the score the rule ranks by, on the episodes it ranks on: success,
            then final distance on a goal environment, else the mean return).
        rule: ``"paper"`` or ``"evidence"`` (the run's ``pbt.selection``).
        by_evidence: the evidence rule: copies whose parent the test, replayed from ``episodes.csv``, finds
            better (every copy other than a failed member's, when the files are the run's own).
        explored: the evidence rule: bottom-quantile members that no parent beat, which kept their weights
            and explored their own alpha.
        failed: the evidence rule: failed members replaced.
        by_index: the decisions member index made: the paper rule, the steps not ``decided``; the evidence
            rule, the copies the replayed test does not support (0 for a run folder as its run wrote it).
        unreplayed: the evidence rule: copies the test cannot be replayed for, since ``episodes.csv`` lacks
            the episodes of their step (the table was removed or cut): neither by evidence nor by index.
    """

    steps: int
    decided: int
    all_tied: int
    rule: str = "paper"
    by_evidence: int = 0
    explored: int = 0
    failed: int = 0
    by_index: int = 0
    unreplayed: int = 0

    @property
    def moves(self) -> int:
        """The evidence rule: the decisions replayed (copies by evidence or by index, explores, failed members
        replaced), the moves of the schedule the claims count; the unreplayed copies are not among them."""
        return self.by_evidence + self.explored + self.failed + self.by_index


def exploit_quantiles(scores: np.ndarray, failed: np.ndarray, q: int) -> tuple[list[int], list[int]]:
    """``(top, bottom)``: the possible parents and the replaced members of one exploit step, as
    :meth:`assistrl.schedules.pbt.PBT.step` picks them from the members' scores and failed flags."""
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


#: the built-in schedules whose members PBT's exploit selects (``pbt-no-assist``: the same selection, alpha
#: held at 0); any schedule whose facts say ``pbt`` (``assistrl.schedules.facts``) is replayed the same way
PBT_SCHEDULES = tuple(n for n, f in BUILTIN_FACTS.items() if f.pbt)


def selection_signal(run: RunData) -> SelectionSignal | None:
    """The :class:`SelectionSignal` of a run of a :data:`PBT_SCHEDULES` schedule (``None`` for another).

    The steps are those its ``lineage.csv`` records before the last iteration; each is replayed from
    ``results.csv`` (the members' ``eval_return``, the score exploit ranks by, and ``failed``) with the
    rule of :mod:`assistrl.schedules.pbt` (ties go to the lower member index) and the quantile of the run's ``pbt``
    settings."""
    if not schedule_facts(run.schedule).pbt:
        return None
    cfg = recorded_pbt(run.config)  # the options it trained under, not today's defaults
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


def _episode_evidence(episodes, population: int, path: str = EPISODES_FILE) -> dict[tuple[int, int], Evidence]:
    """``{(repeat, iteration): Evidence}`` from the rows of ``episodes.csv`` (the table as read); a member
    outside the population or a value that is not finite where the member did not fail is refused in one
    line naming the file and the line."""
    out: dict[tuple[int, int], Evidence] = {}
    if episodes is None or not len(episodes):
        return out
    cols = {c: np.array([parse_float(x) for x in episodes[c]]) for c in ("return", "success", "distance")}
    keys = [np.array([int(x) for x in episodes[c]]) for c in ("repeat", "iteration", "member", "episode")]
    bad = np.flatnonzero((keys[2] < 0) | (keys[2] >= population) | (keys[3] < 0))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{path}, line {i + 2}: member {keys[2][i]}, episode {keys[3][i]} is not allowed: the run has "
                         f"members 0 to {population - 1}")
    n_ep = int(keys[3].max()) + 1
    for rep, it in sorted(set(zip(keys[0].tolist(), keys[1].tolist()))):
        sel = (keys[0] == rep) & (keys[1] == it)
        grid = {c: np.full((population, n_ep), np.nan) for c in cols}
        for c, v in cols.items():
            grid[c][keys[2][sel], keys[3][sel]] = v[sel]
        out[(rep, it)] = Evidence.of(grid["return"], grid["success"], grid["distance"])
    return out


def _cell_int(row: dict, name: str, line: int, population: int) -> int:
    """Column ``name`` of a ``selection.csv`` row as a member index; one line naming the file, the line and
    the value where it is empty or not a member."""
    text = str(row.get(name) or "").strip()
    if not text.lstrip("-").isdigit() or not 0 <= int(text) < population:
        raise ValueError(f"{SELECTION_FILE}, line {line}: {name} = {text!r} is not allowed for decided = "
                         f"{str(row['decided']).strip()}: must be a member, 0 to {population - 1}")
    return int(text)


def _replayed(window: EvidenceWindow | None, ev: Evidence, it: int, parent: int, member: int,
              cfg: PBTConfig) -> bool:
    """Whether the evidence rule's test, replayed, finds ``parent`` better than ``member`` at ``it``."""
    if window is None:
        return parent_is_better(ev.halves()[1], parent, member, cfg.level, cfg.test)[0]
    a, b = window.pooled(parent, member, it, cfg.test)
    return better_on(a, b, cfg.level, cfg.test)[0]


def _tied(steps: set[tuple[int, int]], evidence: dict[tuple[int, int], Evidence]) -> int:
    """How many of ``steps`` had every member that had not failed tied on the half the rule ranks on."""
    tied = 0
    for key in steps:
        ev = evidence.get(key)
        if ev is None:
            continue
        live = [k for k in ev.halves()[0].keys() if k[0] != -np.inf]
        tied += bool(live) and all(k == live[0] for k in live)
    return tied


def _evidence_signal(run: RunData, cfg: PBTConfig) -> SelectionSignal:
    """The :class:`SelectionSignal` of a run of the evidence rule: its ``selection.csv`` decisions, each copy
    replayed with :func:`~assistrl.schedules.evidence.parent_is_better` on the test half
    (:meth:`~assistrl.schedules.evidence.Evidence.halves`) of the ``episodes.csv`` rows of its step, or, under
    ``pbt.evidence_window`` above 1, on the episodes the window pooled
    (:class:`~assistrl.schedules.evidence.EvidenceWindow`, rebuilt from ``episodes.csv`` and the copies
    ``selection.csv`` records). A copy whose episodes ``episodes.csv`` lacks is counted as not replayed,
    never as decided by index."""
    table = read_selection_table(run.path)
    if table is None or not len(table):
        return SelectionSignal(0, 0, 0, rule="evidence")
    population = int(run.shape[2])
    evidence = _episode_evidence(read_episodes_table(run.path), population)
    last = int(run.config.get("iterations") or (int(run.iterations[-1]) + 1)) - 1
    counts = {"evidence": 0, "explore": 0, "failed": 0, "index": 0, "missing": 0}
    steps: set[tuple[int, int]] = set()
    decided: set[tuple[int, int]] = set()
    by_step: dict[tuple[int, int], list[tuple[int, dict]]] = {}
    for i, row in enumerate(table.to_dict("records")):
        by_step.setdefault((int(row["repeat"]), int(row["iteration"])), []).append((i + 2, row))
    windows: dict[int, EvidenceWindow] = {}
    for key in sorted(set(by_step) | set(evidence)):
        rep, it = key
        window = windows.setdefault(rep, EvidenceWindow(cfg.evidence_window)) if cfg.evidence_window > 1 else None
        ev = evidence.get(key)
        if window is not None and ev is not None:
            window.add(it, ev)
        copies = []
        for line, row in by_step.get(key, []):
            member = _cell_int(row, "member", line, population)
            kind = row["decided"].strip()
            if kind in ("evidence", "failed"):
                copies.append(member)
            if it >= last:
                continue
            steps.add(key)
            if kind != "evidence":
                counts[kind] += 1
                continue
            parent = _cell_int(row, "parent", line, population)
            if ev is None:  # (the window holds every iteration whose episodes episodes.csv has)
                counts["missing"] += 1
                continue
            try:
                ok = _replayed(window, ev, it, parent, member, cfg)
            except ValueError as exc:  # a value the test cannot take (not finite): name where it is
                raise ValueError(f"{EPISODES_FILE}, repeat {rep}, iteration {it}: the test of {SELECTION_FILE} "
                                 f"line {line} (member {member}, parent {parent}) cannot be replayed: {exc}") from None
            counts["evidence" if ok else "index"] += 1
            if ok:
                decided.add(key)
        if window is not None:
            for member in copies:
                window.copied(member, it)
    return SelectionSignal(len(steps), len(decided), _tied(steps, evidence), rule="evidence",
                           by_evidence=counts["evidence"], explored=counts["explore"], failed=counts["failed"],
                           by_index=counts["index"],
                           unreplayed=counts["missing"])
