"""`denoisebench report DIR`: regenerate report.html and report.md from a saved result."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("report", help="regenerate report.html and report.md from a saved result, without recomputing")
    p.add_argument("dir", type=Path, metavar="DIR", help="a result directory written by `denoisebench run`")
    p.set_defaults(func=main)


def main(args) -> int:
    from reports import write_reports

    html, md = write_reports(args.dir)
    print(f"report: {html.resolve()}")
    print(f"markdown: {md.resolve()}")
    return 0
