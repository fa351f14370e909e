"""Several result folders side by side (`denoisebench compare`) and ranked together (`leaderboard`).

compare: for every scene and method that the first folder (A) and another (B) both hold, scored on the
same frames, each headline metric's paired difference B - A per frame, its mean and its 95%
moving-block bootstrap CI (the reports' own statistic); a difference whose CI holds 0 is marked ≈.
Pairs whose sequence, code or parameters differ are labelled, so a change is not mistaken for another.
leaderboard: per scene, every (folder, method) ranked on one metric, with the headline metrics beside.
"""
from __future__ import annotations

import html as _html
import json
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

from denoisebench.metrics.stats import bootstrap_ci
from denoisebench.core.atomic import write_atomic_bytes

from denoisebench.core.errors import InputError
from .markdown import code, text
from .model import HEADLINE, META, baselines, load, scene_tables
from .significance import _distance_series, _paired, sort_key
from .format import fmt, fmt_half

COMPARE_LEGEND = ("Δ: B − A per frame after warm-up, its mean ± half its paired 95% block-bootstrap CI; ≈: the CI "
                  "holds 0 (no significant change). For Flicker the difference is of the distance to the reference's "
                  "own value; for Time of the medians (device ms per frame; no CI, and only comparable on one "
                  "device and load).")


@dataclass
class Run:
    path: Path
    label: str
    results: dict
    metrics: dict
    tables: list = field(default_factory=list)


def open_runs(paths) -> list[Run]:
    runs = []
    names = [Path(p).resolve().name for p in paths]
    for p, name in zip(paths, names):
        results, metrics = load(Path(p))
        label = name if names.count(name) == 1 else str(Path(p))
        runs.append(Run(Path(p), label, results, metrics, scene_tables(results, metrics)))
    return runs


def _params(results: dict) -> dict:
    return {m["name"]: m.get("params") or {} for m in results.get("methods", [])}


def differences(a: Run, b: Run, scene: dict, sb: dict, method: str) -> list[str]:
    """What differs between the two runs of `method` on this scene, in words (empty: nothing recorded)."""
    out = []
    ka, kb = (scene.get("settings") or {}).get("cache_key"), (sb.get("settings") or {}).get("cache_key")
    if scene.get("sequence") != sb.get("sequence") and ka != kb:
        out.append("sequence differs")
    ea, eb = a.results.get("environment") or {}, b.results.get("environment") or {}
    ca, cb = (ea.get("git_commit") or "?")[:8], (eb.get("git_commit") or "?")[:8]
    if ca != cb:
        out.append(f"code differs ({ca} → {cb})")
    elif ea.get("git_dirty") or eb.get("git_dirty"):
        out.append(f"code may differ (uncommitted changes at {ca})")
    pa, pb = _params(a.results).get(method, {}), _params(b.results).get(method, {})
    changed = [f"{k} {pa.get(k)!r} → {pb.get(k)!r}" for k in sorted(set(pa) | set(pb)) if pa.get(k) != pb.get(k)]
    if changed:
        out.append("parameters: " + ", ".join(changed))
    if (ea.get("device") or {}).get("device") != (eb.get("device") or {}).get("device"):
        out.append("device differs")
    return out


@dataclass
class Delta:
    a: float | None
    b: float | None
    mean: float | None = None
    lo: float | None = None
    hi: float | None = None

    @property
    def same(self) -> bool:
        return self.lo is not None and self.lo <= 0.0 <= self.hi


def _summary(res: dict, key: str) -> float | None:
    if key == "time_ms":
        return ((res.get("timing") or {}).get("total") or {}).get("median")
    return ((res.get("summary") or {}).get(key) or {}).get("mean")


