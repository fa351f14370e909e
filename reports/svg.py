"""Inline SVG charts (no plotting library, no network): per-frame line plots and stacked timing bars."""
from __future__ import annotations

import math
from html import escape

# Colour-blind-safe categorical palette (Okabe & Ito 2008), then greys.
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000", "#999999")
# Tableau 20: enough distinct colours for every stage of the five default methods.
STAGE_PALETTE = ("#4E79A7", "#F28E2B", "#59A14F", "#E15759", "#B6992D", "#499894", "#B07AA1", "#9D7660",
                 "#A0CBE8", "#FFBE7D", "#8CD17D", "#FF9D9A", "#F1CE63", "#86BCB6", "#D4A6C8", "#D7B5A6",
                 "#79706E", "#BAB0AC", "#D37295", "#FABFD2")


TARGET_COLOUR = "#7a7a7a"  # the reference's own series, drawn dashed


def method_colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def _nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return []
    if hi <= lo:
        hi = lo + (abs(lo) * 0.1 or 1.0)
    raw = (hi - lo) / max(n, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    start = math.floor(lo / step) * step
    ticks = []
    v = start
    while v <= hi + step * 1e-9:
        if v >= lo - step * 1e-9:
            ticks.append(round(v, 12))
        v += step
    return ticks


def _tick_label(v: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1000 or a < 1e-3:
        return f"{v:.0e}"
    return f"{v:g}"



def _segments(points, X, Y) -> list[list[str]]:
    """Polyline vertices "x,y" of (x, value) points, split where a value is missing or not finite."""
    segs: list[list[str]] = [[]]
    for x, v in points:
        if v is None or not math.isfinite(v):
            if segs[-1]:
                segs.append([])
            continue
        segs[-1].append(f"{X(x):.1f},{Y(v):.1f}")
    return [s for s in segs if s]

def line_plot(title: str, series: list[tuple[str, str, list[int], list[float | None]]], warmup: int,
              width: int = 420, height: int = 210, plot_id: str = "", ceiling: float | None = None,
              still: list[tuple[int, int]] = (), clipped: set[str] = frozenset()) -> str:
    """One metric over frames; `series` is (label, colour, frame indices, values) per method.

    still: (first, last) frames of each stretch where the camera stood still, shaded.
    clipped: series (the baselines) that do not set the y range: drawn clipped to it, dashed, and named
    in a note when they leave it. Every point carries its value as a tooltip."""
    ml, mr, mt, mb = 48, 10, 24, 28
    pw, ph = width - ml - mr, height - mt - mb
    xs = [i for _, _, idx, _ in series for i in idx]
    ranged = [sr for sr in series if sr[0] not in clipped] or series
    ys = [v for _, _, _, vals in ranged for v in vals if v is not None and math.isfinite(v)]
    out = [f'<svg class="plot" id="{escape(plot_id)}" viewBox="0 0 {width} {height}" width="{width}" height="{height}" '
           f'role="img" aria-label="{escape(title)} per frame">',
           f'<text class="plot-title" x="{ml}" y="15">{escape(title)}</text>']
    if not xs or not ys:
        out.append(f'<text class="plot-empty" x="{width / 2}" y="{height / 2}" text-anchor="middle">no data</text></svg>')
        return "".join(out)
    x0, x1 = min(xs), max(xs)
    if x1 == x0:
        x1 = x0 + 1
    y0, y1 = min(ys), max(ys)
    pad = (y1 - y0) * 0.06 or (abs(y1) * 0.05 or 0.5)
    y0, y1 = y0 - pad, y1 + pad

    def X(i):
        return ml + (i - x0) / (x1 - x0) * pw

    def Y(v):
        return mt + (1 - (v - y0) / (y1 - y0)) * ph

    out.append(f'<g class="plot-area" data-x0="{x0}" data-x1="{x1}" data-left="{ml}" data-width="{pw}">')
    if warmup > x0:
        out.append(f'<rect class="warmup" x="{ml}" y="{mt}" width="{max(0.0, X(min(warmup, x1)) - ml):.1f}" '
                   f'height="{ph}"><title>warm-up frames (left out of the summary)</title></rect>')
    for a, b in still:
        xa, xb = X(max(a, x0)), X(min(b, x1))
        if xb > xa:
            out.append(f'<rect class="still" x="{xa:.1f}" y="{mt}" width="{xb - xa:.1f}" height="{ph}">'
                       f'<title>camera still over frames {a}-{b}</title></rect>')
    for t in _nice_ticks(y0, y1, 4):
        y = Y(t)
        out.append(f'<line class="grid" x1="{ml}" x2="{ml + pw}" y1="{y:.1f}" y2="{y:.1f}"/>'
                   f'<text class="tick" x="{ml - 5}" y="{y + 3.5:.1f}" text-anchor="end">{_tick_label(t)}</text>')
    for t in _nice_ticks(x0, x1, 6):
        if float(t).is_integer():
            x = X(t)
            out.append(f'<text class="tick" x="{x:.1f}" y="{mt + ph + 14}" text-anchor="middle">{int(t)}</text>')
    out.append(f'<text class="axis-label" x="{ml + pw}" y="{height - 2}" text-anchor="end">frame</text>')
    if ceiling is not None and math.isfinite(ceiling):
        if y0 <= ceiling <= y1:
            y = Y(ceiling)
            out.append(f'<line class="ceiling" x1="{ml}" x2="{ml + pw}" y1="{y:.1f}" y2="{y:.1f}">'
                       f'<title>reference noise ceiling {ceiling:.2f}</title></line>')
        else:
            out.append(f'<text class="axis-label" x="{ml + pw}" y="15" text-anchor="end">reference noise ceiling '
                       f'{ceiling:.2f} {"above" if ceiling > y1 else "below"} the plot</text>')
    out.append(f'<clipPath id="{escape(plot_id)}-clip"><rect x="{ml}" y="{mt}" width="{pw}" height="{ph}"/></clipPath>')
    outside = []
    for label, colour, idx, vals in series:
        cut = label in clipped and any(v is not None and math.isfinite(v) and not y0 <= v <= y1 for v in vals)
        if cut:
            outside.append(label)
        g = f'<g class="series-group" data-method="{escape(label)}" clip-path="url(#{escape(plot_id)}-clip)">'
        out.append(g)
        for sg in _segments(zip(idx, vals), X, Y):
            if len(sg) == 1:
                cx, cy = sg[0].split(",")
                out.append(f'<circle cx="{cx}" cy="{cy}" r="2" fill="{colour}"/>')
            else:
                dash = ' stroke-dasharray="5 3"' if colour == TARGET_COLOUR or cut else ""
                out.append(f'<polyline class="series" data-method="{escape(label)}" fill="none" stroke="{colour}" '
                           f'stroke-width="1.6"{dash} points="{" ".join(sg)}"><title>{escape(label)}</title></polyline>')
        for i, v in zip(idx, vals):  # hover targets: the value of each frame
            if v is not None and math.isfinite(v) and y0 <= v <= y1:
                out.append(f'<circle class="pt" cx="{X(i):.1f}" cy="{Y(v):.1f}" r="3.2" fill="{colour}">'
                           f'<title>{escape(label)} · frame {i}: {_fmt_value(v)}</title></circle>')
        out.append("</g>")
    if outside:
        out.append(f'<text class="axis-label clipped-note" x="{ml + 4}" y="{mt + 11}">'
                   f'{escape(", ".join(outside))}: beyond the range (dashed)</text>')
    out.append(f'<line class="cursor" x1="{ml}" x2="{ml}" y1="{mt}" y2="{mt + ph}"/>')
    out.append(f'<rect class="frame" x="{ml}" y="{mt}" width="{pw}" height="{ph}"/></g></svg>')
    return "".join(out)


def timing_chart(rows: list[dict], width: int = 860) -> str:
    """One bar per method as long as its median total device ms per frame, with a tick at the p95 of the
    total. The bar is split into the stages in proportion to their medians (a sum of medians is not the
    median of the sums, so the stages are drawn as shares of the total; their own medians are in the
    tooltips and the timing table)."""
    if not rows:
        return '<p class="muted">No timings were recorded.</p>'
    stages: list[str] = []
    for r in rows:
        stages += [s for s in r["stages"] if s not in stages]
    colours = {s: STAGE_PALETTE[i % len(STAGE_PALETTE)] for i, s in enumerate(stages)}
    ml, mr, bar, gap, mt = 110, 150, 22, 10, 10
    vmax = max([max(r["total"].get("median") or 0.0, r["total"].get("p95") or 0.0) for r in rows] + [1e-9])
    ticks = _nice_ticks(0.0, vmax, 5)
    vmax = max(vmax, ticks[-1] if ticks else vmax)
    pw = width - ml - mr
    h_bars = len(rows) * (bar + gap)
    # legend entries laid out in rows that fit the width
    items = [(s, 24 + 6.5 * len(s)) for s in stages] + [("p95 of the total", 24 + 6.5 * 16)]
    pos, lx, lrow = [], ml, 0
    for name, w in items:
        if lx + w > width - 10 and lx > ml:
            lx, lrow = ml, lrow + 1
        pos.append((name, lx, lrow))
        lx += w
    legend_h = 18 * (lrow + 1)
    height = mt + h_bars + 32 + legend_h

    def X(v):
        return ml + v / vmax * pw

    out = [f'<svg class="timing" viewBox="0 0 {width} {height}" width="{width}" height="{height}" role="img" '
           f'aria-label="per-stage median device time per method">']
    for t in ticks:
        x = X(t)
        out.append(f'<line class="grid" x1="{x:.1f}" x2="{x:.1f}" y1="{mt}" y2="{mt + h_bars}"/>'
                   f'<text class="tick" x="{x:.1f}" y="{mt + h_bars + 14}" text-anchor="middle">{_tick_label(t)}</text>')
    out.append(f'<text class="axis-label" x="{ml + pw}" y="{mt + h_bars + 26}" text-anchor="end">device ms per frame</text>')
    for j, r in enumerate(rows):
        y = mt + j * (bar + gap)
        name = r["method"] + (" (host)" if r.get("host_timed") else "")
        out.append(f'<text class="bar-label" x="{ml - 8}" y="{y + bar / 2 + 4}" text-anchor="end">{escape(name)}</text>')
        p95 = r["total"].get("p95")
        med = r["total"].get("median")
        parts = sum(v or 0.0 for v in r["stages"].values())
        scale = (med / parts) if med and parts > 0 else 1.0
        acc = 0.0
        for s in stages:
            v = r["stages"].get(s)
            if not v:
                continue
            w = v * scale
            out.append(f'<rect x="{X(acc):.2f}" y="{y}" width="{max(0.5, X(acc + w) - X(acc)):.2f}" height="{bar}" '
                       f'fill="{colours[s]}"><title>{escape(r["method"])} · {escape(s)}: median {v:.3f} ms, '
                       f'{100 * v / parts:.0f} % of the stages\' medians</title></rect>')
            acc += w
        if p95 is not None:
            x = X(p95)
            out.append(f'<line class="p95" x1="{x:.1f}" x2="{x:.1f}" y1="{y - 3}" y2="{y + bar + 3}">'
                       f'<title>p95 of the total: {p95:.3f} ms</title></line>')
        label = f"{med:.2f} ms" if med is not None else ""
        if p95 is not None:
            label += f" (p95 {p95:.2f})"
        out.append(f'<text class="bar-value" x="{X(max(acc, p95 or 0.0)) + 6:.1f}" y="{y + bar / 2 + 4}">{label}</text>')
    ly = mt + h_bars + 32
    for name, x, row in pos:
        y = ly + 18 * row
        if name in colours:
            out.append(f'<rect x="{x:.0f}" y="{y}" width="10" height="10" fill="{colours[name]}"/>'
                       f'<text class="legend" x="{x + 14:.0f}" y="{y + 9}">{escape(name)}</text>')
        else:
            out.append(f'<line class="p95" x1="{x + 4:.0f}" x2="{x + 4:.0f}" y1="{y - 1}" y2="{y + 11}"/>'
                       f'<text class="legend" x="{x + 10:.0f}" y="{y + 9}">{escape(name)}</text>')
    out.append("</svg>")
    return "".join(out)


def _fmt_value(v: float) -> str:
    a = abs(v)
    if a != 0 and (a < 1e-2 or a >= 1e4):
        return f"{v:.3e}"
    return f"{v:.4g}"


def param_plot(title: str, xlabel: str, xticks: list[str],
               series: list[tuple[str, str, str, list[tuple[float, float | None, float | None] | None]]],
               failed: list[tuple[int, str]] = (), ylabel: str = "", width: int = 560, height: int | None = None) -> str:
    """A metric against one parameter's values (evenly spaced, in the order given).

    series: (label, colour, dash pattern or "", per x value (mean, CI low, CI high) or None).
    failed: (x index, text) of grid points that failed, drawn as red crosses on the x axis.
    Standalone SVG with inline styles, so it reads the same inside a page and as a file.
    """
    # A title too long for one line (about 7 px a character at 13 px) goes on two, at its " (".
    head, sep, tail = title.partition(" (")
    lines = [title] if len(title) * 7.2 < width - 70 or not sep else [head, "(" + tail]
    ml, mr, mt, mb = 64, 12, 10 + 17 * len(lines), 42
    cols = 2 if len(series) > 5 else 1
    legend_rows = -(-len(series) // cols)
    height = height or (mt + 190 + mb + 15 * legend_rows + 6)
    ph = height - mt - mb - 15 * legend_rows - 6
    pw = width - ml - mr
    font = "font-family:system-ui,-apple-system,'Segoe UI',sans-serif"
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" class="sweep-plot" viewBox="0 0 {width} {height}" width="{width}" '
           f'height="{height}" role="img" aria-label="{escape(title)}" style="{font};background:#fff">',
           *(f'<text x="{ml}" y="{16 + 17 * k}" font-size="13" font-weight="600" fill="#1d2330">{escape(t)}</text>'
             for k, t in enumerate(lines))]
    ys = [v for _, _, _, pts in series for p in pts if p is not None
          for v in (p[0], p[1], p[2]) if v is not None and math.isfinite(v)]
    n = len(xticks)
    if not ys or n == 0:
        out.append(f'<text x="{width / 2}" y="{mt + ph / 2}" text-anchor="middle" font-size="12" fill="#5f6b7a">'
                   f'no data</text></svg>')
        return "".join(out)
    y0, y1 = min(ys), max(ys)
    pad = (y1 - y0) * 0.08 or (abs(y1) * 0.05 or 0.5)
    y0, y1 = y0 - pad, y1 + pad

    def X(i):
        return ml + (pw / 2 if n == 1 else 14 + i * (pw - 28) / (n - 1))

    def Y(v):
        return mt + (1 - (v - y0) / (y1 - y0)) * ph

    for t in _nice_ticks(y0, y1, 4):
        y = Y(t)
        out.append(f'<line x1="{ml}" x2="{ml + pw}" y1="{y:.1f}" y2="{y:.1f}" stroke="#e6e9ee"/>'
                   f'<text x="{ml - 5}" y="{y + 4:.1f}" text-anchor="end" font-size="12" fill="#5f6b7a">'
                   f'{_tick_label(t)}</text>')
    for i, lab in enumerate(xticks):
        out.append(f'<text x="{X(i):.1f}" y="{mt + ph + 16}" text-anchor="middle" font-size="12" fill="#1d2330">'
                   f'{escape(lab)}</text>')
    out.append(f'<text x="{ml + pw / 2}" y="{mt + ph + 33}" text-anchor="middle" font-size="12" fill="#5f6b7a">'
               f'{escape(xlabel)}</text>')
    if ylabel:
        out.append(f'<text x="12" y="{mt + ph / 2}" text-anchor="middle" font-size="11" fill="#5f6b7a" '
                   f'transform="rotate(-90 12 {mt + ph / 2})">{escape(ylabel)}</text>')
    for label, colour, dash, pts in series:
        da = f' stroke-dasharray="{dash}"' if dash else ""
        segs = _segments(((i, None if p is None else p[0]) for i, p in enumerate(pts)), X, Y)
        for sg in segs:
            if len(sg) > 1:
                out.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.6"{da} points="{" ".join(sg)}">'
                           f'<title>{escape(label)}</title></polyline>')
        for i, p in enumerate(pts):
            if p is None or p[0] is None or not math.isfinite(p[0]):
                continue
            x = X(i)
            mean, lo, hi = p
            tip = f"{label} @ {xticks[i]}: {_fmt_value(mean)}"
            if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
                tip += f" (95% CI {_fmt_value(lo)} to {_fmt_value(hi)})"
                out.append(f'<path d="M{x:.1f},{Y(lo):.1f}V{Y(hi):.1f}M{x - 3:.1f},{Y(lo):.1f}h6M{x - 3:.1f},'
                           f'{Y(hi):.1f}h6" stroke="{colour}" stroke-width="1.1" fill="none"/>')
            out.append(f'<circle cx="{x:.1f}" cy="{Y(mean):.1f}" r="2.6" fill="{colour}"><title>{escape(tip)}</title>'
                       f'</circle>')
    for i, why in failed:
        x, y = X(i), mt + ph - 6
        out.append(f'<path d="M{x - 5:.1f},{y - 5:.1f}l10,10M{x - 5:.1f},{y + 5:.1f}l10,-10" stroke="#c0392b" '
                   f'stroke-width="2"><title>failed: {escape(why)}</title></path>')
    out.append(f'<rect x="{ml}" y="{mt}" width="{pw}" height="{ph}" fill="none" stroke="#c9d0d8"/>')
    ly = mt + ph + 44
    for j, (label, colour, dash, _) in enumerate(series):
        y = ly + 15 * (j % legend_rows)
        x = ml + (j // legend_rows) * (pw // cols)
        da = f' stroke-dasharray="{dash}"' if dash else ""
        out.append(f'<line x1="{x}" x2="{x + 22}" y1="{y - 4}" y2="{y - 4}" stroke="{colour}" stroke-width="2"{da}/>'
                   f'<text x="{x + 28}" y="{y}" font-size="10.5" fill="#1d2330">{escape(label)}</text>')
    if failed:
        out.append(f'<text x="{ml + pw}" y="{ly + 15 * max(0, legend_rows - 1)}" text-anchor="end" font-size="10.5" '
                   f'fill="#c0392b">× failed grid point</text>')
    out.append("</svg>")
    return "".join(out)
