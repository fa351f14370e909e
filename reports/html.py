"""report.html: one self-contained page (inline CSS, JS and SVG) beside the result's PNG folders."""
from __future__ import annotations

import json
from html import escape
from importlib.resources import files

from .images import css_gradient
from .markdown import HOST_NOTE, LEGEND, undefined_note
from .model import (RATIO_NOTE, _spp, attribution, cell_text, reuse_note, META, PLOTS, SceneTable, device_name, failures,
                    fmt, ratio, scene_tables, skipped, static_runs, timing_rows)
from .svg import TARGET_COLOUR, line_plot, method_colour, timing_chart


def _asset(name: str) -> str:
    return files("reports").joinpath("assets", name).read_text(encoding="utf-8")


def _label(key: str) -> str:
    label, better, unit = META[key]
    arrow = {"high": "↑", "low": "↓", "zero": "→0", "one": "→1", "target": "→ref"}[better]
    tip = {"high": "higher is better", "low": "lower is better", "zero": "closest to 0 is best",
           "one": "closest to 1 is best", "target": "closest to the reference's own value is best"}[better]
    u = f" <span class='muted'>({escape(unit)})</span>" if unit else ""
    return f"<th title='{tip}'>{escape(label)}{u} {arrow}</th>"


def _colours(t: SceneTable) -> dict:
    return {r.method: method_colour(i) for i, r in enumerate(t.rows)}


def summary_table(t: SceneTable) -> str:
    col = _colours(t)
    h = ["<div class='table-wrap'><table class='summary'><thead><tr><th class='m'>method</th>"]
    h += [_label(k) for k in t.columns]
    h.append("</tr></thead><tbody>")
    for r in t.rows:
        sw = f"<span class='swatch' style='background:{col[r.method]}'></span>"
        name = escape(r.method) + (f" <span class='mark'>{escape(r.mark)}</span>" if r.mark else "")
        if r.status != "ok":
            what = "skipped" if r.status == "skipped" else "failed"
            h.append(f"<tr class='{what}'><td class='m'>{sw}{name}</td>"
                     f"<td colspan='{len(t.columns)}' style='text-align:left'>{what}: {escape(r.error or '')}</td></tr>")
            continue
        h.append(f"<tr><td class='m'>{sw}{name}</td>")
        for k in t.columns:
            c = r.cells.get(k)
            if c is not None and c.mean is None and c.bound is not None:
                tip = (f"reference-limited in {c.limited} of {c.limited + c.n} frames: the reference's own noise is "
                       "half the error or more, so only a lower bound is known")
                h.append(f"<td class='limited' title='{escape(tip)}'>{escape(cell_text(c, k))}</td>")
                continue
            if c is None or c.mean is None:
                h.append("<td>–</td>")
                continue
            cls = "best" if c.best else ("ns" if c.not_significant else "")
            tip = f"mean over {c.n} frames; 95% CI [{fmt(c.lo, k)}, {fmt(c.hi, k)}]"
            if c.not_significant:
                tip += "; not significantly different from the best"
            ci = f"<span class='ci'>[{fmt(c.lo, k)}, {fmt(c.hi, k)}]</span>" if c.lo is not None else ""
            h.append(f"<td class='{cls}' title='{escape(tip)}'>{fmt(c.mean, k)}{ci}</td>")
        h.append("</tr>")
    if t.ceiling is not None:
        h.append("<tr class='ceiling'><td class='m' title='PSNR a noise-free output would score against this "
                 "reference: the PSNR between its two independent half-spp renders + 6.02 dB. A method near it is "
                 "limited by reference noise'>reference noise ceiling</td>")
        h += [f"<td>{fmt(t.ceiling, 'psnr')}</td>" if k == "psnr" else "<td></td>" for k in t.columns]
        h.append("</tr>")
    if any(t.targets.get(k) is not None for k in t.columns):
        h.append("<tr class='ceiling'><td class='m' title=\"the reference's own value, its noise (estimated from "
                 "its two independent halves) removed: what a perfect output would score\">reference (target)</td>")
        h += [f"<td>{fmt(t.targets[k], k)}</td>" if t.targets.get(k) is not None else "<td></td>" for k in t.columns]
        h.append("</tr>")
    h.append("</tbody></table></div>")
    note = undefined_note(t, t.columns)
    if note:
        h.append(f"<p class='legend-line'>{escape(note)}</p>")
    h.append(f"<p class='legend-line'>{escape(LEGEND).replace('**Bold**', '<b>Highlighted</b>')} "
             "Brackets: the 95% bootstrap CI of the mean.</p>")
    return "".join(h)