def delta(ra: dict, rb: dict, key: str, warmup: int) -> Delta:
    d = Delta(_summary(ra, key), _summary(rb, key))
    if d.a is None or d.b is None:
        return d
    if key == "time_ms":
        d.mean = d.b - d.a
        return d
    better = META[key][1]
    if ra.get("index") != rb.get("index"):
        return d
    pairs = _paired(_distance_series(ra, key, better), _distance_series(rb, key, better), ra.get("index", []), warmup)
    diffs = [y - x for x, y in pairs]
    if len(diffs) >= 2:
        d.mean, d.lo, d.hi = bootstrap_ci(diffs) if any(diffs) else (0.0, 0.0, 0.0)
    return d


def comparison(runs: list[Run]) -> list[dict]:
    """Per later run B and every (scene, method) it shares with the first run A: the deltas and labels."""
    if len(runs) < 2:
        raise InputError("compare needs at least two result folders")
    a = runs[0]
    warmup = int(a.results.get("warmup", 5))
    out = []
    for b in runs[1:]:
        rows = []
        scenes_b = {s.get("name"): s for s in b.results.get("scenes", [])}
        for sa in a.results.get("scenes", []):
            sb = scenes_b.get(sa.get("name"))
            if sb is None:
                continue
            ma = a.metrics.get("results", {}).get(sa["dir"], {})
            mb = b.metrics.get("results", {}).get(sb["dir"], {})
            for method in sa.get("runs", {}):
                if method not in mb or method not in ma:
                    continue
                rows.append({"scene": sa.get("name"), "method": method,
                             "labels": differences(a, b, sa, sb, method),
                             "deltas": {k: delta(ma[method], mb[method], k, warmup) for k in HEADLINE}})
        out.append({"a": a.label, "b": b.label, "rows": rows})
    if not any(c["rows"] for c in out):
        raise InputError("the folders share no scene and method to compare (scenes are matched by name)")
    return out


def _cell(d: Delta, key: str) -> str:
    if d.a is None or d.b is None:
        return "–"
    if d.mean is None:
        return f"{fmt(d.a, key)} → {fmt(d.b, key)}"
    half = fmt_half(d.lo, d.hi, key)
    sign = "+" if d.mean >= 0 else "−"
    return (f"{fmt(d.a, key)} → {fmt(d.b, key)}: {'≈ ' if d.same else ''}Δ{sign}{fmt(abs(d.mean), key)}"
            + (f" ±{half}" if half else ""))


