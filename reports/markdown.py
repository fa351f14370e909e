"""report.md: the summary and timing tables as GitHub-flavoured Markdown, readable as plain text."""
from __future__ import annotations

import json
import re

from denoisebench.metrics import table

from .model import (
    CLASS_LABELS, META, SceneTable, _spp, class_rows, device_name, failures, overview, ratio, ratio_note,
    ratio_pair, scene_tables, skipped, split_columns, timing_rows,
)
from .notes import attribution, emission_note, outlier_mark, scene_notes
from .format import ARROWS, cell_text, fmt, fmt_half
from .files import missing_outputs

LEGEND = " ".join([
    "Mean over frames after warm-up ± half-width of its 95% moving-block bootstrap CI (frames are resampled in "
    "blocks: consecutive frames are correlated). **Bold**: best in the column. ≈: difference from the best is not "
    "significant (paired 95% block-bootstrap CI of the per-frame difference contains 0). ↑ higher is better, ↓ lower "
    "is better, →1 closest to 1, →ref closest to the reference's own value (the row "
    "\"reference (target)\").",
    *(m.legend for m in table.METRICS if m.legend)])  # each metric's sentence from the one metric table

HOST_NOTE = (" Host-timed methods (not OpenCL) report the host's wall-clock time of their library call as their one "
             "stage: not comparable to device time, and never marked best.")


_FOLD = re.compile(r"\s*[\r\n\u2028\u2029\x0b\x0c]+\s*")
_SPECIAL = re.compile(r"([\\`*_\[\]|~])")


def _fold(s) -> str:
    """Line breaks become spaces: user text cannot start a heading, a list or a new table row."""
    return _FOLD.sub(" ", str(s))


