"""The readings section of ``REPORT.md``: claims 1, 2, 4 and 5 side by side for each reading of the assist.

When the inputs hold an ablation of fig1, fig3 or fig4 (another reading of the assist, docs/assist.md), a
section :data:`READINGS_SECTION` puts the claim's sub-parts side by side, one column per reading
(:func:`readings_section`), including the paper figure restricted to the ablations' repeats when it has
more of them; every cell uses the claims table's rule. :data:`READING_RULE` then says which reading
reproduces Figures 3-4 (:func:`reading_rule`, :func:`rule_conclusion`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .claims import (
    CLAIM_4_PARTS,
    CLAIM_5_PARTS,
    CLAIMS,
    HELD,
    NOT_HELD,
    NOT_RUN,
    READINGS_SECTION,
    RETURN_MARGIN,
    ClaimResult,
)
from .evidence import (
    Figures,
    ablations_of,
    check_claim_4,
    check_claim_5,
    check_claims_1_2,
    find_by_schedule,
    find_variant,
)
from .fmt import md_cell
from .io import RunData, base_figure
from .stats import N_RESAMPLES, RANDOM_STATE, summarize_variant

__all__ = ["READINGS", "READINGS_SECTION", "READING_RULE", "ReadingTally", "reading_rule", "readings_section",
           "rule_conclusion", "rule_lines"]

#: The reading of Eq. 4-5 each figure label's suffix stands for (docs/assist.md); no suffix: the default.
READINGS = {
    "": "transient (default)",
    "plain": "transient without clamp compensation (plain)",
    "impulse": "impulse",
}


def _reading(figure: str) -> str:
    suffix = figure.partition("-")[2]
    return READINGS.get(suffix, suffix)


def _repeats_text(n: int) -> str:
    return f"{n} repeat{'s' if n != 1 else ''}"


def _claim_runs(figs: Figures, fig: str) -> list[RunData | None]:
    """The runs the claims of a paper figure or its ablation ``fig`` are decided on (fig1: its ``pbt``
    and ``no-assist``; fig4: its constant-schedule run; fig3: its step-schedule run)."""
    base = base_figure(fig)
    if base == "fig1":
        return [find_variant(figs, "pbt", fig), find_variant(figs, "no-assist", fig)]
    if base in ("fig3", "fig4"):
        return [find_by_schedule(figs, fig, "constant" if base == "fig4" else "step")]
    return []


def _figure_claims(figs: Figures, fig: str, repeats: Sequence[int] | None = None, *,
                   margin: float, thresholds: Mapping[str, tuple[str, float]] | None, n_resamples: int,
                   random_state: int) -> list[ClaimResult]:
    """The claims ``fig`` decides (fig1: 1 and 2, fig4: 4, fig3: 5) on :func:`_claim_runs`, restricted
    to ``repeats`` if given."""
    runs = [r if r is None or repeats is None else r.select_repeats(repeats) for r in _claim_runs(figs, fig)]
    boot = {"n_resamples": n_resamples, "random_state": random_state}
    if base_figure(fig) == "fig1":
        return check_claims_1_2(runs[0], runs[1], fig, thresholds=thresholds, **boot)
    check = check_claim_4 if base_figure(fig) == "fig4" else check_claim_5
    return [check(runs[0], fig, margin=margin, **boot)]


def readings_section(
    figs: Figures,
    *,
    margin: float = RETURN_MARGIN,
    thresholds: Mapping[str, tuple[str, float]] | None = None,
    n_resamples: int = N_RESAMPLES,
    random_state: int = RANDOM_STATE,
) -> list[str]:
    """The :data:`READINGS_SECTION` lines (``[]`` when no ablation of fig1, fig3 or fig4 is among ``figs``).

    One table per paper figure that has ablations (fig1: claims 1 and 2, fig4: claim 4, fig3: claim 5),
    one row per sub-part of a claim that has them and a row for each whole claim, one column per
    reading: the paper figure (the default reading), then each ablation. When the paper figure has
    more repeats than its ablations and the same seed, a column of the paper figure restricted to the
    ablations' repeats follows it, so that the readings are also compared on the same seeds (a paired
    comparison). Every cell is the verdict of the same rule as the claims table; no verdict changes.
    """
    boot: dict[str, Any] = {"margin": margin, "thresholds": thresholds, "n_resamples": n_resamples,
                            "random_state": random_state}
    lines: list[str] = []
    for base in ("fig1", "fig4", "fig3"):
        cols = _reading_columns(figs, base, boot)
        if not cols:
            continue
        columns = [(c.header, c.claims) for c in cols]
        numbers = sorted({c.number for _, claims in columns for c in claims})
        if not lines:
            lines += [f"## {READINGS_SECTION}", "",
                      "Each column is one reading of the assist (docs/assist.md); each cell is the verdict of the "
                      "claims table's rule on that reading's runs, with the numbers it follows from (final values: "
                      "means over the final window with their 95% intervals, as above).", ""]
        title = f"Claim{'s' if len(numbers) > 1 else ''} {' and '.join(map(str, numbers))}"
        lines += [f"### {title} ({base} and its ablations)", "",
                  "| part | " + " | ".join(md_cell(h) for h, _ in columns) + " |",
                  "| --- |" + " --- |" * len(columns)]
        for number in numbers:
            parts_of: dict[int | str, dict[str, str]] = {4: CLAIM_4_PARTS, 5: CLAIM_5_PARTS}
            statements = parts_of.get(number, {})
            results = [next((c for c in claims if c.number == number), None) for _, claims in columns]
            for name, statement in statements.items():
                cells = []
                for res in results:
                    part = None if res is None else next((p for p in res.parts if p.name == name), None)
                    cells.append(f"**{NOT_RUN}**" if part is None else f"**{part.verdict}**: {md_cell(part.numbers)}")
                lines.append(f"| {number} {name} {statement} | " + " | ".join(cells) + " |")
            cells = []
            for res in results:
                if res is None:
                    cells.append(f"**{NOT_RUN}**")
                elif statements:
                    held = sum(p.verdict == HELD for p in res.parts)
                    cells.append(f"**{res.verdict}** ({held} of {len(statements)} parts held)")
                else:
                    cells.append(f"**{res.verdict}**: {md_cell(res.measured)}")
            lines.append(f"| claim {number}: {md_cell(CLAIMS[number][1])} | " + " | ".join(cells) + " |")
        lines.append("")
    if lines:
        lines += rule_lines(reading_rule(figs, **boot))
    return lines


@dataclass(frozen=True)
class _Column:
    """One column of a readings table: a reading's claims on ``figure`` (``repeats``: restricted to them)."""

    reading: str  # the figure's suffix: "" for the default reading, "plain", "impulse", ...
    figure: str
    header: str
    claims: list[ClaimResult]
    paired: bool = False  # the default reading restricted to the ablations' repeats