def _md_table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    return "\n".join([line(rows[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(r) for r in rows[1:]])


def _header(key: str) -> str:
    label, better, unit = META[key]
    return f"{label}{' (' + unit + ')' if unit else ''}"


def compare_rows(c: dict) -> list[list[str]]:
    rows = [["scene", "method"] + [_header(k) for k in HEADLINE] + ["what differs"]]
    for r in c["rows"]:
        rows.append([r["scene"], r["method"]] + [_cell(r["deltas"][k], k) for k in HEADLINE]
                    + ["; ".join(r["labels"]) or "nothing recorded"])
    return rows


def compare_markdown(runs: list[Run], comp: list[dict]) -> str:
    out = ["# denoisebench compare", ""] + [f"- {'A' if i == 0 else 'B' if len(runs) == 2 else f'B{i}'}: "
                                             f"{code(r.path)} ({text(r.results.get('created', '?'))})"
                                             for i, r in enumerate(runs)] + [""]
    for c in comp:
        rows = [[text(x) for x in r] for r in compare_rows(c)]
        out += [f"## {text(c['a'])} → {text(c['b'])}", "", _md_table(rows), ""]
    return "\n".join(out + [COMPARE_LEGEND, ""])


def _page(title: str, body: str) -> str:
    css = files(__package__).joinpath("assets", "report.css").read_text(encoding="utf-8")
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><meta name='viewport' "
            f"content='width=device-width, initial-scale=1'><title>{_html.escape(title)}</title><style>{css}</style>"
            f"</head><body><header class='top'><h1>{_html.escape(title)}</h1></header><main>{body}</main></body></html>\n")


def _html_table(rows: list[list[str]], classes=None) -> str:
    head = "".join(f"<th{' class=m' if i < 2 else ''}>{_html.escape(c)}</th>" for i, c in enumerate(rows[0]))
    body = ""
    for j, r in enumerate(rows[1:]):
        cls = (classes or {}).get(j, {})
        body += "<tr>" + "".join(f"<td class='{'m' if i < 2 else cls.get(i, '')}'>{_html.escape(c)}</td>"
                                 for i, c in enumerate(r)) + "</tr>"
    return f"<div class='table-wrap'><table class='summary'><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>"


def compare_html(runs: list[Run], comp: list[dict]) -> str:
    body = "<section class='card'><h2>Folders</h2><ul>" + "".join(
        f"<li><b>{'A' if i == 0 else 'B'}</b> <code>{_html.escape(str(r.path))}</code></li>" for i, r in enumerate(runs)
    ) + "</ul></section>"
    for c in comp:
        rows = compare_rows(c)
        # A significant change is coloured by whether it is better (green) or worse (red).
        classes = {}
        for j, r in enumerate(c["rows"]):
            for i, k in enumerate(HEADLINE):
                d = r["deltas"][k]
                if d.mean is not None and d.lo is not None and not d.same:
                    good = d.mean > 0 if META[k][1] == "high" else d.mean < 0
                    classes.setdefault(j, {})[i + 2] = "best" if good else "worse"
        body += (f"<section class='card'><h2>{_html.escape(c['a'])} → {_html.escape(c['b'])}</h2>"
                 + _html_table(rows, classes) + f"<p class='legend-line'>{_html.escape(COMPARE_LEGEND)}</p></section>")
    return _page("denoisebench compare", body)


def write_compare(runs: list[Run], comp: list[dict], out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    h, m = out / "compare.html", out / "compare.md"
    write_atomic_bytes(h, compare_html(runs, comp).encode("utf-8"))
    write_atomic_bytes(m, compare_markdown(runs, comp).encode("utf-8"))
    write_atomic_bytes(out / "compare.json", (json.dumps(
        [{"a": c["a"], "b": c["b"], "rows": [{"scene": r["scene"], "method": r["method"], "labels": r["labels"],
                                              "deltas": {k: vars(d) for k, d in r["deltas"].items()}}
                                             for r in c["rows"]]} for c in comp], indent=1) + "\n").encode())
    return h, m


def leaderboard(runs: list[Run], key: str = "psnr") -> list[dict]:
    """Per scene (by name), every (run, method) with `key`, ranked; the headline metrics beside."""
    if key not in META:
        raise InputError(f"--metric {key!r}: unknown; known: {', '.join(META)}")
    better = META[key][1]
    by_scene: dict[str, list] = {}
    for r in runs:
        base = baselines(r.results)
        for t in r.tables:
            for row in t.rows:
                if row.status != "ok" or key not in row.cells or row.cells[key].mean is None:
                    continue
                v = row.cells[key].mean
                target = t.targets.get(key)
                d = abs(v - target) if better == "target" and target is not None else v
                order = sort_key(d, better)
                by_scene.setdefault(t.name, []).append(
                    (order, r.label, row.method, row.method in base,
                     {k: row.cells[k] for k in HEADLINE if k in row.cells}))
    out = []
    for scene, entries in by_scene.items():
        entries.sort(key=lambda e: e[0])
        out.append({"scene": scene, "key": key, "entries": [
            {"rank": i + 1, "run": e[1], "method": e[2], "baseline": e[3], "cells": e[4]} for i, e in enumerate(entries)]})
    if not out:
        raise InputError(f"no run in these folders has {META[key][0]}")
    return out


def leaderboard_rows(board: dict) -> list[list[str]]:
    rows = [["rank", "method", "run"] + [_header(k) for k in HEADLINE]]
    for e in board["entries"]:
        rows.append([str(e["rank"]), e["method"] + (" (baseline)" if e["baseline"] else ""), e["run"]]
                    + [fmt(e["cells"][k].mean, k) if k in e["cells"] and e["cells"][k].mean is not None else "–"
                       for k in HEADLINE])
    return rows
