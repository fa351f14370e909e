"""`denoisebench leaderboard DIR...`: one ranked table per scene across many result folders."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("leaderboard", help="rank every method of every result folder, one table per scene")
    p.add_argument("dirs", nargs="+", type=Path, metavar="DIR", help="result folders")
    p.add_argument("--metric", default="psnr", help="the metric ranked on (default: %(default)s)")
    p.set_defaults(func=main)


def main(args) -> int:
    from denoisebench.reports import compare, terminal

    runs = compare.open_runs(args.dirs)
    con = terminal.console()
    for board in compare.leaderboard(runs, args.metric):
        terminal.print_rows(con, f"{board['scene']}: ranked on {board['key']}", compare.leaderboard_rows(board), left=3)
    return 0
