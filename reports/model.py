"""What both reports show, computed once from results.json and metrics.json.

Nothing here recomputes a metric: the means, confidence intervals and per-frame
series come from metrics.json. The only statistic computed here is whether a
method's difference from the best one in a column is significant: a paired 95%
moving-block bootstrap CI (metrics.stats.bootstrap_ci) of the per-frame differences
(of the distances to the target, for Flicker), after warm-up; when that interval
contains 0 the difference is not significant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from denoisebench.metrics import table
from denoisebench.metrics.io import read_metrics

from denoisebench.core.errors import InputError
from .schema import read_results
from .significance import TARGETS, _best_index, _not_significant, paired_difference, sort_key

# The report columns, from the one metric table (metrics/table.py): (key, label, better, unit).
METRICS = tuple((m.key, m.label, m.better, m.unit) for m in table.METRICS if m.label)
# better == "target": closest to the reference's own value of TARGETS[key] (per frame).

# The per-scene summary's columns (with the method, at most 10: it fits a page); the others go in a
# "more metrics" table. `run --columns` / `report --columns` choose others.
COMPACT = ("psnr", "psnr_corrected", "ssim", "flip_ldr", "relmse", "tpsnr_warped", "flicker", "blockiness", "time_ms")
MAX_COLUMNS = 9


def split_columns(t: "SceneTable", chosen=None) -> tuple[list[str], list[str]]:
    """(main, more): the scene's metric columns in the summary table and in the "more metrics" one."""
    want = list(chosen) if chosen else list(COMPACT)
    main = [c for c in want if c in t.columns][:MAX_COLUMNS]
    return main, [c for c in t.columns if c not in main]


def check_columns(chosen) -> list[str]:
    """--columns: known metric keys, at most MAX_COLUMNS of them."""
    bad = [c for c in chosen if c not in META]
    if bad:
        raise InputError(f"--columns: unknown metric {bad[0]!r}; known: {', '.join(META)}")
    if len(chosen) > MAX_COLUMNS:
        raise InputError(f"--columns: at most {MAX_COLUMNS} metrics fit the table, got {len(chosen)}")
    return list(dict.fromkeys(chosen))
# The per-frame plots.
PLOTS = tuple((m.key, m.plot) for m in table.METRICS if m.plot)

META = {k: (label, better, unit) for k, label, better, unit in METRICS}
# Not ranked: the reference's noise is common to every method, so the ranking (and every paired
# difference) is PSNR's; and reference-limited cells are bounds, which cannot be ranked.
UNRANKED = tuple(m.key for m in table.METRICS if m.label and not m.ranked)


def load(out: Path) -> tuple[dict, dict]:
    """(results.json, metrics.json) of a result directory."""
    results = read_results(out)
    metrics = read_metrics(Path(out))
    return results, metrics


@dataclass
class Cell:
    mean: float | None
    lo: float | None
    hi: float | None
    n: int
    best: bool = False
    not_significant: bool = False  # within the CI of the best (paired difference CI contains 0)
    bound: float | None = None  # reference-limited (psnr_corrected): a lower bound instead of a mean
    limited: int = 0  # frames that were reference-limited
    p95: float | None = None  # Time: `mean` holds the median total per frame, this its 95th percentile


@dataclass
class Row:
    method: str
    status: str
    error: str | None
    cells: dict = field(default_factory=dict)
    mark: str = ""  # e.g. "offline, single-frame, host-timed" (display text only)
    host_timed: bool = False  # Denoiser.timed_on == "host": its time is not an OpenCL device time
    measured: str | None = None  # when its numbers were measured (an earlier run's time when reused)
    reused: bool = False
    missing: str | None = None  # outputs deleted from the result folder since the run, described
    outlier_frames: int = 0  # frames with an output pixel non-finite, negative or far above the reference
    classes: dict | None = None  # error by pixel class (metrics/classes.py): class -> shares and PSNR


@dataclass
class SceneTable:
    name: str
    dir: str
    info: dict
    rows: list
    columns: list  # metric keys present
    half_psnr: float | None  # PSNR between the reference's two independent halves
    timing: dict  # method -> metrics timing summary
    series: dict  # method -> {"index": [...], metric: [...]}
    targets: dict = field(default_factory=dict)  # metric -> reference's mean value (TARGETS)
    target_series: dict = field(default_factory=dict)  # metric -> {"index": [...], "values": [...]}
    static: dict = field(default_factory=dict)  # frame index -> camera still since the previous frame
    undefined: dict = field(default_factory=dict)  # metric -> why it is "–" for every method
    flip_hdr_every: int = 1  # HDR-FLIP was computed on every k-th frame (metrics/sequence.py)

    @property
    def ceiling(self) -> float | None:
        """PSNR a noise-free output would score against this reference.

        Each half has twice the full reference's noise variance, so the halves differ by four
        times the full reference's noise power: the ceiling is the half-vs-half PSNR + 6.02 dB.
        """
        return None if self.half_psnr is None else self.half_psnr + 10.0 * math.log10(4.0)


