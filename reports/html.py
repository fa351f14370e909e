"""report.html: one self-contained page (inline CSS, JS and SVG) beside the result's PNG folders.

The page is reports/templates/report.html.j2, rendered by Jinja2 with autoescape: this module
only gathers plain values (text, numbers, lists), and the template escapes every one of them.
The JSON the viewer reads is embedded with `tojson`, which writes <, >, & and ' as \\u003c ...
so no scene or method name can end the script element.
"""
from __future__ import annotations

import base64
import json
from importlib.resources import files
from pathlib import Path

import jinja2

from .images import css_gradient, svg_colormap_filter
from .markdown import HOST_NOTE, LEGEND, undefined_note
from .markdown import CLASS_LEGEND, OVERVIEW_LEGEND
from .model import (
    CLASS_LABELS, META, baselines, PLOTS, SceneTable, _spp, class_rows, device_name, failures, overview,
    ratio, ratio_note, ratio_pair, scene_tables, skipped, split_columns, static_runs, timing_rows,
)
from .notes import attribution, emission_note, outlier_mark, scene_notes
from .format import ARROWS, BETTER_TEXT, cell_text, fmt, fmt_half
from .files import missing_outputs
from .svg import TARGET_COLOUR, line_plot, method_colour, timing_chart

_ENV = jinja2.Environment(loader=jinja2.PackageLoader(__package__, "templates"), autoescape=True,
                          undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
_ENV.policies["json.dumps_kwargs"] = {"sort_keys": False, "separators": (",", ":")}


def _asset(name: str) -> str:
    return files(__package__).joinpath("assets", name).read_text(encoding="utf-8")


def _column(key: str) -> dict:
    label, better, unit = META[key]
    return {"key": key, "label": label, "unit": unit,
            "arrow": ARROWS[better], "tip": BETTER_TEXT[better]}


def _cell(t: SceneTable, c, k: str) -> dict | None:
    if c is None:
        return None
    if c.mean is None and c.bound is not None:
        tip = (f"reference-limited in {c.limited} of {c.limited + c.n} frames: the reference's own noise is "
               "half the error or more, so only a lower bound is known")
        return {"empty": False, "cls": "limited", "tip": tip, "text": cell_text(c, k), "ci": ""}
    if c.mean is None:
        return {"empty": True, "tip": t.undefined.get(k, "no value")}
    if c.p95 is not None:
        return {"empty": False, "cls": "best" if c.best else "", "text": fmt(c.mean, k), "ci": f"p95 {fmt(c.p95, k)}",
                "tip": f"median total device time over {c.n} frames (frame 0 left out); 95th percentile "
                       f"{fmt(c.p95, k)}"}
    tip = f"mean over {c.n} frames; 95% CI [{fmt(c.lo, k)}, {fmt(c.hi, k)}]"
    if c.not_significant:
        tip += "; not significantly different from the best"
    return {"empty": False, "cls": "best" if c.best else ("ns" if c.not_significant else ""), "tip": tip,
            "text": fmt(c.mean, k), "ci": f"[{fmt(c.lo, k)}, {fmt(c.hi, k)}]" if c.lo is not None else ""}


def _info_line(t: SceneTable) -> str:
    i = t.info
    s = i.get("settings") or {}
    bits = [f"{i.get('width')}×{i.get('height')}", f"{i.get('frames')} frames"]
    spp, spp_ref = _spp(s)
    if spp is not None:
        bits.append(f"{spp} spp input")
    if spp_ref is not None:
        bits.append(f"{spp_ref} spp reference")
    if t.ceiling is not None:
        bits.append(f"reference halves {t.half_psnr:.2f} dB PSNR apart (noise ceiling {t.ceiling:.2f} dB)")
    return " · ".join(bits)


def _timing(t: SceneTable) -> dict:
    rows = timing_rows(t)
    stages: list[str] = []
    for row in rows:
        stages += [s for s in row["stages"] if s not in stages]
    out = []
    for row in rows:
        cells = [fmt(row["stages"].get(s), "time_ms") if s in row["stages"] else "–" for s in stages]
        cells += [fmt(row["total"].get("median"), "time_ms"), fmt(row["total"].get("p95"), "time_ms"),
                  fmt(row["total"].get("max"), "time_ms"), fmt(row["upload"].get("median"), "time_ms"),
                  fmt(row["download"].get("median"), "time_ms"), fmt(row["host"].get("median"), "time_ms"),
                  fmt(row["first_frame_ms"], "time_ms")]
        when = row["measured"] or "?"
        out.append({"method": row["method"], "cells": cells,
                    "measured": f"{when} (reused)" if row["reused"] else f"{when} (this run)"})
    reused = ", ".join(f"{r['method']} at {r['measured']}" for r in rows if r["reused"])
    return {"stages": stages, "timing_rows": out, "chart": timing_chart(rows), "reused_timings": reused,
            "host_note": HOST_NOTE if any(r["host_timed"] for r in rows) else ""}


def _table(t: SceneTable, cols: list[str], col: dict) -> dict | None:
    """A summary table of the scene over the metric columns `cols` (None without any)."""
    if not cols:
        return None
    rows = [{"method": r.method, "colour": col[r.method], "failed": r.status != "ok", "error": r.error or "",
             "what": "skipped" if r.status == "skipped" else "failed", "mark": r.mark,
             "missing": r.missing, "outliers": outlier_mark(r),
             "cells": [_cell(t, r.cells.get(k), k) for k in cols]} for r in t.rows]
    targets = None
    if any(t.targets.get(k) is not None for k in cols):
        targets = [fmt(t.targets[k], k) if t.targets.get(k) is not None else "" for k in cols]
    return {"columns": [_column(k) for k in cols], "rows": rows, "targets": targets,
            "ceiling": None if t.ceiling is None or "psnr" not in cols else fmt(t.ceiling, "psnr")}


def _scene(t: SceneTable, warmup: int, pair: tuple[str, str] | None, columns=None, base=frozenset(),
           note: str | None = None) -> dict:
    col = {r.method: method_colour(i) for i, r in enumerate(t.rows)}
    main, more = split_columns(t, columns)
    plots = []
    still = static_runs(t.static)
    for key, title in PLOTS:
        series = [(r.method, col[r.method], t.series[r.method]["index"], t.series[r.method][key])
                  for r in t.rows if key in t.series.get(r.method, {})]
        if key in t.target_series:
            ts = t.target_series[key]
            series.append(("reference (target)", TARGET_COLOUR, ts["index"], ts["values"]))
        plots.append(line_plot(title, series, warmup, plot_id=f"plot-{t.dir}-{key}",
                               ceiling=t.ceiling if key == "psnr" else None, still=still, clipped=base))
    legend = [(r.method, col[r.method]) for r in t.rows if r.method in t.series]
    if t.target_series:
        legend.append(("reference (target)", TARGET_COLOUR))
    r = ratio(t, pair)
    return {"name": t.name, "dir": t.dir, "info_line": _info_line(t), "notes": scene_notes(t),
            "classes": _classes(t, col),
            "attribution": attribution(t.info.get("settings") or {}),
            "main": _table(t, main, col) or _table(t, t.columns, col) or {"columns": [], "rows": [], "targets": None,
                                                                            "ceiling": None},
            "more": _table(t, more, col),
            "undefined": undefined_note(t, t.columns), "still": bool(still),
            "legend": legend, "plots": plots,
            "ratio": None if r is None else f"{r:.2f}", "ratio_pair": pair,
            "ratio_note": note, **_timing(t),
            "sequence": t.info.get("sequence", ""),
            "settings": [(k, _value(v)) for k, v in (t.info.get("settings") or {}).items()]}


CLASS_COLOURS = {"emitter": "#f2b701", "disoccluded": "#e45756", "edge": "#4c78a8", "low_albedo": "#54a24b",
                 "rest": "#bab0ac"}


def _classes(t: SceneTable, col: dict) -> dict | None:
    """One stacked bar per method: each class's share of its squared error (metrics/classes.py)."""
    got = class_rows(t)
    if got is None:
        return None
    pixels, rows = got
    legend = [{"label": CLASS_LABELS[c], "colour": CLASS_COLOURS[c], "pixels": f"{100 * p:.1f} %"}
              for c, p in pixels.items()]
    bars = []
    for m, cl in rows:
        segs = [{"colour": CLASS_COLOURS[c], "width": round(100 * v["error_share"], 2),
                 "tip": f"{CLASS_LABELS[c]}: {100 * v['error_share']:.1f} % of the error, "
                        f"{100 * v['pixel_share']:.1f} % of the pixels, PSNR {fmt(v['psnr'], 'psnr')} dB"}
                for c, v in cl.items() if v["error_share"] > 0]
        bars.append({"method": m, "colour": col.get(m, "#888"), "segments": segs,
                     "worst": max(cl, key=lambda c: cl[c]["error_share"])})
    return {"legend": legend, "bars": bars, "note": CLASS_LEGEND,
            "worst_label": {c: CLASS_LABELS[c] for c in CLASS_LABELS}}


def _viewer_data(results: dict, tables: list[SceneTable]) -> dict:
    base = baselines(results)
    scenes = []
    for t in tables:
        runs = t.info.get("runs", {})
        methods = []
        for r in t.rows:
            run = runs.get(r.method, {})
            o = run.get("outputs", {})
            ok = r.status == "ok" and run.get("frames_done", 0) == t.info.get("frames") and not r.missing
            error = r.error if r.status != "ok" else (f"outputs missing: {r.missing}" if r.missing else None)
            methods.append({"name": r.method, "label": r.method, "ok": ok, "error": error, "baseline": r.method in base,
                            "png": o.get("png"), "flip": o.get("flip"), "relmse": o.get("relmse")})
        methods.append({"name": "input", "label": "input (1 spp)", "ok": True, "png": t.info["inputs"].get("input"),
                        "flip": None, "relmse": None, "baseline": True})
        methods.append({"name": "reference", "label": "reference", "ok": True, "png": t.info["inputs"].get("reference"),
                        "flip": None, "relmse": None, "baseline": True})
        scenes.append({"dir": t.dir, "name": t.name, "width": t.info["width"], "height": t.info["height"],
                       "frames": t.info["frames"], "warmup": results.get("warmup", 0),
                       "input": t.info["inputs"].get("input"), "reference": t.info["inputs"].get("reference"),
                       "methods": methods})
    return {"scenes": scenes, "scales": results.get("heatmaps", {}), "gradient": css_gradient(), "fps": 12}


def _value(v) -> dict:
    if isinstance(v, (dict, list)):
        s = json.dumps(v, indent=1, default=str)
        if len(s) > 120:
            return {"long": True, "short": s[:60].replace("\n", " "), "text": s}
        return {"long": False, "text": json.dumps(v, default=str)}
    return {"long": False, "text": str(v)}


def _env_rows(results: dict, tables: list[SceneTable]) -> list:
    env = results.get("environment") or {}
    dev = env.get("device") or {}
    mitsuba = sorted({str((t.info.get("settings") or {}).get("mitsuba", {}).get("version"))
                      for t in tables if isinstance((t.info.get("settings") or {}).get("mitsuba"), dict)} - {"None"})

    def row(k, text="", code=None, muted=None):
        return (k, {"text": text, "code": code, "muted": muted})

    return [
        row("git commit", code=env.get("git_commit") or "unknown",
            muted="(uncommitted changes)" if env.get("git_dirty") else None),
        row("command", code=results.get("command", "")),
        row("created", results.get("created", "")),
        row("OpenCL device", f"{dev.get('device', '?')} · {dev.get('type', '')} · {dev.get('compute_units', '?')} "
                             "compute units"),
        row("OpenCL platform", f"{dev.get('platform', '?')} · {dev.get('platform_version', '?')} · device "
                               f"{dev.get('opencl_version', '?')} · driver {dev.get('driver_version', '?')}"),
        row("PoCL (pocl-binary-distribution)", str(env.get("pocl") or "not installed")),
        row("Mitsuba", ", ".join(mitsuba) if mitsuba else str(env.get("mitsuba") or "?"),
            muted=f"(installed: {env.get('mitsuba')})" if mitsuba else None),
        row("pyopencl", str(env.get("pyopencl") or "?")),
        row("Python, OS", f"{env.get('python', '?')} · {env.get('os', '?')}"),
        row("display transform", (results.get("display") or {}).get("text", "")),
        row("warm-up frames (not in summaries)", str(results.get("warmup"))),
        row("emission", emission_note(results) or "filtered with the rest (results from before the option)"),
        row("error maps", "FLIP: LDR-FLIP per pixel, magma 0 to 1 · relMSE: (x−y)²/(y²+0.01) mean over RGB, magma on "
                          "log₁₀ from 10⁻⁴ to 1"),
    ]


def _methods(results: dict) -> list[dict]:
    out = []
    for m in results.get("methods", []):
        d = m.get("describe") or {}
        values = m.get("params") or {}
        params = []
        for p in d.get("params") or []:
            v = values.get(p["name"], p.get("default"))
            params.append({"name": p["name"], "value": _value(v), "default": _value(p.get("default")),
                           "changed": v != p.get("default"), "doc": p.get("doc", ""), "source": p.get("source"),
                           "tuned_on": ", ".join(p.get("tuned_on") or [])})
        out.append({"name": m["name"], "summary": d.get("summary"), "citation": d.get("citation"),
                    "error": m.get("error"), "params": params})
    return out


def _overview(results: dict, metrics: dict, tables: list) -> list[dict]:
    out = []
    for o in overview(results, metrics, tables):
        rows = []
        for m, cells, mean_rank in o.rows:
            cs = []
            for st in cells:
                if st is None:
                    cs.append(None)
                    continue
                delta = ""
                if st.delta is not None and not st.best:
                    delta = f"Δ {'+' if st.delta >= 0 else '−'}{fmt(abs(st.delta), o.key)}"
                    half = fmt_half(st.lo, st.hi, o.key)
                    delta += f" ±{half}" if half else ""
                ci = "" if st.lo is None else f"; paired 95% CI of the difference [{fmt(st.lo, o.key)}, {fmt(st.hi, o.key)}]"
                cs.append({"text": fmt(st.value, o.key), "rank": "" if st.rank is None else f"#{st.rank}",
                           "delta": delta, "cls": "best" if st.best else ("ns" if st.tie else ""),
                           "tip": ("best" if st.best else "not significantly different from the best" if st.tie
                                   else "rank " + (str(st.rank) if st.rank else "–")) + ci})
            rows.append({"method": m, "cells": cs, "mean_rank": "–" if mean_rank is None else f"{mean_rank:.1f}"})
        out.append({"column": _column(o.key), "scenes": o.scenes, "rows": rows})
    return out


EMBED_FRAMES = 3  # report --embed: frames per scene the self-contained page carries, evenly over the scored ones


def embed_images(out: Path, data: dict, frames: int = EMBED_FRAMES) -> dict:
    """`data` (the viewer's) for a self-contained page: per scene `frames` frames evenly spread over those
    after warm-up, and every preview and map of them as a data: URI, so the page needs no other file."""
    images = {}
    for sc in data["scenes"]:
        first = min(int(sc["warmup"]), sc["frames"] - 1)
        n = max(1, min(int(frames), sc["frames"] - first))
        picks = sorted({first + round(k * (sc["frames"] - 1 - first) / max(1, n - 1)) for k in range(n)})
        sc["frame_list"] = picks
        for m in sc["methods"]:
            if not m.get("ok"):
                continue
            for kind in ("png", "flip", "relmse"):
                if not m.get(kind):
                    continue
                for i in picks:
                    rel = f"{m[kind]}/{i:04d}.png"
                    f = Path(out) / rel
                    if f.is_file():
                        images[rel] = "data:image/png;base64," + base64.b64encode(f.read_bytes()).decode("ascii")
    return dict(data, images=images)


def render(results: dict, metrics: dict, embed: tuple[Path, int] | None = None) -> str:
    """report.html; embed: (result folder, frames per scene) for a self-contained page (report --embed)."""
    tables = scene_tables(results, metrics)
    warmup = int(results.get("warmup", 0))
    env = results.get("environment") or {}
    before, _, after = LEGEND.partition("**Bold**")
    return _ENV.get_template("report.html.j2").render(
        scene_names=", ".join(t.name for t in tables),
        css=_asset("report.css"), js=_asset("report.js"),
        created=results.get("created", ""), preset=str(results.get("preset") or "sequences"),
        n_methods=len(results.get("methods", [])),
        device_short=str(((env.get("device") or {}).get("device")) or "unknown device"),
        device=device_name(results), commit=(env.get("git_commit") or "unknown")[:12],
        failures=failures(results), missing=missing_outputs(results), skipped=skipped(results),
        emission=emission_note(results),
        overview=_overview(results, metrics, tables) if len(tables) > 1 else [], overview_legend=OVERVIEW_LEGEND,
        tables=[_scene(t, warmup, ratio_pair(results), results.get("columns"), baselines(results), ratio_note(results))
                for t in tables],
        legend_before=before, legend_after=after,
        env_rows=_env_rows(results, tables), methods=_methods(results), magma_filter=svg_colormap_filter("magma"),
        data=_viewer_data(results, tables) if embed is None else embed_images(embed[0], _viewer_data(results, tables),
                                                                               embed[1]),
        embedded=embed is not None)
