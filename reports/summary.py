"""The summary a CI reads: `run --json FILE` and `sweep --json FILE` (docs/FORMAT.md, "Summary JSON").

What the tables show, as data: per scene and method its status, every metric's mean and CI, the
median device time with its p95, outliers, fallbacks, and its rank and difference from the best on
each headline metric. Versioned; a reader checks `format` and `version`."""
from __future__ import annotations

import json
from pathlib import Path

from denoisebench.core.atomic import write_atomic_bytes

from denoisebench.core.errors import InputError
from .model import META, failures, load, overview, scene_tables
from .sweep import load_sweep

FORMAT = "denoisebench-summary"
VERSION = 1
SWEEP_FORMAT = "denoisebench-sweep-summary"


def run_summary(results: dict, metrics: dict) -> dict:
    tables = scene_tables(results, metrics)
    standings = {(o.key, sc): {m: cells[i] for m, cells, _ in o.rows if cells[i] is not None}
                 for o in overview(results, metrics, tables) for i, sc in enumerate(o.scenes)}
    env = results.get("environment") or {}
    scenes = []
    for t in tables:
        runs = {}
        for r in t.rows:
            run = t.info.get("runs", {}).get(r.method, {})
            entry = {"status": r.status, "error": r.error, "reused": r.reused,
                     "fallbacks": run.get("fallbacks") or [], "outlier_frames": r.outlier_frames, "metrics": {}}
            for k, c in r.cells.items():
                m = {"mean": c.mean, "ci_low": c.lo, "ci_high": c.hi, "n": c.n}
                if c.p95 is not None:
                    m = {"median": c.mean, "p95": c.p95, "n": c.n}
                if c.bound is not None:
                    m["bound"] = c.bound
                st = standings.get((k, t.name), {}).get(r.method)
                if st is not None:
                    m.update(rank=st.rank, delta_from_best=st.delta, delta_ci=[st.lo, st.hi], best=st.best, tie=st.tie)
                entry["metrics"][k] = m
            entry["classes"] = r.classes
            runs[r.method] = entry
        scenes.append({"name": t.name, "dir": t.dir, "width": t.info.get("width"), "height": t.info.get("height"),
                       "frames": t.info.get("frames"), "reference_noise_ceiling_db": t.ceiling, "runs": runs})
    return {
        "format": FORMAT, "version": VERSION,
        "created": results.get("created"), "command": results.get("command"),
        "git_commit": env.get("git_commit"), "device": (env.get("device") or {}).get("device"),
        "warmup": results.get("warmup"), "emission": results.get("emission"),
        "metrics": {k: {"label": label, "better": better, "unit": unit} for k, (label, better, unit) in META.items()},
        "scenes": scenes,
        "failed": [{"scene": s, "method": m, "error": e} for s, m, e in failures(results)],
        "exit_status": 1 if failures(results) else 0,
    }


def write_run_summary(out: Path, path: Path) -> dict:
    results, metrics = load(Path(out))
    doc = dict(run_summary(results, metrics), result=str(Path(out).resolve()))
    write_atomic_bytes(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())
    return doc


def write_sweep_summary(out: Path, path: Path) -> dict:
    """Per size run of a sweep, its run summary, with the grid's axes and points."""
    doc, _, missing = load_sweep(Path(out))
    runs = []
    for r in doc.get("runs", []):
        try:
            results, metrics = load(Path(out) / r["dir"])
        except InputError:  # a size that did not finish: listed in `missing`
            continue
        runs.append({"size": r.get("size"), "dir": r["dir"], **run_summary(results, metrics)})
    summary = {"format": SWEEP_FORMAT, "version": VERSION, "command": doc.get("command"), "axes": doc.get("axes"),
               "points": doc.get("points"), "runs": runs, "missing": missing, "result": str(Path(out).resolve())}
    write_atomic_bytes(path, (json.dumps(summary, indent=1, allow_nan=False) + "\n").encode())
    return summary
