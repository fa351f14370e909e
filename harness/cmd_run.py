"""`denoisebench run`: render (or reuse) sequences, run the denoisers, score them, write the reports."""
from __future__ import annotations

import sys
from pathlib import Path

from .defaults import CACHE_HELP, DEFAULT_BLOCK_GRID, DEFAULT_DENOISERS, DEFAULT_RATIO, EXAMPLE_PARAM
from denoisebench.core.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "run",
        help="the end-to-end benchmark: render, denoise, compute metrics, write report.html and report.md",
        description="Render what is missing (cached), run every denoiser over every sequence, write the "
                    "outputs as EXR with PNG previews, compute the metrics and write report.html and report.md.",
    )
    p.add_argument("--denoisers", default=",".join(DEFAULT_DENOISERS),
                   help="comma-separated registry names, run in this order (default: %(default)s)")
    add_options(p, size_help="override the preset's resolution, WxH")
    p.set_defaults(func=main)


def add_options(p, size_help: str) -> None:
    """The options `run` and `sweep` share."""
    p.add_argument("--scenes", help="comma-separated built-in scene names or scene files: Mitsuba .xml, glTF "
                                    ".gltf/.glb, scene spec .toml (default: the preset's default scenes)")
    p.add_argument("--scene-dir", type=Path, metavar="DIR",
                   help="where the classic scenes are (default: $DENOISEBENCH_SCENES, else ../shared/scenes "
                        "beside the repository)")
    p.add_argument("--preset", default="quick", help="render preset: smoke, quick, hd or paper (default: %(default)s)")
    p.add_argument("--param", action="append", default=[], metavar="METHOD.NAME=VALUE",
                   help=f"override a denoiser parameter, e.g. {EXAMPLE_PARAM} (repeatable)")
    p.add_argument("--device", help="OpenCL device: gpu, cpu, platform:device or a name substring")
    p.add_argument("--cache", type=Path, help=CACHE_HELP)
    p.add_argument("--sequence", action="append", default=[], type=Path, metavar="PATH",
                   help="run on an existing sequence directory (rendered or imported); repeatable")
    p.add_argument("--out", type=Path, help="result directory (default: a new timestamped folder under results/)")
    p.add_argument("--force", action="store_true", help="replace an existing result in --out")
    p.add_argument("--frames", type=int, help="override the preset's frame count")
    p.add_argument("--size", help=size_help)
    p.add_argument("--exposure", type=float, default=0.0, help="display exposure in EV for metrics and previews (default 0)")
    p.add_argument("--tonemap", default="clamp", help="display tonemap: clamp, reinhard or aces (default: clamp)")
    p.add_argument("--warmup", type=int, default=5, help="frames excluded from the summaries (default: %(default)s)")
    p.add_argument("--no-reuse", action="store_true",
                   help="recompute every method even when an identical earlier run is stored in the cache")
    p.add_argument("--ratio", default=None, metavar="A/B",
                   help="the report quotes the median device-time ratio of method A over B, both run (default: "
                        f"{'/'.join(DEFAULT_RATIO)} when both run)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--json", type=Path, metavar="FILE",
                   help="also write the summary (every metric, rank and status) as JSON for a CI (docs/FORMAT.md)")
    p.add_argument("--columns", metavar="KEY[,KEY]",
                   help="the summary table's metrics, e.g. psnr,ssim,flip_ldr,time_ms (at most 9; the rest go "
                        "under 'More metrics'; `denoisebench report --columns` changes them later)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--exr", choices=("half", "float"), default="half",
                   help="output EXRs as half floats, zip-compressed (default; metrics are computed on the float32 "
                        "output first), or as float32")
    g.add_argument("--no-exr", action="store_true", help="write no output EXRs: only the PNG previews and the metrics")
    p.add_argument("--emission", choices=("separate", "filter"), default="separate",
                   help="separate: every method takes the emission out before filtering and adds it back "
                        "(default); filter: the emission is filtered with the rest, as the published filters do")
    p.add_argument("--block-grid", default=DEFAULT_BLOCK_GRID, metavar="METHOD",
                   help="the block grid on which blockiness is measured for the methods that work on no blocks of "
                        "their own: that method's, with this run's parameters for it (default: %(default)s); "
                        "none measures it only for methods with blocks")
    p.add_argument("--metrics", metavar="+NAME[,+NAME]",
                   help="switch on optional metrics: +cvvdp (ColorVideoVDP, extra [vdp]; minutes of CPU per sequence)")
    from .cmd_render import add_render_options

    add_render_options(p)