def method_marks(results: dict) -> dict[str, str]:
    """Per method, the words reports print beside it (e.g. "offline, single-frame, host-timed")."""
    out = {}
    for m in results.get("methods", []):
        marks = (m.get("describe") or {}).get("marks") or []
        if marks:
            out[m["name"]] = ", ".join(marks)
    return out


# No best for a baseline here: doing nothing is fastest and draws no block seams.
NO_BEST_FOR_BASELINES = ("time_ms", "blockiness")


def baselines(results: dict) -> set[str]:
    """Methods that declare themselves baselines (Denoiser.baseline: the input, temporal reuse alone)."""
    return {m["name"] for m in results.get("methods", []) if (m.get("describe") or {}).get("baseline")}


def host_timed(results: dict) -> set[str]:
    """Methods timed by the host clock: their times are not OpenCL device times."""
    return {m["name"] for m in results.get("methods", []) if (m.get("describe") or {}).get("timed_on") == "host"}


def scene_tables(results: dict, metrics: dict) -> list[SceneTable]:
    mres = metrics.get("results", {})
    warmup = int(results.get("warmup", 5))
    host = host_timed(results)
    base = baselines(results)
    marks = method_marks(results)
    tables = []
    for scene in results.get("scenes", []):
        sdir = scene["dir"]
        per_method = mres.get(sdir, {})
        rows = []
        cols = [k for k, *_ in METRICS if any(k in (per_method.get(m, {}).get("summary") or {}) for m in per_method)]
        for method, run in scene.get("runs", {}).items():
            reused = run.get("reused") or {}
            row = Row(method, run.get("status", "failed"), run.get("error"),
                      measured=reused.get("measured") or results.get("created"), reused=bool(reused),
                      missing=run.get("missing_outputs"), mark=marks.get(method, ""), host_timed=method in host)
            res = per_method.get(method)
            if res is not None:
                row.outlier_frames = int(res.get("outlier_frames") or 0)
                row.classes = res.get("classes")
            if res is not None and row.status == "ok":
                for k in cols:
                    s = res.get("summary", {}).get(k) or {}
                    row.cells[k] = Cell(s.get("mean"), s.get("ci_low"), s.get("ci_high"), int(s.get("n") or 0),
                                        bound=s.get("bound"), limited=int(s.get("limited") or 0))
                total = (res.get("timing") or {}).get("total") or {}
                if "time_ms" in row.cells and total.get("median") is not None:
                    # Time is the median total per frame with its p95, as in the chart and bench.
                    row.cells["time_ms"] = Cell(total["median"], None, None, int(total.get("n") or 0),
                                                p95=total.get("p95"))
            rows.append(row)
        targets, target_series, static, undefined = _reference_side(per_method, warmup)
        for k in cols:
            if k in UNRANKED:
                continue
            better = META[k][1]
            # Host wall-clock and device time are different measures: no best across them.
            vals = [(i, r.cells[k].mean) for i, r in enumerate(rows) if k in r.cells and r.cells[k].mean is not None
                    and not (k.startswith("time_ms") and r.method in host)
                    and not (k in NO_BEST_FOR_BASELINES and r.method in base)]
            if better == "target":
                if targets.get(k) is None:
                    continue
                vals = [(i, abs(v - targets[k])) for i, v in vals]
            b = _best_index(vals, better)
            if b is None:
                continue
            rows[b].cells[k].best = True
            best_res = per_method[rows[b].method]
            eligible = {i for i, _ in vals} if k != "time_ms" else set()  # Time: medians, no paired test
            for i, r in enumerate(rows):
                if i != b and i in eligible:
                    r.cells[k].not_significant = _not_significant(best_res, per_method[r.method], k, warmup, better)
        timing = {m: r.get("timing") for m, r in per_method.items() if r.get("timing")}
        series = {m: {"index": r.get("index", []), **r.get("frames", {})} for m, r in per_method.items()}
        half_psnr = (scene.get("reference_noise_psnr") or {}).get("mean")
        every = max([int(r.get("flip_hdr_every") or 1) for r in per_method.values()] or [1])
        tables.append(SceneTable(scene.get("name", sdir), sdir, scene, rows, cols, half_psnr, timing, series,
                                 targets, target_series, static, undefined, every))
    return tables


