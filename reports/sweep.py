"""sweep.html and sweep.md: every metric and the per-stage device time against each swept parameter.

Read from OUT/sweep.json and each size's ordinary result (results.json, metrics.json);
nothing is recomputed. Quality plots have one line per scene (and size), and per
combination of the method's other swept parameters, with the 95% bootstrap CIs of
the means from metrics.json. Timing plots show the median device ms per stage and in
total, one plot per scene and size, with the other swept parameters at their first value.
The plots are also written as standalone files OUT/plots/*.svg for use elsewhere.
"""
from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from html import escape
from importlib.resources import files
from pathlib import Path

from denoisebench.core.atomic import write_atomic_bytes

from denoisebench.core.errors import InputError
from .model import META, METRICS, TARGETS, device_name, load
from .format import BETTER_TEXT, fmt, fmt_half
from .significance import sort_key
from .schema import read_sweep
from .svg import STAGE_PALETTE, method_colour, param_plot

DASHES = ("", "5,3", "2,2", "8,3,2,3")
QUALITY = tuple(k for k, *_ in METRICS if not k.startswith("time_ms"))


@dataclass
class Line:
    """One scene at one size."""

    label: str
    run_dir: str
    scene_dir: str
    scene: dict
    results: dict
    metrics: dict


def _text(v) -> str:
    if isinstance(v, list):
        return "+".join(map(str, v))
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v:g}" if isinstance(v, float) else str(v)


def load_sweep(out: Path) -> tuple[dict, list[Line], list[str]]:
    """(sweep.json, scene lines, notes on runs that are missing)."""
    out = Path(out)
    doc = read_sweep(out)
    lines, missing = [], []
    several = len(doc.get("runs", [])) > 1
    for run in doc.get("runs", []):
        try:
            results, metrics = load(out / run["dir"])
        except InputError as e:
            missing.append(f"{run['dir']}: {e}")
            continue
        for scene in results.get("scenes", []):
            size = f"{scene.get('width')}×{scene.get('height')}"
            label = f"{scene.get('name', scene['dir'])} {size}" if several else scene.get("name", scene["dir"])
            lines.append(Line(label, run["dir"], scene["dir"], scene, results, metrics))
    return doc, lines, missing


def _point(line: Line, label: str) -> tuple[str, str | None, dict | None]:
    """(status, error, metrics result) of one grid point on one scene line."""
    run = line.scene.get("runs", {}).get(label)
    if run is None:
        return "not run", "not in this run", None
    res = line.metrics.get("results", {}).get(line.scene_dir, {}).get(label)
    return run.get("status", "failed"), run.get("error"), res if run.get("status") == "ok" else None


def _summary(res: dict | None, key: str):
    s = ((res or {}).get("summary") or {}).get(key) or {}
    if s.get("mean") is None:
        return None
    return s.get("mean"), s.get("ci_low"), s.get("ci_high")


def _timing(res: dict | None) -> dict:
    t = (res or {}).get("timing") or {}
    out = {n: (s or {}).get("median") for n, s in (t.get("stages") or {}).items()}
    out["total"] = (t.get("total") or {}).get("median")
    return out


@dataclass
class Figure:
    name: str  # file stem under plots/
    title: str
    svg: str


def _axis_groups(doc: dict):
    """Per axis: (axis, its method's other axes)."""
    axes = doc.get("axes", [])
    for a in axes:
        yield a, [b for b in axes if b["method"] == a["method"] and b["param"] != a["param"]]


def _point_label(doc: dict, method: str, values: dict) -> str | None:
    for p in doc.get("points", []):
        if p["method"] == method and p["values"] == values:
            return p["label"]
    return None