def plots(t: SceneTable, warmup: int) -> str:
    col = _colours(t)
    legend = "".join(f"<span><span class='swatch' style='background:{col[r.method]}'></span>{escape(r.method)}</span>"
                     for r in t.rows if r.method in t.series)
    if t.target_series:
        legend += f"<span><span class='swatch' style='background:{TARGET_COLOUR}'></span>reference (target)</span>"
    still = static_runs(t.static)
    out = [f"<div class='series-legend'>{legend}<span class='muted'>grey band: warm-up frames (not in the summary); "
           f"{'blue band: camera still; ' if still else ''}click a plot to show that frame</span></div>",
           f"<div class='plots' data-plots='{escape(t.dir)}'>"]
    for key, title in PLOTS:
        series = []
        for r in t.rows:
            s = t.series.get(r.method)
            if s and key in s:
                series.append((r.method, col[r.method], s["index"], s[key]))
        if key in t.target_series:
            ts = t.target_series[key]
            series.append(("reference (target)", TARGET_COLOUR, ts["index"], ts["values"]))
        ceiling = t.ceiling if key == "psnr" else None
        out.append(line_plot(title, series, warmup, plot_id=f"plot-{t.dir}-{key}", ceiling=ceiling, still=still))
    out.append("</div>")
    return "".join(out)


def timing(t: SceneTable, results: dict) -> str:
    rows = timing_rows(t)
    r = ratio(t)
    out = [f"<p class='sub'>Stacked per-stage median device time per frame (frames 1.., frame 0 includes program "
           f"builds), black tick: p95 of the total. Device: <b>{escape(device_name(results))}</b>."]
    if r is not None:
        out.append(f" BMFR / SVGF median total: <b>{r:.2f}×</b> (same run, same device; {escape(RATIO_NOTE)}).")
    if any(row["host_timed"] for row in rows):
        out.append(escape(HOST_NOTE))
    out.append("</p>")
    out.append(timing_chart(rows))
    if rows:
        stages = []
        for row in rows:
            stages += [s for s in row["stages"] if s not in stages]
        out.append("<details><summary>Timing table</summary><div class='table-wrap'><table class='summary'><thead><tr>"
                   "<th class='m'>method</th>" + "".join(f"<th>{escape(s)}</th>" for s in stages) +
                   "<th>total median</th><th>total p95</th><th>total max</th><th>upload</th><th>download</th>"
                   "<th>host median</th><th>frame 0</th></tr></thead><tbody>")
        for row in rows:
            out.append(f"<tr><td class='m'>{escape(row['method'])}</td>" +
                       "".join(f"<td>{fmt(row['stages'].get(s), 'time_ms') if s in row['stages'] else '–'}</td>"
                               for s in stages) +
                       f"<td>{fmt(row['total'].get('median'), 'time_ms')}</td><td>{fmt(row['total'].get('p95'), 'time_ms')}</td>"
                       f"<td>{fmt(row['total'].get('max'), 'time_ms')}</td>"
                       f"<td>{fmt(row['upload'].get('median'), 'time_ms')}</td>"
                       f"<td>{fmt(row['download'].get('median'), 'time_ms')}</td>"
                       f"<td>{fmt(row['host'].get('median'), 'time_ms')}</td>"
                       f"<td>{fmt(row['first_frame_ms'], 'time_ms')}</td></tr>")
        out.append("</tbody></table></div><p class='legend-line'>All times in ms; device time is the sum of the "
                   "stage's OpenCL profiling events.</p></details>")
    return "".join(out)


def _scene_info(t: SceneTable) -> str:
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
    return " · ".join(escape(b) for b in bits)


def _attribution(t: SceneTable) -> str:
    a = attribution(t.info.get("settings") or {})
    return f"<p class='sub attribution'>{escape(a)}</p>" if a else ""