def _reference_side(per_method: dict, warmup: int) -> tuple[dict, dict, dict, dict]:
    """What does not depend on the method, from the first result that has it: the reference's
    own values of the target metrics (mean after warm-up, and per frame), the frames where the
    camera stood still, and why metrics are undefined."""
    targets, target_series, static, undefined = {}, {}, {}, {}
    for res in per_method.values():
        idx = res.get("index", [])
        for key, tkey in TARGETS.items():
            vals = res.get("frames", {}).get(tkey)
            if key in targets or not vals or all(v is None for v in vals):
                continue
            kept = [v for i, v in zip(idx, vals) if i >= warmup and v is not None]
            targets[key] = sum(kept) / len(kept) if kept else None
            target_series[key] = {"index": list(idx), "values": list(vals)}
        if not static and res.get("static"):
            static = {i: bool(s) for i, s in zip(idx, res["static"]) if s is not None}
        for k, why in (res.get("undefined") or {}).items():
            undefined.setdefault(k, why)
    return targets, target_series, static, undefined


def static_runs(static: dict) -> list[tuple[int, int]]:
    """(first, last) frame of each stretch where the camera stood still: frame i is in one when it
    or the next frame was taken from the same camera as its neighbour."""
    still = sorted(i for i, s in static.items() if s)
    runs: list[list[int]] = []
    for i in still:
        if runs and i - 1 <= runs[-1][1]:
            runs[-1][1] = i
        else:
            runs.append([i - 1, i])
    return [(a, b) for a, b in runs]


def timing_rows(table: SceneTable) -> list[dict]:
    """Per method: stage medians in run order, total median/p95/max, first frame, host."""
    out = []
    for row in table.rows:
        t = table.timing.get(row.method)
        if not t:
            continue
        stages = {n: (s or {}).get("median") for n, s in (t.get("stages") or {}).items()}
        first = t.get("first_frame") or {}
        out.append({
            "method": row.method,
            "host_timed": row.host_timed,
            "measured": row.measured,
            "reused": row.reused,
            "stages": stages,
            "total": t.get("total") or {},
            "host": t.get("host") or {},
            "upload": t.get("upload") or {},
            "download": t.get("download") or {},
            "first_frame_ms": first.get("device_ms"),
            "frames": t.get("frames"),
        })
    return out


def ratio_pair(results: dict) -> tuple[str, str] | None:
    """The (A, B) pair whose device-time ratio the report quotes (results.json `ratio`), if any."""
    pair = results.get("ratio")
    return (str(pair[0]), str(pair[1])) if isinstance(pair, (list, tuple)) and len(pair) == 2 else None


def ratio_note(results: dict) -> str | None:
    """What A's paper published about the pair's ratio (results.json `ratio_published`), if anything."""
    pub = results.get("ratio_published")
    return str(pub["note"]) if isinstance(pub, dict) and pub.get("note") else None


def ratio(table: SceneTable, pair: tuple[str, str] | None) -> float | None:
    """Median total device time of pair[0] over that of pair[1]; None unless both were measured in the same run.

    A timing reused from an earlier run saw another moment's load: a ratio across runs would mix them.
    """
    if pair is None:
        return None
    a, b = pair
    ta = ((table.timing.get(a) or {}).get("total") or {}).get("median")
    tb = ((table.timing.get(b) or {}).get("total") or {}).get("median")
    if ta is None or not tb:
        return None
    when = {r.method: r.measured for r in table.rows}
    if when.get(a) is None or when.get(a) != when.get(b):
        return None
    return ta / tb


def device_name(results: dict) -> str:
    dev = (results.get("environment") or {}).get("device") or {}
    name = dev.get("device") or "unknown device"
    extra = ", ".join(v for v in (dev.get("platform_version"),) if v)
    return f"{name} ({extra})" if extra else name


def skipped(results: dict) -> list[tuple[str, str]]:
    """(method, reason) for methods that could not run on this installation (e.g. a missing extra)."""
    out = [(m["name"], m["skipped"]) for m in results.get("methods", []) if m.get("skipped")]
    return out + [(f"metric {k}", why) for k, why in (results.get("skipped_metrics") or {}).items()]


