"""What `run` prints at the end: the summary tables as terminal tables (rich), coloured on a terminal.

report.md keeps the Markdown; here the same values are laid out for a console: one table per scene
with the summary's columns, the best bold and green, ties marked ≈, failures and skips below."""
from __future__ import annotations

import sys

from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from .model import META, failures, scene_tables, skipped, split_columns
from .format import ARROWS, cell_text, fmt_half



def console(file=None) -> Console:
    """A console on stderr or `file`; off a terminal it is wide and plain (no colour codes in a log)."""
    f = file if file is not None else sys.stdout
    tty = hasattr(f, "isatty") and f.isatty()
    return Console(file=f, width=None if tty else 200, color_system="auto" if tty else None,
                   highlight=False, soft_wrap=False)


def _cell(c, key: str) -> Text:
    shown = cell_text(c, key)
    if shown is None:
        return Text("–", style="dim")
    if c.mean is not None:
        half = fmt_half(c.lo, c.hi, key)
        shown += f" ±{half}" if half else ""
        if c.p95 is not None:
            shown += f" (p95 {cell_text(type(c)(c.p95, None, None, 0), key)})"
    if c.best:
        return Text(shown, style="bold green")
    return Text(("≈ " if c.not_significant else "") + shown)


def print_summary(results: dict, metrics: dict, out: Console) -> None:
    for t in scene_tables(results, metrics):
        cols, _ = split_columns(t, results.get("columns"))
        title = f"{t.name}  {t.info.get('width')}×{t.info.get('height')}, {t.info.get('frames')} frames" + (
            f", noise ceiling {t.ceiling:.2f} dB" if t.ceiling is not None else "")
        tb = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
        tb.add_column("method", no_wrap=True)
        for k in cols:
            label, better, unit = META[k]
            tb.add_column(f"{label}{' (' + unit + ')' if unit else ''} {ARROWS[better]}", justify="right", no_wrap=True)
        for r in t.rows:
            name = Text(r.method + (f" ({r.mark})" if r.mark else ""))
            if r.outlier_frames:
                name.append(f" ⚠ outliers in {r.outlier_frames} frames", style="yellow")
            if r.status != "ok":
                tb.add_row(name, Text(r.status if r.status == "skipped" else f"failed: {r.error}", style="red"))
                continue
            tb.add_row(name, *[_cell(r.cells.get(k), k) for k in cols])
        out.print(tb)
    for s, m, e in failures(results):
        out.print(Text(f"failed: {m} on {s}: {e}", style="red"))
    for m, why in skipped(results):
        out.print(Text(f"skipped: {m}: {why}", style="yellow"))
    out.print(Text("mean ± half its 95% block-bootstrap CI over frames after warm-up; bold: best; ≈: not significantly "
                   "different from it; Time: median device ms with its p95. Definitions: report.md.", style="dim"))


def print_rows(out: Console, title: str, rows: list[list[str]], left: int = 1) -> None:
    """A plain table: header row, then rows; the first `left` columns left-aligned."""
    tb = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    for i, h in enumerate(rows[0]):
        tb.add_column(h, justify="left" if i < left else "right", overflow="fold")
    for r in rows[1:]:
        tb.add_row(*[Text(c, style="dim" if c.startswith("≈") else "") for c in r])
    out.print(tb)