def _viewer_data(results: dict, tables: list[SceneTable]) -> dict:
    scenes = []
    for t in tables:
        runs = t.info.get("runs", {})
        methods = []
        ok_names = set()
        for r in t.rows:
            run = runs.get(r.method, {})
            o = run.get("outputs", {})
            ok = r.status == "ok" and run.get("frames_done", 0) == t.info.get("frames")
            if ok:
                ok_names.add(r.method)
            methods.append({"name": r.method, "label": r.method, "ok": ok, "error": r.error,
                            "png": o.get("png"), "flip": o.get("flip"), "relmse": o.get("relmse")})
        if "noisy" not in ok_names:
            methods.append({"name": "input", "label": "input (1 spp)", "ok": True, "png": t.info["inputs"]["noisy"],
                            "flip": None, "relmse": None})
        methods.append({"name": "reference", "label": "reference", "ok": True, "png": t.info["inputs"]["reference"],
                        "flip": None, "relmse": None})
        scenes.append({"dir": t.dir, "name": t.name, "width": t.info["width"], "height": t.info["height"],
                       "frames": t.info["frames"], "warmup": results.get("warmup", 0),
                       "input": t.info["inputs"]["noisy"], "reference": t.info["inputs"]["reference"],
                       "methods": methods})
    return {"scenes": scenes, "scales": results.get("heatmaps", {}), "gradient": css_gradient(), "fps": 12}


def _kv(rows: list[tuple[str, str]]) -> str:
    return "<table class='kv'>" + "".join(f"<tr><th>{escape(k)}</th><td>{v}</td></tr>" for k, v in rows) + "</table>"


def _val(v) -> str:
    if isinstance(v, (dict, list)):
        s = json.dumps(v, indent=1, default=str)
        if len(s) > 120:
            return f"<details><summary class='mono'>{escape(s[:60].replace(chr(10), ' '))}…</summary><pre class='json'>{escape(s)}</pre></details>"
        return f"<code>{escape(json.dumps(v, default=str))}</code>"
    return f"<code>{escape(str(v))}</code>"


def settings(results: dict, tables: list[SceneTable]) -> str:
    env = results.get("environment") or {}
    dev = env.get("device") or {}
    mitsuba = sorted({str((t.info.get("settings") or {}).get("mitsuba", {}).get("version"))
                      for t in tables if isinstance((t.info.get("settings") or {}).get("mitsuba"), dict)} - {"None"})
    rows = [
        ("git commit", f"<code>{escape(env.get('git_commit') or 'unknown')}</code>"
                       + (" <span class='muted'>(uncommitted changes)</span>" if env.get("git_dirty") else "")),
        ("command", f"<code>{escape(results.get('command', ''))}</code>"),
        ("created", escape(results.get("created", ""))),
        ("OpenCL device", escape(f"{dev.get('device', '?')} · {dev.get('type', '')} · {dev.get('compute_units', '?')} compute units")),
        ("OpenCL platform", escape(f"{dev.get('platform', '?')} · {dev.get('platform_version', '?')} · device {dev.get('opencl_version', '?')} · driver {dev.get('driver_version', '?')}")),
        ("PoCL (pocl-binary-distribution)", escape(str(env.get("pocl") or "not installed"))),
        ("Mitsuba", escape(", ".join(mitsuba) if mitsuba else str(env.get("mitsuba") or "?")) +
         (f" <span class='muted'>(installed: {escape(str(env.get('mitsuba')))})</span>" if mitsuba else "")),
        ("pyopencl", escape(str(env.get("pyopencl") or "?"))),
        ("Python, OS", escape(f"{env.get('python', '?')} · {env.get('os', '?')}")),
        ("display transform", escape((results.get("display") or {}).get("text", ""))),
        ("warm-up frames (not in summaries)", escape(str(results.get("warmup")))),
        ("error maps", "FLIP: LDR-FLIP per pixel, magma 0 to 1 · relMSE: (x−y)²/(y²+0.01) mean over RGB, magma on "
                       "log₁₀ from 10⁻⁴ to 1"),
    ]
    out = ["<h3>Run and environment</h3>", _kv(rows), "<h3>Denoiser parameters</h3><div class='params-grid'>"]
    for m in results.get("methods", []):
        d = m.get("describe") or {}
        out.append(f"<div><b>{escape(m['name'])}</b>")
        if d.get("summary"):
            out.append(f" <span class='muted'>{escape(d['summary'])}</span>")
        if d.get("citation"):
            out.append(f"<div class='muted'>{escape(d['citation'])}</div>")
        if m.get("error"):
            out.append(f"<div class='err'>failed to load: {escape(m['error'])}</div>")
        prm = d.get("params") or []
        if prm:
            out.append("<table class='kv'><tr><th>parameter</th><th>value</th><th>default</th><th>meaning</th></tr>")
            values = m.get("params") or {}
            for p in prm:
                v = values.get(p["name"], p.get("default"))
                changed = v != p.get("default")
                src = f" <span class='muted'>[{escape(p['source'])}]</span>" if p.get("source") else ""
                if p.get("tuned_on"):
                    src += f" <b>tuned on {escape(', '.join(p['tuned_on']))}</b>"
                out.append(f"<tr><td><code>{escape(p['name'])}</code></td><td class='{'changed' if changed else ''}'>"
                           f"{_val(v)}</td><td>{_val(p.get('default'))}</td><td>{escape(p.get('doc', ''))}{src}</td></tr>")
            out.append("</table>")
        elif not m.get("error"):
            out.append("<div class='muted'>no parameters</div>")
        out.append("</div>")
    out.append("</div><h3>Scenes and render settings</h3>")
    for t in tables:
        s = t.info.get("settings") or {}
        out.append(f"<details><summary><b>{escape(t.name)}</b> <span class='muted mono'>{escape(t.info.get('sequence', ''))}</span>"
                   f"</summary>{_kv([(k, _val(v)) for k, v in s.items()])}</details>")
    return "".join(out)


