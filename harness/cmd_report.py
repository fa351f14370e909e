"""`denoisebench report DIR`: regenerate report.html and report.md from a saved result."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("report", help="regenerate report.html and report.md from a saved result, without recomputing")
    p.add_argument("dir", type=Path, metavar="DIR", help="a result directory written by `denoisebench run`")
    p.add_argument("--ratio", default=None, metavar="A/B",
                   help="quote the median device-time ratio of method A over B (default: the run's --ratio)")
    p.add_argument("--columns", metavar="KEY[,KEY]", help="the summary table's metrics (default: the run's)")
    p.set_defaults(func=main)


def main(args) -> int:
    from denoisebench.reports import write_reports

    from .bench import parse_ratio

    pair = None
    if args.ratio is not None:
        from denoisebench.reports.schema import read_results

        from .errors import InputError

        pair = parse_ratio(args.ratio)
        ran = {m.get("name") for m in read_results(args.dir).get("methods", [])}
        for name in pair:
            if name not in ran:
                raise InputError(f"--ratio {args.ratio}: {name!r} is not a method of {args.dir} "
                                 f"({', '.join(sorted(str(m) for m in ran))})")
    columns = None
    if args.columns:
        from denoisebench.reports.model import check_columns

        columns = check_columns([c.strip() for c in args.columns.split(",") if c.strip()])
    html, md = write_reports(args.dir, pair, columns)
    print(f"report: {html.resolve()}")
    print(f"markdown: {md.resolve()}")
    print(f"summaries: {(args.dir / 'metrics.json').resolve()} (means, CIs, timings per method); per frame: "
          f"{(args.dir / 'metrics.csv').resolve()}")
    return 0