def figures(doc: dict, lines: list[Line]) -> list[tuple[dict, list[Figure], list[Figure]]]:
    """Per axis: (axis, quality figures, timing figures)."""
    out = []
    for axis, others in _axis_groups(doc):
        method, param = axis["method"], axis["param"]
        xt = [_text(v) for v in axis["values"]]
        combos = list(itertools.product(*(o["values"] for o in others))) or [()]
        host = any(((m.get("describe") or {}).get("timed_on") == "host") for ln in lines
                   for m in ln.results.get("methods", []) if m.get("method", m["name"]) == method)

        def labels_for(combo, others=others, method=method, param=param, values=axis["values"]):
            base = {o["param"]: v for o, v in zip(others, combo)}
            return [_point_label(doc, method, _ordered(doc, method, {**base, param: v})) for v in values]

        keys = [k for k in QUALITY if any(_summary(_point(ln, lb)[2], k) is not None
                                          for ln in lines for c in combos for lb in labels_for(c) if lb)]
        quality = []
        for key in keys:
            label, better, unit = META[key]
            series, failed = [], []
            for li, ln in enumerate(lines):
                for ci, combo in enumerate(combos):
                    pts = []
                    for xi, lb in enumerate(labels_for(combo)):
                        status, err, res = _point(ln, lb) if lb else ("not run", None, None)
                        pts.append(_summary(res, key))
                        if status not in ("ok", "skipped") and (xi, f"{ln.label} · {lb}: {err}") not in failed:
                            failed.append((xi, f"{ln.label} · {lb}: {err}"))
                    extra = ", ".join(f"{o['param']}={_text(v)}" for o, v in zip(others, combo))
                    series.append((ln.label + (f" · {extra}" if extra else ""), method_colour(li),
                                   DASHES[ci % len(DASHES)], pts))
            arrow = BETTER_TEXT[better]
            title = f"{label} vs {method}.{param}"
            quality.append(Figure(f"{method}.{param}-{key}", title,
                                  param_plot(f"{title} ({arrow})", f"{method}.{param}", xt, series, failed,
                                             ylabel=f"{label}{' (' + unit + ')' if unit else ''}")))
        timing = []
        first = combos[0]
        held = ", ".join(f"{o['param']}={_text(v)}" for o, v in zip(others, first))
        for ln in lines:
            per_x = [_timing(_point(ln, lb)[2]) if lb else {} for lb in labels_for(first)]
            stages = []
            for t in per_x:
                stages += [s for s in t if s != "total" and s not in stages]
            series = [(s, STAGE_PALETTE[i % len(STAGE_PALETTE)], "", [(t[s], None, None) if t.get(s) is not None else None
                                                                      for t in per_x]) for i, s in enumerate(stages)]
            series.append(("total", "#1d2330", "5,3", [(t["total"], None, None) if t.get("total") is not None else None
                                                        for t in per_x]))
            clock = "host" if host else "device"
            title = f"{clock} ms per stage · {ln.label}" + (f" · {held}" if held else "")
            timing.append(Figure(f"{method}.{param}-time-{_slug(ln.label)}", title,
                                 param_plot(title, f"{method}.{param}", xt, series,
                                            ylabel=f"median {clock} ms per frame")))
        out.append((axis, quality, timing))
    return out


def _ordered(doc: dict, method: str, values: dict) -> dict:
    """values in the order of the method's axes (the order sweep.json's points use)."""
    order = [a["param"] for a in doc.get("axes", []) if a["method"] == method]
    return {k: values[k] for k in order if k in values}


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]+", "-", s).strip("-.") or "x"


def failures(doc: dict, lines: list[Line]) -> list[tuple[str, str, str]]:
    out = []
    for ln in lines:
        for p in doc.get("points", []):
            status, err, _ = _point(ln, p["label"])
            if status not in ("ok",):
                out.append((ln.label, p["label"], f"{status}: {err}" if status != "failed" else str(err)))
    return out


TABLE_KEYS = ("psnr", "ssim", "flip_ldr", "relmse", "tpsnr", "flicker")


def _distance(res: dict, key: str) -> float | None:
    """What `better` compares of a point's summary: smaller is better."""
    s = _summary(res, key)
    if s is None:
        return None
    better = META[key][1]
    if better == "target":
        ref = _summary(res, TARGETS[key])
        return abs(s[0] - ref[0]) if ref is not None else None
    return sort_key(s[0], better)