def render(results: dict, metrics: dict) -> str:
    tables = scene_tables(results, metrics)
    warmup = int(results.get("warmup", 0))
    env = results.get("environment") or {}
    commit = (env.get("git_commit") or "unknown")[:12]
    nav = "".join(f"<a href='#scene-{escape(t.dir)}'>{escape(t.name)}</a>" for t in tables)
    nav += "<a href='#settings'>Settings</a><a href='report.md'>report.md</a><a href='metrics.csv'>metrics.csv</a>"
    body = [
        "<header class='top'><h1>denoisebench report</h1>"
        f"<div class='meta'>{escape(results.get('created', ''))} · preset <b>{escape(str(results.get('preset') or 'sequences'))}</b>"
        f" · {len(tables)} scene(s) · {len(results.get('methods', []))} method(s) · "
        f"{escape(str(((env.get('device') or {}).get('device')) or 'unknown device'))}"
        f" · commit <code>{escape(commit)}</code></div></header>",
        f"<nav class='toc'>{nav}</nav><main>",
    ]
    fails = failures(results)
    if fails:
        body.append("<section class='card failures'><h2>Failures</h2><ul>" +
                    "".join(f"<li><b>{escape(m)}</b> on {escape(s)}: <span class='err'>{escape(e)}</span></li>"
                            for s, m, e in fails) +
                    "</ul><p class='muted'>The other methods' results are complete; tracebacks are in run.log.</p></section>")
    skips = skipped(results)
    if skips:
        body.append("<section class='card skipped'><h2>Skipped</h2><ul>" +
                    "".join(f"<li><b>{escape(m)}</b>: {escape(why)}</li>" for m, why in skips) +
                    "</ul><p class='muted'>Not installed here; nothing else is affected.</p></section>")
    for t in tables:
        body.append(f"<section class='card scene' id='scene-{escape(t.dir)}'><h2>{escape(t.name)}</h2>"
                    f"<p class='sub'>{_scene_info(t)}</p>{_attribution(t)}")
        note = reuse_note(t)
        if note:
            body.append(f"<p class='sub'>{escape(note)}</p>")
        body.append("<h3>Summary</h3>" + summary_table(t))
        body.append(f"<h3>Images</h3><div class='viewer' id='viewer-{escape(t.dir)}' tabindex='0'></div>")
        body.append("<h3>Per-frame metrics</h3>" + plots(t, warmup))
        body.append("<h3>Timing</h3>" + timing(t, results) + "</section>")
    body.append(f"<section class='card' id='settings'><h2>Settings</h2>{settings(results, tables)}</section>")
    body.append("</main><footer>Generated by denoisebench · self-contained: open from disk, no network needed.</footer>")
    data = json.dumps(_viewer_data(results, tables), separators=(",", ":")).replace("</", "<\\/")
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>denoisebench report · {escape(', '.join(t.name for t in tables))}</title>"
            f"<style>{_asset('report.css')}</style></head><body>" + "".join(body) +
            f"<script type='application/json' id='report-data'>{data}</script>"
            f"<script>{_asset('report.js')}</script></body></html>\n")