def parse_metrics(text: str | None) -> list[str]:
    if not text:
        return []
    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if not t.startswith("+") or len(t) < 2]
    if bad:
        raise InputError(f"--metrics {text!r}: expected +NAME[,+NAME], e.g. +cvvdp")
    return list(dict.fromkeys(t[1:] for t in items))


def _columns(text: str | None) -> list[str] | None:
    if not text:
        return None
    from denoisebench.reports.model import check_columns

    return check_columns([c.strip() for c in text.split(",") if c.strip()])


def _split(text: str | None) -> list[str] | None:
    return None if text is None else [s for s in (t.strip() for t in text.split(",")) if s]


def config(args, **over):
    """A RunConfig from the shared options (`over` replaces fields, e.g. size)."""
    from denoisebench.renderer.presets import parse_size

    from .bench import parse_ratio
    from .config import RunConfig

    if args.frames is not None and args.frames < 1:
        raise InputError(f"--frames must be at least 1, got {args.frames}")
    fields = dict(
        scenes=_split(args.scenes),
        denoisers=_split(getattr(args, "denoisers", None)) or [],
        preset=args.preset,
        params=list(args.param),
        device=args.device,
        cache=args.cache,
        sequences=list(args.sequence),
        out=args.out,
        force=args.force,
        frames=args.frames,
        size=None if "size" in over or args.size is None else parse_size(args.size, "--size"),
        exposure=args.exposure,
        tonemap=args.tonemap,
        warmup=args.warmup,
        progress=not args.no_progress,
        reuse=not args.no_reuse,
        ref_ceiling=args.ref_ceiling,
        workers=args.workers,
        scheduler=args.scheduler,
        scheduler_timeout=args.scheduler_timeout,
        scene_dir=args.scene_dir,
        metrics=parse_metrics(args.metrics),
        lock_timeout=args.lock_timeout,
        **({"ratio": parse_ratio(args.ratio), "ratio_given": True} if args.ratio is not None else {}),
        emission=args.emission,
        columns=_columns(args.columns),
        exr="none" if args.no_exr else args.exr,
        block_grid=None if args.block_grid.strip().lower() == "none" else args.block_grid.strip(),
    )
    fields.update(over)
    return RunConfig(**fields)


def main(args) -> int:
    import time

    from denoisebench.reports import print_summary
    from denoisebench.reports.model import failures, load

    from .pipeline import execute

    from denoisebench.reports.summary import write_run_summary

    from .outpaths import check_out_file

    if args.json is not None:
        check_out_file(args.json, "--json")  # before the run, not after it
    t0 = time.monotonic()
    out = execute(config(args))
    print_summary(out)
    if args.json is not None:
        write_run_summary(out, args.json)
        print(f"summary: {args.json.resolve()}")
    print(f"report: {(out / 'report.html').resolve()}")
    print(f"markdown: {(out / 'report.md').resolve()} (summaries: metrics.json; per frame: metrics.csv)")
    results = load(out)[0]
    fails = failures(results)
    runs = [r for s in results.get("scenes", []) for r in s.get("runs", {}).values()]
    ok = sum(r.get("status") == "ok" for r in runs)
    print(f"denoisebench: done in {_duration(time.monotonic() - t0)}: {ok} of {len(runs)} method runs succeeded"
          + (f", {len(fails)} failed" if fails else "") + f"; report {(out / 'report.html').resolve()}")
    if fails:
        # A CI pipeline must notice: the report is written, the status says something failed (exit status 1).
        print(f"denoisebench: {len(fails)} method run(s) failed: "
              + "; ".join(f"{m} on {s}" for s, m, _ in fails), file=sys.stderr)
        return 1
    return 0


def _duration(s: float) -> str:
    m, s = divmod(int(round(s)), 60)
    h, m = divmod(m, 60)
    return f"{h} h {m} min" if h else f"{m} min {s} s" if m else f"{s} s"
