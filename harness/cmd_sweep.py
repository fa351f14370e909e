"""`denoisebench sweep`: run a grid of denoiser parameters and plot every metric and stage time against them."""
from __future__ import annotations

from denoisebench.core.errors import InputError

from .defaults import EXAMPLE_AXIS
from .options import add_arguments, run_options


def register(sub) -> None:
    from .sweep import FORM, MAX_POINTS

    p = sub.add_parser(
        "sweep",
        help="run a grid of denoiser parameters; report each metric and per-stage device time against each parameter",
        description="Run every point of a parameter grid through the same pipeline as `run` (render cache, reuse of "
                    "identical runs, failures recorded) and write sweep.html and sweep.md: each metric against each "
                    "parameter, one line per scene with 95% CIs, and the median device ms per stage. Each size's "
                    "ordinary run (report.html with the image viewer for every grid point) is in OUT/<size>/ (the "
                    f"preset's name without --size). Grid axes: {FORM}. Axes of one method form its product grid; other methods "
                    "keep their defaults.",
    )
    p.add_argument("grid", nargs="+", metavar="METHOD.PARAM=V1,V2,...", help=f"a grid axis, e.g. {EXAMPLE_AXIS}")
    add_arguments(p, run_options("sweep"),
                  {"--size": "resolution(s) WxH[,WxH...]: each size is run separately and is its own line per scene"})
    p.add_argument("--yes", action="store_true", help=f"run a grid of more than {MAX_POINTS} points")
    p.set_defaults(func=main)


def main(args) -> int:
    from .options import command_line, config
    from .sweep import MAX_POINTS, execute, parse_grid, sizes_from

    grid = parse_grid(list(args.grid))
    sizes = sizes_from(args.size)
    n = len(grid.points) * len(sizes)
    if n > MAX_POINTS and not args.yes:
        raise InputError(f"the grid has {n} points ({len(grid.points)} x {len(sizes)} size(s)), more than "
                         f"{MAX_POINTS}: pass --yes to run it all")
    from denoisebench.reports import sweep as sweep_report
    from denoisebench.reports.summary import write_sweep_summary

    from .outpaths import check_out_file

    if args.json is not None:
        check_out_file(args.json, "--json")
    cfg = config(args, "sweep", size=None, denoisers=grid.methods())
    head = [*args.grid, *(["--size", args.size] if args.size else [])]
    out = execute(cfg, grid, sizes, command_line(cfg, "sweep", head))
    print(f"sweep: {len(grid.points)} point(s) x {len(sizes)} size(s)")
    print(sweep_report.summary_text(out))
    print(f"report: {(out / 'sweep.html').resolve()}")
    print(f"markdown: {(out / 'sweep.md').resolve()}")
    if args.json is not None:
        write_sweep_summary(out, args.json)
        print(f"summary: {args.json.resolve()}")
    return 0