def _reading_columns(figs: Figures, base: str, boot: dict) -> list[_Column]:
    """The columns of ``base``'s readings table (``[]`` without an ablation of ``base`` among ``figs``)."""
    ablations = [f for f in ablations_of(figs, base) if any(r is not None for r in _claim_runs(figs, f))]
    if not ablations:
        return []
    columns: list[_Column] = []
    base_runs = [r for r in _claim_runs(figs, base) if r is not None]
    abl_runs = [r for f in ablations for r in _claim_runs(figs, f) if r is not None]
    if base_runs:
        n_base = max(len(r.repeats) for r in base_runs)
        columns.append(_Column("", base, f"{_reading(base)}: {base}, {_repeats_text(n_base)}",
                               _figure_claims(figs, base, **boot)))
        shared = sorted(set.intersection(*(set(r.repeats.astype(int).tolist()) for r in [*abl_runs, *base_runs])))
        seeds = {r.config.get("seed") for r in [*abl_runs, *base_runs]}
        if len(seeds) == 1 and shared and len(shared) < n_base:
            which = ", ".join(str(r) for r in shared)
            columns.append(_Column("", base, f"{_reading(base)}: {base}, repeat{'s' if len(shared) > 1 else ''} "
                                   f"{which} only (the ablations' seeds)", _figure_claims(figs, base, shared, **boot),
                                   paired=True))
    else:
        columns.append(_Column("", base, f"{_reading(base)}: {base} (not run)", []))
    for f in ablations:
        n = max(len(r.repeats) for r in _claim_runs(figs, f) if r is not None)
        columns.append(_Column(f.partition("-")[2], f, f"{_reading(f)}: {f}, {_repeats_text(n)}",
                               _figure_claims(figs, f, **boot)))
    return columns