def failures(results: dict) -> list[tuple[str, str, str]]:
    out = []
    for scene in results.get("scenes", []):
        for m, run in scene.get("runs", {}).items():
            if run.get("status") not in ("ok", "skipped"):
                out.append((scene.get("name", scene["dir"]), m, run.get("error") or "unknown error"))
    for m in results.get("methods", []):
        if m.get("error") and not any(f[1] == m["name"] for f in out):
            out.append(("all", m["name"], m["error"]))
    out += [("all", "a metric", e) for e in results.get("metric_errors", [])]
    return out


def _spp(settings: dict) -> tuple:
    """(input spp, reference spp) from a manifest's "spp" entry (a dict or a number)."""
    spp = settings.get("spp")
    if isinstance(spp, dict):
        return spp.get("frame"), spp.get("reference")
    return spp, settings.get("spp_ref")


CLASS_LABELS = {"emitter": "emitters", "disoccluded": "disoccluded", "edge": "edges", "low_albedo": "low albedo",
                "rest": "rest"}


def class_rows(t: SceneTable) -> tuple[dict, list[tuple[str, dict]]] | None:
    """Pixel share per class (the same for every method) and, per method with the split, its classes;
    None when no method has one."""
    rows = [(r.method, r.classes) for r in t.rows if r.status == "ok" and r.classes]
    if not rows:
        return None
    return {c: v["pixel_share"] for c, v in rows[0][1].items()}, rows


# The cross-scene summary's metrics, in its order.
HEADLINE = ("psnr", "ssim", "flip_ldr", "tpsnr_warped", "flicker", "time_ms")


@dataclass
class Standing:
    """One method on one metric of one scene, against the best there."""

    value: float
    rank: int | None  # 1 = best; None where the method is not ranked (a baseline on Time)
    delta: float | None  # its difference from the best (value, or distance to the target), 0 for the best
    lo: float | None  # the paired 95% CI of that difference (None for Time: medians, no paired test)
    hi: float | None
    best: bool = False
    tie: bool = False  # not significantly different from the best


@dataclass
class Overview:
    """The cross-scene summary of one headline metric: per method, its standing in each scene."""

    key: str
    scenes: list  # scene names, in run order
    rows: list  # [(method, [Standing | None per scene], mean rank | None)]


def _standing_value(c: Cell, better: str, target: float | None) -> float:
    return abs(c.mean - target) if better == "target" and target is not None else c.mean


def _order(c: Cell, better: str, target: float | None) -> float:
    """Sort key: smaller is better."""
    return sort_key(_standing_value(c, better, target), better)


def overview(results: dict, metrics: dict, tables: list | None = None) -> list[Overview]:
    """For each headline metric, methods x scenes: value, rank, difference from the best with its paired
    CI, and ties, from the per-scene tables' best and significance marks."""
    tables = tables if tables is not None else scene_tables(results, metrics)
    mres = metrics.get("results", {})
    warmup = int(results.get("warmup", 5))
    base = baselines(results)
    methods = list(dict.fromkeys(r.method for t in tables for r in t.rows))
    out = []
    for key in HEADLINE:
        scenes = [t for t in tables if key in t.columns]
        if not scenes:
            continue
        better = META[key][1]
        cells: dict[str, list] = {m: [] for m in methods}
        for t in scenes:
            rows = {r.method: r for r in t.rows if r.status == "ok" and key in r.cells and r.cells[key].mean is not None}
            target = t.targets.get(key)
            best = next((m for m, r in rows.items() if r.cells[key].best), None)
            ranked = [m for m in rows if not (key in NO_BEST_FOR_BASELINES and m in base)]
            ranks = {m: i + 1 for i, m in enumerate(sorted(
                ranked, key=lambda m, rows=rows, target=target: _order(rows[m].cells[key], better, target)))}
            per = mres.get(t.dir, {})
            for m in methods:
                r = rows.get(m)
                if r is None:
                    cells[m].append(None)
                    continue
                c = r.cells[key]
                delta = lo = hi = None
                if best is not None:
                    delta = _standing_value(c, better, target) - _standing_value(rows[best].cells[key], better, target)
                    if key != "time_ms" and m != best and m in per and best in per:
                        d = paired_difference(per[best], per[m], key, warmup, better)
                        if d is not None:
                            delta, lo, hi = d
                cells[m].append(Standing(c.mean, ranks.get(m), delta, lo, hi, best=c.best, tie=c.not_significant))
        rows_out = []
        for m in methods:
            rs = [s.rank for s in cells[m] if s is not None and s.rank is not None]
            if any(s is not None for s in cells[m]):
                rows_out.append((m, cells[m], sum(rs) / len(rs) if rs else None))
        out.append(Overview(key, [t.name for t in scenes], rows_out))
    return out
