"""`denoisebench sweep`: run a grid of denoiser parameters and plot every metric and stage time against them."""
from __future__ import annotations

import shlex

from .defaults import EXAMPLE_AXIS
from denoisebench.core.errors import InputError


def register(sub) -> None:
    from .cmd_run import add_options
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
    add_options(p, size_help="resolution(s) WxH[,WxH...]: each size is run separately and is its own line per scene")
    p.add_argument("--yes", action="store_true", help=f"run a grid of more than {MAX_POINTS} points")
    p.set_defaults(func=main)


def main(args) -> int:
    from .cmd_run import config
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
    cfg = config(args, size=None, denoisers=grid.methods())
    out = execute(cfg, grid, sizes, "denoisebench sweep " + " ".join(shlex.quote(a) for a in _argv(args)))
    print(f"sweep: {len(grid.points)} point(s) x {len(sizes)} size(s)")
    print(sweep_report.summary_text(out))
    print(f"report: {(out / 'sweep.html').resolve()}")
    print(f"markdown: {(out / 'sweep.md').resolve()}")
    if args.json is not None:
        write_sweep_summary(out, args.json)
        print(f"summary: {args.json.resolve()}")
    return 0


def _argv(args) -> list[str]:
    """The command as given (for the report), rebuilt from the parsed options."""
    out = list(args.grid)
    for opt in ("scenes", "preset", "device", "frames", "size", "exposure", "tonemap", "warmup"):
        v = getattr(args, opt)
        if v is not None and not (opt == "preset" and v == "quick") and not (opt == "warmup" and v == 5) \
                and not (opt == "exposure" and v == 0.0) and not (opt == "tonemap" and v == "clamp"):
            out += [f"--{opt}", str(v)]
    for prm in args.param:
        out += ["--param", prm]
    for s in args.sequence:
        out += ["--sequence", str(s)]
    if args.no_reuse:
        out.append("--no-reuse")
    return out