# ------------------------------------------------ which reading reproduces Figures 3-4 (the fixed rule)
#: The rule, written down before any ablation ran (commit 39ead78, 2026-12-16; docs/results/README.md), as the
#: report applies it.
READING_RULE = (
    "(1) count, per reading, the sub-parts held among claim 4 (a), (b), (c) and claim 5 (i), (ii), the "
    "default reading on the ablations' seeds; (2) a reading reproduces Figures 3-4 better than the default "
    "iff it holds more of the five, a tie keeps the default; (3) only then does fig1-<reading> run, and the "
    "default changes to that reading iff it also holds claims 1 and 2 there (if several qualify: more "
    "sub-parts, then the higher final PBT return on fig1-<reading>).")


@dataclass(frozen=True)
class ReadingTally:
    """One reading under :data:`READING_RULE`.

    Attributes:
        reading: the figures' suffix (``""``: the default reading).
        label: its name in the report.
        claim4, claim5: sub-parts held of claim 4 (of 3) on fig4[-reading] and of claim 5 (of 2) on
            fig3[-reading]; ``None``: that run is not among the inputs.
        better: whether it holds more of the five than the default (``None``: a count is missing;
            ``False`` for the default itself).
        fig1: claims 1 and 2 both held on fig1-<reading> (``None``: not run, or not applicable).
        fig1_pbt_final: the final top-half return of fig1-<reading>'s PBT arm (the rule's tie-break).
    """

    reading: str
    label: str
    claim4: int | None
    claim5: int | None
    better: bool | None
    fig1: bool | None = None
    fig1_pbt_final: float | None = None

    @property
    def total(self) -> int | None:
        return None if self.claim4 is None or self.claim5 is None else self.claim4 + self.claim5


def _parts_held(columns: list[_Column], reading: str, number: int) -> int | None:
    """Sub-parts of claim ``number`` held in ``reading``'s column (the paired one for the default)."""
    mine = [c for c in columns if c.reading == reading]
    if reading == "" and any(c.paired for c in mine):
        mine = [c for c in mine if c.paired]
    for col in mine:
        res = next((c for c in col.claims if c.number == number), None)
        if res is not None and res.verdict != NOT_RUN:
            return sum(p.verdict == HELD for p in res.parts)
    return None


def reading_rule(figs: Figures, *, margin: float = RETURN_MARGIN,
                 thresholds: Mapping[str, tuple[str, float]] | None = None, n_resamples: int = N_RESAMPLES,
                 random_state: int = RANDOM_STATE) -> list[ReadingTally]:
    """:data:`READING_RULE` applied to ``figs``: one tally per reading, the default first (``[]`` when
    no ablation of fig3 or fig4 is among ``figs``)."""
    boot: dict[str, Any] = {"margin": margin, "thresholds": thresholds, "n_resamples": n_resamples,
                            "random_state": random_state}
    c4, c5 = _reading_columns(figs, "fig4", boot), _reading_columns(figs, "fig3", boot)
    if not c4 and not c5:
        return []
    readings = list(dict.fromkeys(["", *(c.reading for c in [*c4, *c5] if c.reading)]))
    counts = {r: (_parts_held(c4, r, 4), _parts_held(c5, r, 5)) for r in readings}
    for k, (base, _number, cols) in enumerate((("fig4", 4, c4), ("fig3", 5, c5))):
        if not cols and base in figs:  # no ablation of this figure: the default's own column, all repeats
            res = _figure_claims(figs, base, **boot)[0]
            if res.verdict != NOT_RUN:
                held = list(counts[""])
                held[k] = sum(p.verdict == HELD for p in res.parts)
                counts[""] = (held[0], held[1])
    default = counts[""]
    default_total = None if default[0] is None or default[1] is None else default[0] + default[1]
    out: list[ReadingTally] = []
    for r in readings:
        n4, n5 = counts[r]
        total = None if n4 is None or n5 is None else n4 + n5
        better = False if r == "" else (None if total is None or default_total is None else total > default_total)
        fig1 = final = None
        if r and f"fig1-{r}" in figs:
            claims = _figure_claims(figs, f"fig1-{r}", **boot)
            if all(c.verdict != NOT_RUN for c in claims):
                fig1 = all(c.verdict == HELD for c in claims)
            pbt = find_variant(figs, "pbt", f"fig1-{r}")
            if pbt is not None:
                final = summarize_variant(pbt, thresholds=thresholds, n_resamples=n_resamples,
                                          random_state=random_state).final.mean
        out.append(ReadingTally(r, READINGS.get(r, r), n4, n5, better, fig1, final))
    return out


