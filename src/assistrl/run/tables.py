"""The run folder's CSV tables: the one writer (:func:`write_tables`, :func:`rows_to_csv`) and the one
checked reader of each (:func:`read_csv_table`; ``results.csv``, ``lineage.csv``, ``metrics.csv``,
``episodes.csv``, ``selection.csv``), with what each column holds (:data:`RESULTS_KINDS`, ...). The
file names and the columns are :mod:`assistrl.run.folder`'s, whose docstring says what each file holds."""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..validation import parse_cell
from .atomic import atomic_write_text
from .folder import (
    EPISODES_COLUMNS,
    EPISODES_FILE,
    KEY_COLUMNS,
    LINEAGE_COLUMNS,
    LINEAGE_FILE,
    METRICS_FILE,
    REQUIRED_RESULTS_COLUMNS,
    RESULTS_COLUMNS,
    RESULTS_FILE,
    SELECTION_COLUMNS,
    SELECTION_FILE,
    SELECTION_POOLED_COLUMNS,
)

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["CellKind", "DECISIONS", "EPISODES_KINDS", "EVIDENCE_ON", "LINEAGE_KINDS", "RESULTS_KINDS",
           "SELECTION_KINDS", "check_tables", "parse_float", "read_csv_table", "read_episodes_table",
           "read_lineage_table", "read_metrics_table", "read_results_columns", "read_results_rows",
           "read_results_table", "read_selection_table", "rows_to_csv", "write_tables"]


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def rows_to_csv(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """``rows`` as CSV text with a header of ``columns``: ``None`` and NaN are empty cells, floats are
    written in full (``repr``), a key a row lacks is an empty cell.

    >>> print(rows_to_csv([{"a": 1, "b": 0.1}, {"a": None, "b": float("nan")}], ["a", "b"]), end="")
    a,b
    1,0.1
    ,
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
    return buf.getvalue()


def write_tables(out: Path, rows: list[dict[str, Any]], lineage: list[dict[str, Any]],
                 metrics: list[dict[str, Any]] | None = None,
                 metric_cols: list[str] | None = None, episodes: list[dict[str, Any]] | None = None,
                 selection: list[dict[str, Any]] | None = None, results_cols: list[str] | None = None) -> None:
    """Write ``results.csv`` (with ``results_cols``, :func:`~assistrl.run.folder.results_columns`; default
    :data:`~assistrl.run.folder.RESULTS_COLUMNS`) and ``lineage.csv`` of run folder ``out``; ``metrics.csv`` when
    ``metrics`` and its columns (:func:`~assistrl.run.folder.metric_columns`) are given, ``episodes.csv`` and
    ``selection.csv`` when their rows are (None: the file is left as it is)."""
    out = Path(out)
    atomic_write_text(out / RESULTS_FILE, rows_to_csv(rows, results_cols or RESULTS_COLUMNS))
    atomic_write_text(out / LINEAGE_FILE, rows_to_csv(lineage, LINEAGE_COLUMNS))
    if metrics is not None and metric_cols is not None:
        atomic_write_text(out / METRICS_FILE, rows_to_csv(metrics, metric_cols))
    if episodes is not None:
        atomic_write_text(out / EPISODES_FILE, rows_to_csv(episodes, EPISODES_COLUMNS))
    if selection is not None:
        pooled = any("member_episodes" in r for r in selection)
        atomic_write_text(out / SELECTION_FILE,
                          rows_to_csv(selection, SELECTION_COLUMNS + (SELECTION_POOLED_COLUMNS if pooled else [])))


#: what a cell of a column must hold (:func:`read_csv_table`): ``key`` an integer, never empty;
#: ``integer`` an integer; ``integer?`` an integer or empty; ``number`` a number or empty (NaN);
#: ``flag`` 0 or 1
CellKind = str


#: the kind of every column of ``results.csv`` (a column a table lacks is not checked, see
#: :data:`~assistrl.run.folder.REQUIRED_RESULTS_COLUMNS`)
RESULTS_KINDS: dict[str, CellKind] = {
    "repeat": "key", "iteration": "key", "member": "key", "alpha": "number", "train_return": "number",
    "train_success": "number", "eval_return": "number", "eval_success": "number", "env_steps": "integer",
    "wall_time_s": "number", "cloned_from": "integer?", "failed": "flag", "handover_solved": "number",
    "learner_success": "number", "episode_return": "number", "episode_steps": "number", "all_env_steps": "integer"}


#: the kind of every column of ``lineage.csv``
LINEAGE_KINDS: dict[str, CellKind] = {"repeat": "key", "iteration": "key", "member": "key", "parent": "integer",
                                      "alpha_before": "number", "alpha_after": "number"}


#: the kind of every column of ``episodes.csv``
EPISODES_KINDS: dict[str, CellKind] = {"repeat": "key", "iteration": "key", "member": "key", "episode": "key",
                                       "return": "number", "success": "number", "distance": "number"}


#: the kind of every column of ``selection.csv``
SELECTION_KINDS: dict[str, CellKind] = {
    "repeat": "key", "iteration": "key", "member": "key", "parent": "integer?", "tested": "integer?",
    "decided": "decision",
    "on": "on?", "p_value": "number", "alpha_before": "number", "alpha_after": "number",
    "tested_episodes": "integer?", "member_episodes": "integer?"}


#: the words of ``selection.csv``'s ``decided`` and ``on`` columns
DECISIONS = ("evidence", "explore", "failed")


EVIDENCE_ON = ("return", "success", "distance")


_WANT_CELL = {"key": "an integer", "integer": "an integer", "integer?": "an integer or empty",
              "number": "a number or empty", "flag": "0 or 1", "decision": " or ".join(DECISIONS),
              "on?": " or ".join(EVIDENCE_ON) + " or empty"}


def _cell_ok(cell: str, kind: CellKind) -> bool:
    s = cell.strip()
    if kind == "flag":
        return s in ("0", "1")
    if kind == "decision":
        return s in DECISIONS
    if kind == "on?":
        return s == "" or s in EVIDENCE_ON
    if kind == "number":
        try:
            parse_float(s)
        except ValueError:
            return False
        return True
    if s == "" and kind == "integer?":
        return True
    try:
        int(s)
    except ValueError:
        return False
    return True


def read_csv_table(path: str | os.PathLike[str], kinds: dict[str, CellKind] | None = None,
                   required: Iterable[str] = (), other: CellKind | None = None) -> pd.DataFrame:
    """One CSV table of a run folder, checked, every cell as the text written (``""`` for an empty cell),
    header names stripped of spaces; blank lines are skipped. An empty file is a table without columns.

    :param kinds: what the cells of a column must hold (:data:`CellKind`), for the columns the table has
    :param required: the columns the table must have
    :param other: the kind of every column ``kinds`` does not name (None: not checked)
    :raises FileNotFoundError: there is no file at ``path``
    :raises ValueError: the table is damaged, in one line naming the file and the line: not UTF-8 text, a
        column named twice or missing, a row with more or fewer cells than the header (a row cut in the
        middle), a file that ends inside its last row, or a cell that is not what its column holds
    """
    import pandas as pd

    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (expected a CSV table)") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        for cells in reader:
            if not cells or (len(cells) == 1 and not cells[0].strip()):
                continue  # a blank line
            if header is None:
                header = [c.strip() for c in cells]
                continue
            if len(cells) != len(header):
                raise ValueError(f"{path}, line {reader.line_num}: {len(cells)} cell(s) where the header has "
                                 f"{len(header)}: the row is cut or has extra cells")
            rows.append(cells)
            lines.append(reader.line_num)
    except csv.Error as exc:
        raise ValueError(f"{path}, line {reader.line_num}: not a readable CSV row ({exc})") from None
    if header is None:
        return pd.DataFrame()
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:
        raise ValueError(f"{path}, line 1: column(s) {', '.join(map(repr, twice))} named twice")
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (has: {', '.join(header) or 'none'})")
    if rows and not text.endswith(("\n", "\r")):
        raise ValueError(f"{path}, line {lines[-1]}: the file ends inside this row (the row is cut)")
    wanted = [(j, c, (kinds or {}).get(c, other)) for j, c in enumerate(header)]
    checks = [(j, c, k) for j, c, k in wanted if k is not None]
    for cells, line in zip(rows, lines):
        for j, c, kind in checks:
            if not _cell_ok(cells[j], kind):
                raise ValueError(f"{path}, line {line}: column {c!r} must hold {_WANT_CELL[kind]}, got {cells[j]!r}")
    return pd.DataFrame(rows, columns=header, dtype=object) if rows else pd.DataFrame(columns=header, dtype=object)


def read_results_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """The one reader of ``run_dir/results.csv``: the table, checked (:func:`read_csv_table` with
    :data:`RESULTS_KINDS` and :data:`~assistrl.run.folder.REQUIRED_RESULTS_COLUMNS`), every cell as the text written;
    :func:`read_results_rows` and :func:`read_results_columns` are built on it.

    :raises FileNotFoundError: the folder has no ``results.csv``
    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    path = Path(run_dir) / RESULTS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} does not exist: is {str(run_dir)!r} a finished run folder?")
    return read_csv_table(path, RESULTS_KINDS, REQUIRED_RESULTS_COLUMNS)


