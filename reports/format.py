"""How metric values are printed: each metric's format from the one metric table (metrics/table.py)."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from denoisebench.metrics import table

if TYPE_CHECKING:
    from .model import Cell

ARROWS = {"high": "↑", "low": "↓", "one": "→1", "target": "→ref"}
"""Beside a column's label: its direction (metrics/table.py BETTER)."""
BETTER_TEXT = {"high": "higher is better", "low": "lower is better", "one": "closest to 1 is best",
               "target": "closest to the reference's own value is best"}


def fmt(v: float | None, key: str) -> str:
    """A metric value at a precision that fits its range."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    style = "time" if key.startswith("time_ms") else getattr(table.BY_KEY.get(key), "format", "auto")
    if style in ("2f", "4f"):
        return f"{v:.{style}}"
    if style in ("time", "count"):
        return f"{v:.{2 if style == 'time' else 1}f}" if abs(v) < 100 else f"{v:.0f}"
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e4):
        return f"{v:.2e}"
    return f"{v:.4f}"


def fmt_half(lo: float | None, hi: float | None, key: str) -> str:
    if lo is None or hi is None:
        return ""
    return fmt((hi - lo) / 2.0, key)


def cell_text(c: Cell | None, key: str) -> str | None:
    """The value a table shows: the mean (Time: the median), "≥ bound" where reference-limited, None
    when undefined."""
    if c is None:
        return None
    if c.mean is None:
        return None if c.bound is None else f"≥ {fmt(c.bound, key)}"
    return fmt(c.mean, key)
