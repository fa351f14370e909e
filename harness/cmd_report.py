"""`denoisebench report DIR`: regenerate report.html and report.md from a saved result."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("report", help="regenerate report.html and report.md from a saved result, without recomputing")
    p.add_argument("dir", type=Path, metavar="DIR", help="a result directory written by `denoisebench run`")
    p.add_argument("--ratio", default=None, metavar="A/B",
                   help="quote the median device-time ratio of method A over B (default: the run's --ratio)")
    p.add_argument("--columns", metavar="KEY[,KEY]", help="the summary table's metrics (default: the run's)")
    p.add_argument("--embed", nargs="?", const=True, default=None, metavar="FILE",
                   help="also write one self-contained HTML file with its previews inlined, to mail or attach to a "
                        "CI run (default DIR/report-embedded.html)")
    p.add_argument("--embed-frames", type=int, default=None, metavar="N",
                   help="frames per scene the self-contained file carries (default 3, spread over the scored frames)")
    p.set_defaults(func=main)


def main(args) -> int:
    from denoisebench.reports import write_reports

    from .bench import parse_ratio

    from denoisebench.core.errors import InputError

    pair = None
    if args.ratio is not None:
        from denoisebench.reports.schema import read_results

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
    from denoisebench.denoisers import registry

    html, md = write_reports(args.dir, pair, columns, registry.published_ratio(*pair) if pair else None)
    print(f"report: {html.resolve()}")
    print(f"markdown: {md.resolve()}")
    print(f"summaries: {(args.dir / 'metrics.json').resolve()} (means, CIs, timings per method); per frame: "
          f"{(args.dir / 'metrics.csv').resolve()}")
    if args.embed is not None:
        from denoisebench.reports import write_embedded

        if args.embed_frames is not None and args.embed_frames < 1:
            raise InputError(f"--embed-frames must be at least 1, got {args.embed_frames}")
        path = write_embedded(args.dir, None if args.embed is True else Path(args.embed), args.embed_frames)
        print(f"self-contained: {path.resolve()} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0