def table_rows(doc: dict, lines: list[Line]) -> tuple[list[list[str]], set]:
    """One row per (scene line, grid point): the main metrics (mean ± CI half-width) and total time; and
    the (row, column) cells that are the best point of their scene line."""
    keys = TABLE_KEYS
    head = ["scene", "grid point"] + [f"{META[k][0]}{' (' + META[k][2] + ')' if META[k][2] else ''}" for k in keys] + \
           ["time median (ms)"]
    rows, best = [head], set()
    for ln in lines:
        first = len(rows)
        dist: dict[int, list] = {c: [] for c in range(len(keys) + 1)}
        for p in doc.get("points", []):
            status, err, res = _point(ln, p["label"])
            if res is None:
                rows.append([ln.label, p["label"], status] + [""] * len(keys))
                continue
            cells = []
            for c, k in enumerate(keys):
                s = _summary(res, k)
                if s is None:
                    cells.append("–")
                    continue
                half = fmt_half(s[1], s[2], k)
                cells.append(fmt(s[0], k) + (f" ±{half}" if half else ""))
                d = _distance(res, k)
                if d is not None:
                    dist[c].append((d, len(rows)))
            total = _timing(res).get("total")
            if total is not None:
                dist[len(keys)].append((total, len(rows)))
            rows.append([ln.label, p["label"]] + cells + [fmt(total, "time_ms")])
        if len(rows) - first > 1:  # a best point only among several
            for c, ds in dist.items():
                if ds:
                    best.add((min(ds)[1], c + 2))
    return rows, best


def _md_table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    fmt_row = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([fmt_row(rows[0]), sep] + [fmt_row(r) for r in rows[1:]])


def _device(lines: list[Line]) -> str:
    return ", ".join(sorted({device_name(ln.results) for ln in lines})) or "unknown device"


def render_markdown(doc: dict, lines: list[Line], figs, missing: list[str]) -> str:
    out = ["# denoisebench sweep", "", f"Created {doc.get('created', '?')} by `{doc.get('command', '')}`.", "",
           f"- Device: {_device(lines)}",
           "- Grid: " + "; ".join(f"`{a['method']}.{a['param']}` = {', '.join(a['texts'])}" for a in doc["axes"])
           + f" ({len(doc['points'])} point(s) per scene and size)",
           "- Each size's full report, with the image viewer for every grid point: "
           + ", ".join(f"[{r['dir']}/report.html](<{r['dir']}/report.html>)" for r in doc["runs"]), ""]
    fails = failures(doc, lines)
    if missing or fails:
        out += ["## Failed grid points", ""] + [f"- {m}" for m in missing] + \
               [f"- **{p}** on {s}: {e}" for s, p, e in fails] + [""]
    rows, best = table_rows(doc, lines)
    marked = [[f"**{c}**" if (i, j) in best else c for j, c in enumerate(r)] for i, r in enumerate(rows)]
    out += ["## Results", "", "Mean over frames after warm-up ± half-width of its 95% bootstrap CI; **bold**: the "
            "best grid point of its scene line.", "", _md_table(marked), ""]
    for axis, quality, timing in figs:
        out += [f"## {axis['method']}.{axis['param']}", ""]
        out += [f"![{f.title}](<plots/{f.name}.svg>)" for f in quality + timing]
        out.append("")
    return "\n".join(out) + "\n"


