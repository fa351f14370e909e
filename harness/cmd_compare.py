"""`denoisebench compare A B [C...]`: result folders side by side, with paired differences and their CIs."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("compare", help="compare result folders: per scene and method, the paired difference of "
                                       "every headline metric with its 95%% CI, and what differs between the runs")
    p.add_argument("dirs", nargs="+", type=Path, metavar="DIR", help="result folders; the first (A) is the baseline")
    p.add_argument("--out", type=Path, default=Path("."),
                   help="folder for compare.html, compare.md and compare.json (default: the current folder)")
    p.set_defaults(func=main)


def main(args) -> int:
    from denoisebench.reports import compare, terminal

    from denoisebench.core.errors import InputError
    from .outpaths import check_out_dir

    if len(args.dirs) < 2:
        raise InputError("compare needs at least two result folders (A B [C ...])")
    runs = compare.open_runs(args.dirs)
    comp = compare.comparison(runs)
    check_out_dir(args.out, "--out")
    con = terminal.console()
    for c in comp:
        terminal.print_rows(con, f"{c['a']} → {c['b']}", compare.compare_rows(c), left=2)
    con.print(compare.COMPARE_LEGEND, style="dim")
    h, m = compare.write_compare(runs, comp, args.out)
    print(f"compare: {h.resolve()}")
    print(f"markdown: {m.resolve()}")
    return 0