def read_lineage_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """``run_dir/lineage.csv``, checked (:data:`LINEAGE_KINDS`, every column required), every cell as the
    text written; a folder without the file gives an empty table with the columns.

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    import pandas as pd

    path = Path(run_dir) / LINEAGE_FILE
    if not path.is_file():
        return pd.DataFrame(columns=LINEAGE_COLUMNS, dtype=object)
    return read_csv_table(path, LINEAGE_KINDS, LINEAGE_COLUMNS)


def read_episodes_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame | None:
    """``run_dir/episodes.csv``, checked (:data:`EPISODES_KINDS`, every column required), every cell as
    the text written; None when the folder has no ``episodes.csv`` (a run folder from before it existed).

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    return _read_optional(Path(run_dir) / EPISODES_FILE, EPISODES_KINDS, EPISODES_COLUMNS)


def read_selection_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame | None:
    """``run_dir/selection.csv``, checked (:data:`SELECTION_KINDS`, every column required), every cell as
    the text written; None when the folder has none (a run of the paper rule).

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    return _read_optional(Path(run_dir) / SELECTION_FILE, SELECTION_KINDS, SELECTION_COLUMNS)


def _read_optional(path: Path, kinds: dict[str, CellKind], columns: list[str]) -> pd.DataFrame | None:
    """The table at ``path`` checked with every one of ``columns`` required, or None when there is none."""
    return read_csv_table(path, kinds, columns) if path.is_file() else None


def read_metrics_table(run_dir: str | os.PathLike[str]) -> pd.DataFrame | None:
    """``run_dir/metrics.csv``, checked (the :data:`~assistrl.run.folder.KEY_COLUMNS` integers, every other column
    numbers), every cell as the text written; None when the folder has no ``metrics.csv``.

    :raises ValueError: the table is damaged (the message names the file and the line)
    """
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        return None
    return read_csv_table(path, {c: "key" for c in KEY_COLUMNS}, KEY_COLUMNS, other="number")


def check_tables(run_dir: str | os.PathLike[str]) -> str | None:
    """The first damage found in ``run_dir``'s ``results.csv``, ``lineage.csv`` and ``metrics.csv`` (the
    reader's one-line message), or None when every table there reads (a table not written yet is fine)."""
    out = Path(run_dir)
    try:
        if (out / RESULTS_FILE).is_file():
            read_results_table(out)
        read_lineage_table(out)
        read_metrics_table(out)
        read_episodes_table(out)
        read_selection_table(out)
    except ValueError as exc:
        return str(exc)
    return None