def render_html(doc: dict, lines: list[Line], figs, missing: list[str]) -> str:
    css = files(__package__).joinpath("assets", "report.css").read_text(encoding="utf-8")
    body = ["<header class='top'><h1>denoisebench sweep</h1>"
            f"<div class='meta'>{escape(doc.get('created', ''))} · {len(doc['points'])} grid point(s) · "
            f"{len(lines)} scene line(s) · {escape(_device(lines))}</div></header><main>"]
    links = " · ".join(f"<a href='{escape(r['dir'])}/report.html'>{escape(r['dir'])}</a>" for r in doc["runs"])
    body.append("<section class='card'><h2>Grid</h2>"
                f"<p class='sub'><code>{escape(doc.get('command', ''))}</code></p><ul>" +
                "".join(f"<li><code>{escape(a['method'])}.{escape(a['param'])}</code> = {escape(', '.join(a['texts']))}</li>"
                        for a in doc["axes"]) +
                f"</ul><p class='sub'>Full reports with the image viewer for every grid point: {links}.</p>"
                "<p class='sub'>Points: mean over frames after warm-up; bars: 95% bootstrap CI of the mean. Dashed "
                "lines: other values of the method's other swept parameters.</p></section>")
    fails = failures(doc, lines)
    if missing or fails:
        body.append("<section class='card failures'><h2>Failed grid points</h2><ul>" +
                    "".join(f"<li>{escape(m)}</li>" for m in missing) +
                    "".join(f"<li><b>{escape(p)}</b> on {escape(s)}: <span class='err'>{escape(e)}</span></li>"
                            for s, p, e in fails) + "</ul></section>")
    for axis, quality, timing in figs:
        body.append(f"<section class='card' id='axis-{escape(axis['method'])}-{escape(axis['param'])}'>"
                    f"<h2>{escape(axis['method'])}.{escape(axis['param'])}</h2><h3>Quality</h3>"
                    "<div class='plots sweep'>" + "".join(f.svg for f in quality) + "</div><h3>Cost</h3>"
                    "<div class='plots sweep'>" + "".join(f.svg for f in timing) + "</div></section>")
    rows, best = table_rows(doc, lines)
    body.append("<section class='card'><h2>All grid points</h2><div class='table-wrap'><table class='summary'><thead><tr>" +
                "".join(f"<th>{escape(c)}</th>" for c in rows[0]) + "</tr></thead><tbody>" +
                "".join("<tr>" + "".join(f"<td class='m'>{escape(c)}</td>" if j < 2 else
                                         f"<td class='best' title='the best grid point of this scene line'>{escape(c)}</td>"
                                         if (i, j) in best else f"<td>{escape(c)}</td>"
                                         for j, c in enumerate(r)) + "</tr>" for i, r in enumerate(rows) if i) +
                "</tbody></table></div><p class='legend-line'>Highlighted: the best grid point of its scene line "
                "(Flicker: closest to the reference's own).</p></section>")
    body.append("</main><footer>Generated by denoisebench · self-contained: open from disk, no network needed.</footer>")
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'><title>denoisebench sweep</title>"
            f"<style>{css}</style></head><body>" + "".join(body) + "</body></html>\n")


def write_sweep_reports(out: Path) -> tuple[Path, Path]:
    """(Re)write OUT/sweep.html, OUT/sweep.md and OUT/plots/*.svg from the saved results."""
    out = Path(out)
    doc, lines, missing = load_sweep(out)
    figs = figures(doc, lines)
    (out / "plots").mkdir(exist_ok=True)
    for _, quality, timing in figs:
        for f in quality + timing:
            write_atomic_bytes(out / "plots" / f"{f.name}.svg", (f.svg + "\n").encode("utf-8"))
    h, m = out / "sweep.html", out / "sweep.md"
    write_atomic_bytes(h, render_html(doc, lines, figs, missing).encode("utf-8"))
    write_atomic_bytes(m, render_markdown(doc, lines, figs, missing).encode("utf-8"))
    return h, m


def summary_text(out: Path) -> str:
    """The grid's table as text for the terminal (the best point of each scene line marked *)."""
    doc, lines, _ = load_sweep(Path(out))
    rows, best = table_rows(doc, lines)
    marked = [[f"*{c}" if (i, j) in best else c for j, c in enumerate(r)] for i, r in enumerate(rows)]
    widths = [max(len(r[j]) for r in marked) for j in range(len(marked[0]))]
    text = ["  ".join(c.ljust(w) if j < 2 else c.rjust(w) for j, (c, w) in enumerate(zip(r, widths))) for r in marked]
    return "\n".join([text[0], "-" * len(text[0]), *text[1:], "*: the best grid point of its scene line"])
