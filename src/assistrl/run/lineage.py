"""A PBT run's lineage, read from the rows of its results table: whose weights each member's final
weights were, iteration by iteration, and the alpha schedule they experienced.

:func:`lineage_trace` recovers, from a results table (``results.csv`` as rows of text, or rows of
numbers), the alpha schedule that a final member's weights actually experienced, following its
``cloned_from`` copies backwards; :func:`best_final_member` picks the member to trace (``assistrl
render`` and the ``replay`` schedule use it). A cell is read as :func:`assistrl.validation.parse_cell`
reads it, the rule ``results.csv``'s reader uses too. Like :mod:`assistrl.schedules`, this module
reads no file and knows no torch: the caller hands it the rows (:func:`assistrl.run.tables.read_results_rows`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from ..validation import check_int, is_real, parse_cell

__all__ = ["best_final_member", "lineage_members", "lineage_trace"]


def _count(value: Any, name: str, minimum: int) -> int:
    return check_int(name, value, minimum=minimum)


def _is_missing(value: Any) -> bool:
    """Whether a cell holds no number: an empty or NaN cell (:func:`~assistrl.validation.parse_cell`)."""
    if isinstance(value, str):
        try:
            return math.isnan(parse_cell(value))
        except ValueError:
            return False
    try:
        return value is None or math.isnan(float(value))
    except (TypeError, ValueError):
        return False


def _as_int(value: Any, column: str) -> int:
    """A table cell (the text read from a CSV file, or a number) as an int."""
    if isinstance(value, str):
        try:
            f = float(value.strip())
        except ValueError:
            raise ValueError(f"column {column!r} must hold integers, got {value!r}") from None
    elif is_real(value):
        f = float(value)
    else:
        raise ValueError(f"column {column!r} must hold integers, got {value!r}")
    if not f.is_integer():
        raise ValueError(f"column {column!r} must hold integers, got {value!r}")
    return int(f)


def _as_float(value: Any, column: str) -> float:
    if _is_missing(value):
        return math.nan
    try:
        return float(value.strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        raise ValueError(f"column {column!r} must hold numbers, got {value!r}") from None


def _get(row: Mapping, column: str) -> Any:
    if column not in row:
        raise ValueError(f"results row has no {column!r} column (columns: {sorted(row)})")
    return row[column]


def _table(rows: Iterable[Mapping], repeat: int) -> tuple[dict[tuple[int, int], Mapping], int]:
    """Rows of ``repeat`` indexed by ``(iteration, member)``, and the last iteration."""
    repeat = _count(repeat, "repeat", 0)
    table: dict[tuple[int, int], Mapping] = {}
    for row in rows:
        if _as_int(_get(row, "repeat"), "repeat") != repeat:
            continue
        key = (_as_int(_get(row, "iteration"), "iteration"), _as_int(_get(row, "member"), "member"))
        if key in table:
            raise ValueError(f"repeat {repeat} has two rows for iteration {key[0]}, member {key[1]}")
        table[key] = row
    if not table:
        raise ValueError(f"no rows for repeat {repeat}")
    return table, max(it for it, _ in table)


def _row(table: Mapping[tuple[int, int], Mapping], iteration: int, member: int, repeat: int) -> Mapping:
    try:
        return table[(iteration, member)]
    except KeyError:
        raise ValueError(f"no row for repeat {repeat}, iteration {iteration}, member {member}") from None


def lineage_members(rows: Iterable[Mapping], member: int, repeat: int = 0) -> list[int]:
    """Whose weights were trained in each iteration, on the way to ``member``'s final weights.

    Entry ``i`` is the member that trained those weights during iteration ``i``; see
    :func:`lineage_trace` for the table's conventions.

    :param rows: the results table (dicts with ``repeat, iteration, member, cloned_from``)
    :param member: the member whose final weights are traced
    :param repeat: which repeat of the experiment
    """
    member = _count(member, "member", 0)
    table, last = _table(rows, repeat)
    cur = member
    _row(table, last, cur, repeat)
    path = [cur]
    for i in range(last, 0, -1):
        parent = _get(_row(table, i - 1, cur, repeat), "cloned_from")
        if not _is_missing(parent):
            cur = _as_int(parent, "cloned_from")
        path.append(cur)
    return path[::-1]


def lineage_trace(rows: Iterable[Mapping], member: int, repeat: int = 0) -> list[float]:
    """The alpha schedule that the final weights of ``member`` experienced, iterations ``0 .. T``.

    ``rows`` is a results table (e.g. from :class:`csv.DictReader`, so values may be strings) with
    one row per ``(repeat, iteration, member)``: ``alpha`` is the alpha the member trained with in
    that iteration, and ``cloned_from`` is the member whose weights it took in the exploit right
    *after* that iteration (``None``, ``''`` or NaN when it was not replaced). Tracing starts at the
    last iteration ``T`` with ``member``; going from iteration ``i`` to ``i - 1``, if row
    ``(i - 1, cur)`` has a ``cloned_from``, the weights ``cur`` started iteration ``i`` with were
    trained by that parent in iteration ``i - 1``, so the trace follows the parent. A clone recorded
    after the last iteration is ignored: the trace is that of the weights evaluated at ``T``.

    >>> rows = [
    ...     {"repeat": 0, "iteration": 0, "member": 0, "alpha": 0.1, "cloned_from": None},
    ...     {"repeat": 0, "iteration": 0, "member": 1, "alpha": 0.2, "cloned_from": 0},
    ...     {"repeat": 0, "iteration": 1, "member": 0, "alpha": 0.3, "cloned_from": None},
    ...     {"repeat": 0, "iteration": 1, "member": 1, "alpha": 0.4, "cloned_from": None},
    ... ]
    >>> lineage_trace(rows, member=1)
    [0.1, 0.4]

    :param rows: the results table: mappings with ``repeat, iteration, member, alpha, cloned_from``
    :param member: the member whose final weights are traced
    :param repeat: which repeat of the experiment
    :return: one alpha per iteration, ordered by iteration
    """
    rows = list(rows)
    path = lineage_members(rows, member, repeat)
    table, _ = _table(rows, repeat)
    return [_as_float(_get(table[(i, m)], "alpha"), "alpha") for i, m in enumerate(path)]


def best_final_member(rows: Iterable[Mapping], repeat: int = 0, metric: str = "eval_return") -> int:
    """The member with the highest ``metric`` at the last iteration of ``repeat``.

    Missing or NaN values rank lowest; ties go to the lowest member index.

    >>> rows = [{"repeat": 0, "iteration": 0, "member": m, "eval_return": r} for m, r in enumerate("1 3 3".split())]
    >>> best_final_member(rows)
    1

    :param rows: the results table: mappings with ``repeat, iteration, member`` and ``metric``
    :param repeat: which repeat of the experiment
    :param metric: the column to maximise
    """
    table, last = _table(rows, repeat)
    best: tuple[float, int] | None = None
    for (it, m), row in table.items():
        if it != last:
            continue
        v = _as_float(_get(row, metric), metric)
        v = -math.inf if math.isnan(v) else v
        if best is None or v > best[0] or (v == best[0] and m < best[1]):
            best = (v, m)
    assert best is not None
    return best[1]
