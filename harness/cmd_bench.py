"""`denoisebench bench`: per-stage timing of denoisers on one OpenCL device (harness/bench.py)."""
from __future__ import annotations

from pathlib import Path

from .defaults import DEFAULT_RATIO, EXAMPLE_PARAM


def register(sub) -> None:
    p = sub.add_parser("bench", help="time denoisers per stage (device, host, transfers) and across image sizes",
                       description="Time denoisers on one OpenCL device. Frames come from the synthetic "
                                   "generator (harness/synthetic.py) unless --sequence is given.")
    p.add_argument("denoisers", nargs="+", metavar="DENOISER", help="registered denoiser names (see `denoisers`)")
    p.add_argument("--size", default="1280x720", help="WIDTHxHEIGHT of the synthetic frames (default 1280x720)")
    p.add_argument("--frames", type=int, default=20, help="frames per denoiser; frame 0 is reported apart (default 20)")
    p.add_argument("--device", default=None,
                   help="OpenCL device: gpu, cpu, PLATFORM:DEVICE or a name substring "
                        "(default $DENOISEBENCH_DEVICE, else the first GPU, else the CPU)")
    p.add_argument("--sequence", type=Path, default=None, help="time on a rendered sequence directory instead")
    p.add_argument("--scaling", default="320x180,640x360,1280x720",
                   help="comma-separated sizes for the cost-vs-pixels table (synthetic frames); 'none' skips it")
    p.add_argument("--scaling-frames", type=int, default=None, help="frames per size in the scaling run "
                   "(default half of --frames, at least 4)")
    p.add_argument("--param", action="append", default=[], metavar="DENOISER.NAME=VALUE",
                   help=f"set a denoiser parameter, e.g. {EXAMPLE_PARAM} (repeatable)")
    p.add_argument("--ratio", default=None, metavar="A/B",
                   help="report the median device-time ratio of method A over method B (default "
                        f"{'/'.join(DEFAULT_RATIO)}, when both are benchmarked)")
    p.add_argument("--json", type=Path, default=None, help="also write the numbers as JSON (docs/FORMAT.md)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def parse_params(items: list[str]) -> dict[str, dict]:
    from denoisebench.denoisers import registry

    from denoisebench.core.errors import InputError

    out: dict[str, dict] = {}
    for item in items:
        key, sep, value = item.partition("=")
        den, dot, name = key.partition(".")
        if not sep or not dot or not den or not name:
            raise InputError(f"--param {item!r}: expected DENOISER.NAME=VALUE")
        cls = registry.get(den)
        known = {p.name: p for p in cls.params}
        if name not in known:
            valid = ", ".join(known) or "(none)"
            raise InputError(f"--param {item!r}: {den} has no parameter {name!r}; valid: {valid}")
        out.setdefault(den, {})[name] = known[name].parse(value)
    return out


def main(args) -> int:
    from .bench import DEFAULT_RATIO, SIZE_BOUNDS, bench, format_text, parse_ratio, parse_size, write_json
    from denoisebench.core.errors import InputError

    from .outpaths import check_out_file

    if args.scaling_frames is not None and args.scaling_frames < 2:
        raise InputError("--scaling-frames must be at least 2")
    if args.json is not None:
        check_out_file(args.json, "--json")  # before the benchmark, not after it
    scaling = () if args.scaling.strip().lower() in ("", "none") else \
        tuple(parse_size(s.strip(), "--scaling size", **SIZE_BOUNDS) for s in args.scaling.split(",") if s.strip())
    ratio = DEFAULT_RATIO
    if args.ratio is not None:
        ratio = parse_ratio(args.ratio)
        missing = [n for n in ratio if n not in args.denoisers]
        if missing:
            raise InputError(f"--ratio {args.ratio}: {missing[0]!r} is not being benchmarked")
    result = bench(list(args.denoisers), size=parse_size(args.size, "--size", **SIZE_BOUNDS), frames=args.frames, device=args.device,
                   sequence=args.sequence, scaling=scaling, scaling_frames=args.scaling_frames,
                   params=parse_params(args.param), progress=not args.no_progress, ratio=ratio)
    print(format_text(result))
    if args.json is not None:
        write_json(args.json, result)
    return 0
