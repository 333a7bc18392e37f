"""How the report writes a number, an interval and a table cell (shared by every section)."""

from __future__ import annotations

import math

from .stats import FinalStat

__all__ = ["fmt_ci", "fmt_num", "md_cell"]


def fmt_num(x: float | None, digits: int = 1) -> str:
    """``x`` with ``digits`` decimals, two significant digits when smaller than that, ``n/a`` when
    missing or not finite.

    >>> fmt_num(12.345), fmt_num(0.00012, 2), fmt_num(float("nan"))
    ('12.3', '0.00012', 'n/a')
    """
    if x is None or not math.isfinite(x):
        return "n/a"
    if x != 0 and abs(x) < 10 ** (-digits):
        return f"{x:.2g}"
    return f"{x:.{digits}f}"


def fmt_ci(s: FinalStat, digits: int = 1) -> str:
    """``mean [low, high]`` of a final value with its interval."""
    return f"{fmt_num(s.mean, digits)} [{fmt_num(s.low, digits)}, {fmt_num(s.high, digits)}]"


def md_cell(text: str) -> str:
    """``text`` made safe for one cell of a Markdown table (no ``|``, no line break)."""
    return text.replace("|", "/").replace("\n", " ")