def read_results_rows(run_dir: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The rows of ``run_dir/results.csv`` as dicts of strings (as :class:`csv.DictReader` gives them),
    in file order, checked by :func:`read_results_table`: what :func:`assistrl.run.lineage.lineage_trace` and
    :func:`~assistrl.run.lineage.best_final_member` take."""
    rows: list[dict[str, str]] = read_results_table(run_dir).to_dict("records")
    return rows


def parse_float(text: str | None) -> float:
    """One CSV cell as a float; empty, ``None``, ``nan``, ``none``, ``null`` or ``na`` give NaN
    (:func:`assistrl.validation.parse_cell`, the one rule for an empty cell).

    >>> parse_float(" 2.5 "), parse_float(""), parse_float("NaN")
    (2.5, nan, nan)

    :raises ValueError: the cell is text that is not a number
    """
    return parse_cell(text)


def _parse_column(cells: list[str]) -> tuple[np.ndarray, int | None]:
    """The cells as floats (NaN where not a number) and the index of the first non-number, if any."""
    out = np.empty(len(cells), dtype=float)
    bad = None
    for i, cell in enumerate(cells):
        try:
            out[i] = parse_float(cell)
        except ValueError:
            out[i] = math.nan
            if bad is None:
                bad = i
    return out, bad


def read_results_columns(run_dir: str | os.PathLike[str],
                         required: tuple[str, ...] = REQUIRED_RESULTS_COLUMNS) -> dict[str, np.ndarray]:
    """Each column of ``run_dir/results.csv`` as a 1-D float array, one entry per row in file order
    (empty cells are NaN, and so are the cells of a column outside :data:`RESULTS_KINDS` that are not
    numbers), read by :func:`read_results_table`.

    :raises FileNotFoundError: the folder has no ``results.csv``
    :raises ValueError: the table is damaged (:func:`read_csv_table`), a column of ``required`` is
        missing, or the table has no rows
    """
    path = Path(run_dir) / RESULTS_FILE
    table = read_results_table(run_dir)
    header = list(table.columns)
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (has: {', '.join(header) or 'none'})")
    if len(table) == 0:
        raise ValueError(f"{path}: no data rows")
    cols = {c: _parse_column(table[c].tolist())[0] for c in header}
    if "failed" not in cols:  # a table from before the column existed: no member failed
        cols["failed"] = np.zeros(len(table))
    return cols
