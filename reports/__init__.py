"""HTML and Markdown reports of a result directory (results.json + metrics.json + PNG previews)."""
from __future__ import annotations

import sys
from pathlib import Path


def write_reports(out: Path, ratio: tuple[str, str] | None = None, columns: list[str] | None = None,
                  published: dict | None = None) -> tuple[Path, Path]:
    """(Re)write OUT/report.html and OUT/report.md from the saved results; nothing is recomputed.

    ratio: the (A, B) pair of the device-time ratio, instead of the run's, with `published` what A
    declares was published about it (results.json `ratio_published`); columns: the summary
    table's metrics, instead of the run's (or the default)."""
    from denoisebench.core.atomic import write_atomic_bytes

    from . import html, markdown
    from .model import load
    from .files import check_outputs

    out = Path(out)
    results, metrics = load(out)
    for scene, method, what in check_outputs(out, results):
        print(f"denoisebench: warning: {scene} / {method}: outputs missing from {out} ({what}); "
              "the report marks them", file=sys.stderr)
    if ratio is not None:
        results = {k: v for k, v in results.items() if k != "ratio_published"}
        results["ratio"] = list(ratio)
        if published:
            results["ratio_published"] = dict(published)
    if columns is not None:
        results = dict(results, columns=list(columns))
    hpath, mpath = out / "report.html", out / "report.md"
    write_atomic_bytes(hpath, html.render(results, metrics).encode("utf-8"))
    write_atomic_bytes(mpath, markdown.render(results, metrics).encode("utf-8"))
    return hpath, mpath


def print_summary(out: Path, file=None) -> None:
    """The per-scene summary tables as terminal tables (what `run` prints at the end; report.md has them
    as Markdown)."""
    from . import terminal
    from .model import load

    results, metrics = load(Path(out))
    terminal.print_summary(results, metrics, terminal.console(file))


def write_embedded(out: Path, path: Path | None = None, frames: int | None = None) -> Path:
    """A single self-contained HTML report (its previews inlined) of OUT, to mail or attach to a CI run."""
    from denoisebench.core.atomic import write_atomic_bytes

    from . import html
    from .model import load

    out = Path(out)
    results, metrics = load(out)
    path = Path(path) if path is not None else out / "report-embedded.html"
    page = html.render(results, metrics, embed=(out, frames or html.EMBED_FRAMES))
    write_atomic_bytes(path, page.encode("utf-8"))
    return path
