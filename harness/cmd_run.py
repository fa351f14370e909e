"""`denoisebench run`: render (or reuse) sequences, run the denoisers, score them, write the reports."""
from __future__ import annotations

import sys

from .options import add_arguments, run_options


def register(sub) -> None:
    p = sub.add_parser(
        "run",
        help="the end-to-end benchmark: render, denoise, compute metrics, write report.html and report.md",
        description="Render what is missing (cached), run every denoiser over every sequence, write the "
                    "outputs as EXR with PNG previews, compute the metrics and write report.html and report.md.",
    )
    add_arguments(p, run_options("run"))
    p.set_defaults(func=main)


def main(args) -> int:
    import time

    from denoisebench.reports import print_summary
    from denoisebench.reports.model import failures, load

    from .options import config
    from .pipeline import execute

    from denoisebench.reports.summary import write_run_summary

    from .outpaths import check_out_file

    if args.json is not None:
        check_out_file(args.json, "--json")  # before the run, not after it
    t0 = time.monotonic()
    out = execute(config(args))  # options.config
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