def text(s) -> str:
    """User-given text (scene and method names, errors, paths) made inert in plain text and table cells:
    newlines folded, raw HTML escaped (renderers pass it through), and Markdown's own characters
    (code spans, emphasis, links, table pipes) backslash-escaped."""
    s = _fold(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _SPECIAL.sub(r"\\\1", s)


def code(s) -> str:
    """User-given text as an inline code span: fenced by more backticks than the longest run inside it
    (CommonMark), so no backtick in it can close the span; newlines folded, pipes escaped for tables."""
    s = _fold(s).replace("|", "\\|")
    longest = max((len(m) for m in re.findall(r"`+", s)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if s.startswith("`") or s.endswith("`") or (s.startswith(" ") and s.endswith(" ") and s.strip()) else ""
    return f"{fence}{pad}{s}{pad}{fence}"


def _arrow(key: str) -> str:
    return ARROWS[META[key][1]]


def undefined_note(t: SceneTable, cols: list[str]) -> str | None:
    """Why a column is "–" for every method (e.g. a sequence that cannot be warped)."""
    bits = [f"{META[c][0]}: {text(t.undefined[c])}" for c in cols if c in t.undefined]
    return ("– " + "; ".join(bits) + ".") if bits else None


def _header(key: str) -> str:
    label, _, unit = META[key]
    return f"{label}{' (' + unit + ')' if unit else ''} {_arrow(key)}"


def _table(lines: list[list[str]], align: list[str]) -> str:
    widths = [max(len(r[i]) for r in lines) for i in range(len(lines[0]))]
    def row(cells):
        return "| " + " | ".join(c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(cells, widths, align)) + " |"
    sep = "|" + "|".join((":" + "-" * (w + 1)) if a == "l" else ("-" * (w + 1) + ":") for w, a in zip(widths, align)) + "|"
    return "\n".join([row(lines[0]), sep] + [row(r) for r in lines[1:]])


def summary_table(t: SceneTable, columns: list[str] | None = None) -> str:
    cols = [c for c in (columns or t.columns) if c in t.columns]
    if not cols:
        lines = [["method", "status"]] + [[_name(r), r.status if r.status in ("ok", "skipped") else "failed"]
                                          for r in t.rows]
        return _table(lines, ["l", "l"])
    lines = [["method"] + [_header(c) for c in cols]]
    for r in t.rows:
        if r.status != "ok":
            lines.append([_name(r)] + [r.status if r.status == "skipped" else "failed"] + [""] * (len(cols) - 1))
            continue
        cells = []
        for c in cols:
            cell = r.cells.get(c)
            shown = cell_text(cell, c)
            if shown is None:
                cells.append("–")
                continue
            if cell.mean is None:
                cells.append(shown)
                continue
            txt = shown
            half = fmt_half(cell.lo, cell.hi, c)
            if half:
                txt += f" ±{half}"
            if cell.p95 is not None:
                txt += f" (p95 {fmt(cell.p95, c)})"
            if cell.best:
                txt = f"**{txt}**"
            elif cell.not_significant:
                txt = f"≈ {txt}"
            cells.append(txt)
        warn = [w for w in (outlier_mark(r), "⚠ outputs missing" if r.missing else "") if w]
        lines.append([" ".join([_name(r)] + warn)] + cells)
    if any(t.targets.get(c) is not None for c in cols):
        lines.append(["reference (target)"] + [fmt(t.targets.get(c), c) if t.targets.get(c) is not None else ""
                                              for c in cols])
    if t.ceiling is not None and "psnr" in cols:
        lines.append(["reference noise ceiling"] + [fmt(t.ceiling, "psnr") if c == "psnr" else "" for c in cols])
    table = _table(lines, ["l"] + ["r"] * len(cols))
    note = undefined_note(t, cols)
    return table + ("\n\n" + note if note else "")


def _name(r) -> str:
    return text(f"{r.method} ({r.mark})" if r.mark else r.method)


def class_table(t: SceneTable) -> str | None:
    """Where each method's squared error is: per pixel class, its share of the error and its PSNR."""
    got = class_rows(t)
    if got is None:
        return None
    pixels, rows = got
    head = ["method"] + [f"{CLASS_LABELS[c]} ({100 * pixels[c]:.1f} % of pixels)" for c in pixels]
    lines = [head]
    for m, cl in rows:
        lines.append([text(m)] + [f"{100 * v['error_share']:.1f} % · {fmt(v['psnr'], 'psnr')} dB"
                                  if v["pixels"] else "–" for v in cl.values()])
    return _table(lines, ["l"] + ["r"] * len(pixels)) + "\n\n" + CLASS_LEGEND


CLASS_LEGEND = ("Each cell: the class's share of the method's squared error (display-encoded, as PSNR) and the "
                "PSNR over the class's pixels, frames after warm-up pooled. A pixel is in the first class that "
                "applies: a directly visible emitter, disoccluded (no valid history), a geometric edge (normal "
                "or depth discontinuity), low albedo (a channel below 0.01), else the rest (docs/METRICS.md).")


def standing_text(st, key: str) -> str:
    """A cross-summary cell: the value, its rank and its difference from the best (± half its paired CI)."""
    if st is None:
        return "–"
    txt = fmt(st.value, key)
    if st.best:
        return f"**{txt}** #1"
    rank = f" #{st.rank}" if st.rank is not None else ""
    delta = ""
    if st.delta is not None:
        delta = f" Δ{'+' if st.delta >= 0 else '−'}{fmt(abs(st.delta), key)}"
        half = fmt_half(st.lo, st.hi, key)
        if half:
            delta += f" ±{half}"
    return f"{'≈ ' if st.tie else ''}{txt}{rank}{delta}"


OVERVIEW_LEGEND = ("Per metric, each method in each scene: its value (Time: the median device ms per frame), its rank "
                   "(#1 best, in bold), and Δ its difference from the best (for Flicker, of the distance to the "
                   "reference's own value) ± half the paired 95% block-bootstrap CI of that difference. ≈: not "
                   "significantly different from the best. Baselines are ranked on quality, never on Time or "
                   "Blockiness. Mean rank: over the scenes.")


def overview_tables(results: dict, metrics: dict, tables=None) -> str | None:
    """The cross-scene summary: one table per headline metric, methods x scenes."""
    parts = []
    for o in overview(results, metrics, tables):
        lines = [[_header(o.key)] + [text(s) for s in o.scenes] + ["mean rank"]]
        for m, cells, mean_rank in o.rows:
            lines.append([text(m)] + [standing_text(c, o.key) for c in cells]
                         + [f"{mean_rank:.1f}" if mean_rank is not None else "–"])
        parts.append(_table(lines, ["l"] + ["r"] * (len(o.scenes) + 1)))
    return "\n\n".join(parts) + "\n\n" + OVERVIEW_LEGEND if parts else None


def timing_table(t: SceneTable) -> str:
    rows = timing_rows(t)
    if not rows:
        return "_No timings were recorded._"
    lines = [["method", "total median (ms)", "p95 (ms)", "max (ms)", "upload+download (ms)", "host median (ms)",
              "frame 0 (ms)", "median per stage (ms)", "measured"]]
    for r in rows:
        ud = (r["upload"].get("median") or 0.0) + (r["download"].get("median") or 0.0)
        stages = ", ".join(f"{s} {fmt(v, 'time_ms')}" for s, v in r["stages"].items() if v is not None)
        when = f"{text(r['measured'] or '?')} ({'reused' if r['reused'] else 'this run'})"
        lines.append([text(r["method"]) + (" (host-timed)" if r["host_timed"] else ""), fmt(r["total"].get("median"), "time_ms"), fmt(r["total"].get("p95"), "time_ms"),
                      fmt(r["total"].get("max"), "time_ms"), fmt(ud, "time_ms"), fmt(r["host"].get("median"), "time_ms"),
                      fmt(r["first_frame_ms"], "time_ms"), text(stages) or "–", when])
    return _table(lines, ["l"] + ["r"] * 6 + ["l", "l"])


def _scene_line(t: SceneTable) -> str:
    i = t.info
    s = i.get("settings") or {}
    spp, spp_ref = _spp(s)
    bits = [f"{i.get('width')}×{i.get('height')}", f"{i.get('frames')} frames"]
    if spp is not None:
        bits.append(f"{spp} spp input")
    if spp_ref is not None:
        bits.append(f"{spp_ref} spp reference")
    if t.ceiling is not None:
        bits.append(f"reference halves {t.half_psnr:.2f} dB PSNR apart, so a noise-free output would score"
                    f" {t.ceiling:.2f} dB (the reference noise ceiling)")
    credit = attribution(s)
    return ", ".join(bits) + (f"\n\nScene: {text(credit)}" if credit else "")


def render(results: dict, metrics: dict) -> str:
    env = results.get("environment") or {}
    disp = (results.get("display") or {}).get("text", "")
    commit = env.get("git_commit") or "unknown"
    dirty = " (with uncommitted changes)" if env.get("git_dirty") else ""
    out = [
        "# denoisebench report",
        "",
        f"Created {text(results.get('created', '?'))} by {code(results.get('command', 'denoisebench run'))}.",
        "",
        f"- Device: {text(device_name(results))}",
        f"- Display transform (all LDR metrics and previews): {text(disp)}",
        f"- Warm-up frames excluded from the summaries: {results.get('warmup')}",
        *([f"- {emission_note(results)}"] if emission_note(results) else []),
        "- " + text(f"Mitsuba {env.get('mitsuba') or '?'}, PoCL {env.get('pocl') or '?'}, pyopencl "
                    f"{env.get('pyopencl') or '?'}, Python {env.get('python') or '?'}"),
        f"- Git commit: {code(commit)}{dirty}",
        "",
        "Interactive viewer, per-frame plots and error maps: [report.html](report.html). "
        "Per-frame values: [metrics.csv](metrics.csv), [metrics.json](metrics.json).",
        "",
    ]
    fails = failures(results)
    if fails:
        out += ["## Failures", ""]
        out += [f"- **{text(m)}** on {text(s)}: {text(e)}" for s, m, e in fails]
        out.append("")
    gone = missing_outputs(results)
    if gone:
        out += ["## Missing outputs", ""]
        out += [f"- **{text(m)}** on {text(s)}: {what} (removed from the result folder after the run)"
                for s, m, what in gone]
        out.append("")
    skips = skipped(results)
    if skips:
        out += ["## Skipped", ""] + [f"- **{text(m)}**: {text(why)}" for m, why in skips] + [""]
    tables = scene_tables(results, metrics)
    summary = overview_tables(results, metrics, tables)
    if summary and len(tables) > 1:
        out += ["## Summary across scenes", "", summary, ""]
    for t in tables:
        notes = [x for n in scene_notes(t) for x in (text(n), "")]
        classes = class_table(t)
        main, more = split_columns(t, results.get("columns"))
        out += [f"## {text(t.name)}", "", _scene_line(t), ""] + notes + [summary_table(t, main), "", LEGEND, ""]
        if more:
            out += ["### More metrics", "", summary_table(t, more), ""]
        if classes:
            out += ["### Where the error is", "", classes, ""]
        out += ["### Timing", "",
                f"Median device time per frame and per stage over frames 1.. (frame 0 includes program builds), with the device "
                f"to itself (no metric runs while a method denoises), on {text(device_name(results))}."
                + (HOST_NOTE if any(r.host_timed for r in t.rows) else ""),
                ""]
        out.append(timing_table(t))
        pair = ratio_pair(results)
        r = ratio(t, pair)
        if r is not None:
            published = ratio_note(results)
            note = f"; {text(published)}" if published else ""
            out += ["", f"{text(pair[0])} / {text(pair[1])} median total device time: **{r:.2f}×** (same run, same "
                        f"device{note})."]
        out += ["", "### Previews", ""]
        first = 0
        links = [f"[{k}](<{t.info['inputs'][k]}/{first:04d}.png>)" for k in ("input", "reference")
                 if t.info["inputs"].get(k)]
        for row in t.rows:
            run = t.info["runs"][row.method]
            if row.status == "ok":
                o = run["outputs"]
                exr = f", [EXR](<{o['exr']}/>)" if o.get("exr") else ""
                links.append(f"[{text(row.method)}](<{o['png']}/{first:04d}.png>) ([FLIP](<{o['flip']}/{first:04d}.png>), "
                             f"[relMSE](<{o['relmse']}/{first:04d}.png>){exr})")
        out += ["Frame 0: " + " · ".join(links) + ". Folders hold every frame as `NNNN.png`; the FLIP and relMSE "
                "maps are stored as grey levels (0 to 1 on the scales of report.html, which colours them).", ""]
    out += ["## Denoiser parameters", ""]
    for m in results.get("methods", []):
        d = m.get("describe") or {}
        title = f"**{text(m['name'])}**" + (f": {text(d.get('summary'))}" if d.get("summary") else "")
        if d.get("citation"):
            title += f" ({text(d['citation'])})"
        out.append(f"- {title}")
        if m.get("error"):
            out.append(f"  - failed to load: {text(m['error'])}")
        tuned = {p["name"]: p["tuned_on"] for p in d.get("params") or [] if p.get("tuned_on")}
        for k, v in (m.get("params") or {}).items():
            v = ",".join(map(str, v)) if isinstance(v, list) else v
            mark = f" (default tuned on {text(', '.join(tuned[k]))})" if k in tuned else ""
            out.append(f"  - {code(k)} = {code(v)}{mark}")
    out += ["", "## Scenes and render settings", ""]
    for t in tables:
        s = t.info.get("settings") or {}
        out.append(f"- **{text(t.name)}** ({code(t.info.get('sequence'))})")
        for k, v in s.items():
            if isinstance(v, (dict, list)):
                v = _short_json(v)
            out.append(f"  - {text(k)}: {code(v)}")
    return "\n".join(out) + "\n"


def _short_json(v, limit: int = 160) -> str:
    s = json.dumps(v, separators=(",", ":"), default=str)
    return s if len(s) <= limit else s[: limit - 1] + "…"
