"""`denoisebench report DIR`: regenerate report.html and report.md from a saved result."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("report", help="regenerate report.html and report.md from a saved result, without recomputing")
    p.add_argument("dir", type=Path, metavar="DIR", help="a result directory written by `denoisebench run`")
    p.add_argument("--ratio", default=None, metavar="A/B",
                   help="quote the median device-time ratio of method A over B (default: the run's --ratio)")
    p.set_defaults(func=main)


def main(args) -> int:
    from denoisebench.reports import write_reports

    from .bench import parse_ratio

    html, md = write_reports(args.dir, parse_ratio(args.ratio) if args.ratio is not None else None)
    print(f"report: {html.resolve()}")
    print(f"markdown: {md.resolve()}")
    return 0