def rule_conclusion(tallies: Sequence[ReadingTally]) -> str:
    """What :data:`READING_RULE` concludes from ``tallies`` (one sentence)."""
    if not tallies:
        return "no ablation among the inputs"
    missing = [t for t in tallies if t.total is None]
    if missing:
        what = ", ".join(f"{base}{'-' + t.reading if t.reading else ''}" for t in missing
                         for base, n in (("fig4", t.claim4), ("fig3", t.claim5)) if n is None)
        return f"incomplete: the rule needs every reading's fig3 and fig4, and these are not among the inputs: {what}"
    better = [t for t in tallies if t.better]
    if not better:
        return (f"the default reading stays: no other reading holds more than its {tallies[0].total} of the five "
                "sub-parts (step 2), so fig1 need not run under another reading")
    pending = [t for t in better if t.fig1 is None]
    if pending:
        return ("step 3 is due: " + ", ".join(f"{t.label} holds {t.total} sub-parts against the default's "
                                              f"{tallies[0].total}" for t in better)
                + "; run " + " and ".join(f"`assistrl reproduce fig1-{t.reading} --budget paper`" for t in pending))
    qualified = [t for t in better if t.fig1]
    if not qualified:
        return ("the default reading stays: " + ", ".join(t.label for t in better)
                + " held more sub-parts but not claims 1 and 2 on fig1-<reading> (step 3)")
    best = max(qualified, key=lambda t: (t.total, -math.inf if t.fig1_pbt_final is None else t.fig1_pbt_final))
    return (f"the default should change to {best.label}: it holds {best.total} sub-parts against the default's "
            f"{tallies[0].total}, and claims 1 and 2 on fig1-{best.reading}; what depends on the default must then "
            "be rerun")


def rule_lines(tallies: Sequence[ReadingTally]) -> list[str]:
    """The readings section's table of :data:`READING_RULE` (``[]`` without tallies)."""
    if not tallies:
        return []

    def n(x: int | None, of: int) -> str:
        return NOT_RUN if x is None else f"{x} of {of}"

    lines = ["### Which reading reproduces Figures 3-4", "", f"The rule, fixed before any ablation ran: {READING_RULE}",
             "", "| reading | claim 4 parts held | claim 5 parts held | of the five | more than the default | "
             "claims 1 and 2 on fig1-<reading> |", "| --- | --- | --- | --- | --- | --- |"]
    for t in tallies:
        better = "(the default)" if t.reading == "" else {None: "not decided", True: "yes", False: "no"}[t.better]
        fig1 = "" if t.reading == "" else {None: NOT_RUN, True: HELD, False: NOT_HELD}[t.fig1]
        if t.fig1_pbt_final is not None:
            fig1 += f" (PBT final {t.fig1_pbt_final:.1f})"
        total = NOT_RUN if t.total is None else f"{t.total} of 5"
        lines.append(f"| {t.label} | {n(t.claim4, 3)} | {n(t.claim5, 2)} | {total} | {better} | {fig1} |")
    lines += ["", f"**Conclusion:** {rule_conclusion(tallies)}.", ""]
    return lines
