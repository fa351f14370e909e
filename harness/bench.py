"""Timing of denoisers on one OpenCL device: per-stage device time, host time, transfers, scaling.

All denoisers of one run share a Runtime (one context and queue) and are fed
the same frames in lockstep (frame i goes to every denoiser before frame i+1),
so load on the machine affects them alike and their ratios are meaningful.
Frame 0 (program build is in `setup_ms`, warm-up in frame 0) is reported apart
from the steady-state statistics. Statistics are over frames 1..N-1: median,
95th percentile (linear interpolation, numpy's default) and maximum, in ms.

Roofline: before each frame's denoisers a plain copy kernel (CopyProbe) runs
once, so its bandwidth is measured under the same load; each stage's traffic
(its buffer arguments' bytes, denoisers/cl.py) over its median time is its
achieved bandwidth, also given as a fraction of the copy's median.
The JSON layout is documented in docs/FORMAT.md ("Bench JSON").
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from denoisebench.denoisers import registry
from denoisebench.denoisers.cl import CopyProbe, Runtime
from denoisebench.core.atomic import write_atomic_bytes
from denoisebench.renderer.presets import parse_size  # noqa: F401  (the one size parser; bench passes SIZE_BOUNDS)
from denoisebench.core.sequence import Sequence
from tqdm import tqdm

from .defaults import DEFAULT_RATIO
from denoisebench.core.errors import InputError
from .synthetic import SyntheticSequence

BENCH_VERSION = 2
DEFAULT_SCALING = ((320, 180), (640, 360), (1280, 720))
SYNTHETIC_UNIQUE = 8
"""Distinct synthetic frames generated per size; longer runs play them forward and back (no cut)."""


# Bench sizes: small enough for one device buffer, large enough for every work-group shape.
SIZE_BOUNDS = {"minimum": 8, "maximum": 16384}


def parse_ratio(text: str) -> tuple[str, str]:
    """'A/B' -> (A, B): the pair whose median device-time ratio A/B is reported."""
    a, sep, b = text.strip().partition("/")
    if not sep or not a.strip() or not b.strip() or "/" in b:
        raise InputError(f"--ratio {text!r} is not A/B (two method names, e.g. {'/'.join(DEFAULT_RATIO)})")
    return a.strip(), b.strip()



def stats(values) -> dict:
    a = np.asarray(list(values), dtype=np.float64)
    if a.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


class FrameSource:
    """Frames by index: a rendered sequence, or synthetic frames played forward and back."""

    def __init__(self, width: int, height: int, sequence: Path | None = None, seed: int = 0):
        self.sequence = None
        if sequence is not None:
            self.sequence = Sequence(Path(sequence))
            self.width, self.height = self.sequence.width, self.sequence.height
            if len(self.sequence) == 0:
                raise InputError(f"{sequence}: the sequence has no frames")
            self.name = f"sequence {self.sequence.name} ({sequence})"
        else:
            self.width, self.height = width, height
            self._syn = SyntheticSequence(width, height, frames=SYNTHETIC_UNIQUE, seed=seed)
            self._cache: dict = {}
            self.name = "synthetic"

    def available(self) -> int | None:
        return len(self.sequence) if self.sequence is not None else None

    def frame(self, i: int):
        if self.sequence is not None:
            return self.sequence.frame(i)
        period = 2 * (SYNTHETIC_UNIQUE - 1)
        k = i % period
        k = k if k < SYNTHETIC_UNIQUE else period - k
        f = self._cache.get(k)
        if f is None:
            f = self._cache[k] = self._syn[k]
        # Frame index i with frame k's content: a camera that moves back and forth.

        return replace(f, index=i)


def _timing_dict(t) -> dict:
    d = t.as_dict()
    return {"stages": d["stages"], "device_ms": d["device_ms"], "host_ms": d["host_ms"],
            "upload_ms": d["upload_ms"], "download_ms": d["download_ms"]}


def roofline(stages: dict, traffic: dict, copy_gbs: float | None) -> dict:
    """Per stage: bytes read and written, achieved GB/s at the median time, fraction of the copy's GB/s."""
    out = {}
    for s, (read, write) in traffic.items():
        ms = (stages.get(s) or {}).get("median")
        gbs = (read + write) / (ms * 1e6) if ms else None
        out[s] = {"read_bytes": int(read), "write_bytes": int(write), "gb_per_s": gbs,
                  "fraction_of_copy": gbs / copy_gbs if gbs is not None and copy_gbs else None}
    return out


def run_denoisers(rt, names: list[str], params: dict[str, dict], source: FrameSource, frames: int,
                  progress=None, probe=None) -> dict:
    """Run every denoiser over `frames` frames in lockstep; per-denoiser timing summaries.

    With a CopyProbe, the copy runs once before each frame's denoisers; its GB/s
    samples are under the key "copy" and each denoiser gets a "roofline"."""
    made = {}
    for name in names:
        cls = registry.get(name)
        t0 = time.perf_counter()
        den = cls(rt, source.width, source.height, **params.get(name, {}))
        rt.queue.finish()
        made[name] = (den, (time.perf_counter() - t0) * 1e3)
    timings: dict[str, list] = {n: [] for n in names}
    copies = []
    for i in range(frames):
        frame = source.frame(i)
        if probe is not None:
            copies.append(probe.run())
        for name in names:
            den = made[name][0]
            den.process(frame)
            timings[name].append(den.last_timing)
            if progress is not None:
                progress.update(1)
    out = {}
    steady_copies = copies[1:] if len(copies) > 1 else copies
    copy_gbs = float(np.median(steady_copies)) if steady_copies else None
    for name in names:
        den, setup_ms = made[name]
        ts = timings[name]
        steady = ts[1:] if len(ts) > 1 else ts
        stage_names = list(dict.fromkeys(s for t in ts for s in t.stages))
        out[name] = {
            "params": dict(den.values),
            "setup_ms": setup_ms,
            "first_frame": _timing_dict(ts[0]),
            "frames": len(steady),
            "stages": {s: stats(t.stages.get(s, 0.0) for t in steady) for s in stage_names},
            "total": stats(t.device_ms for t in steady),
            "host": stats(t.host_ms for t in steady),
            "upload": stats(t.upload_ms for t in steady),
            "download": stats(t.download_ms for t in steady),
        }
        if probe is not None:
            times = dict(out[name]["stages"], upload=out[name]["upload"], download=out[name]["download"])
            out[name]["roofline"] = roofline(times, ts[-1].traffic, copy_gbs)
    if probe is not None:
        return {"denoisers": out, "copy": {"bytes": probe.nbytes, "gb_per_s": stats(steady_copies)}}
    return out


def pair_ratio(results: dict, pair: tuple[str, str]) -> dict | None:
    """Median device time of pair[0] over pair[1] (same run), with a published value if there is one."""
    a, b = pair
    if a not in results or b not in results or not results[b]["total"]["median"]:
        return None
    r = {"a": a, "b": b, "device": results[a]["total"]["median"] / results[b]["total"]["median"]}
    pub = registry.published_ratio(a, b)
    if pub is not None:
        r["published"], r["published_note"] = pub["ratio"], pub["note"]
    return r


def ratios(results: dict) -> dict:
    """Each denoiser's medians divided by the first denoiser's (same run)."""
    names = list(results)
    if len(names) < 2:
        return {}
    base = results[names[0]]
    out = {"baseline": names[0]}
    for n in names:
        r = results[n]
        out[n] = {key: (r[key]["median"] / base[key]["median"] if base[key]["median"] else None)
                  for key in ("total", "host")}
    return out


def bench(names: list[str], *, size=(1280, 720), frames: int = 20, device: str | None = None,
          sequence: Path | None = None, scaling=DEFAULT_SCALING, scaling_frames: int | None = None,
          params: dict[str, dict] | None = None, progress: bool = True,
          ratio: tuple[str, str] = DEFAULT_RATIO) -> dict:
    """The full bench: main run at `size` (or the sequence's size) plus a scaling run."""
    if not names:
        raise InputError("bench: name at least one denoiser")
    if frames < 2:
        raise InputError("bench: --frames must be at least 2 (frame 0 is reported apart)")
    for n in names:
        cls = registry.get(n)  # unknown names fail before any work
        if getattr(cls, "timed_on", "device") == "host":
            raise InputError(f"bench: {n} is host-timed, not OpenCL; bench compares device times "
                             f"(its per-frame host time is in `denoisebench run`'s report)")
    params = dict(params or {})
    for n, p in params.items():
        if n not in names:
            raise InputError(f"--param for {n!r}, which is not being benchmarked")
        registry.get(n).resolve(p)
    rt = Runtime(device)
    probe = CopyProbe(rt)
    source = FrameSource(size[0], size[1], sequence)
    fallbacks: dict[str, list[str]] = {}
    if source.sequence is not None:
        channels = source.sequence.channels
        for n in names:
            cls, given = registry.get(n), params.get(n, {})
            params[n], notes = cls.adapt(given, channels, set(given))  # as `run` does for what the sequence lacks
            if notes:
                fallbacks[n] = notes
            lacks = cls.lacks(params[n], channels)
            if lacks:
                raise InputError(lacks)
    if source.available() is not None and frames > source.available():
        frames = source.available()
        if frames < 2:
            raise InputError(f"{sequence}: bench needs at least 2 frames")
    sizes = [tuple(s) for s in scaling]
    scaling_frames = scaling_frames or max(4, frames // 2)
    main_size = (source.width, source.height)
    extra = [s for s in sizes if not (source.sequence is None and s == main_size)]
    total = len(names) * (frames + scaling_frames * len(extra))

    bar = None
    if progress:
        bar = tqdm(total=total, unit="frame", desc="bench", leave=False, disable=None)  # off when not a terminal
    load0 = _loadavg()
    try:
        main_run = run_denoisers(rt, names, params, source, frames, bar, probe=probe)
        main = main_run["denoisers"]
        scal = []
        for w, h in sizes:
            if source.sequence is None and (w, h) == main_size:
                res = main
            else:
                res = run_denoisers(rt, names, params, FrameSource(w, h), scaling_frames, bar)
            mp = w * h / 1e6
            scal.append({
                "size": [w, h], "megapixels": mp,
                "denoisers": {n: {"total_ms": res[n]["total"]["median"], "host_ms": res[n]["host"]["median"],
                                  "ms_per_megapixel": res[n]["total"]["median"] / mp} for n in names},
            })
    finally:
        if bar is not None:
            bar.close()
    return {
        "version": BENCH_VERSION,
        "device": rt.describe(),
        "load_average": {"start": load0, "end": _loadavg()},
        "sequence": source.name,
        "fallbacks": fallbacks,
        "size": list(main_size),
        "frames": frames,
        "copy": main_run["copy"],
        "denoisers": main,
        "ratios": ratios(main),
        "ratio": pair_ratio(main, ratio),
        "scaling": scal,
    }


def _loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - platform without it
        return None


def _f(v, w=8, d=2) -> str:
    return f"{v:{w}.{d}f}" if v is not None else f"{'-':>{w}}"


def format_text(r: dict) -> str:
    dev = r["device"]
    lines = [
        f"device: {dev['device']} ({dev['platform']}, {dev['compute_units']} compute units)",
        f"frames: {r['sequence']} {r['size'][0]}x{r['size'][1]}, {r['frames']} frames; frame 0 reported apart; "
        f"load average {r['load_average']['start']} -> {r['load_average']['end']}",
        f"copy kernel (roofline reference): {r['copy']['bytes'] / 2**20:.0f} MiB each way, "
        f"{_f(r['copy']['gb_per_s']['median'], 0, 1)} GB/s median (read + written bytes over device time, "
        f"p95 {_f(r['copy']['gb_per_s']['p95'], 0, 1)})",
    ]
    for name, notes in (r.get("fallbacks") or {}).items():
        lines.append(f"{name} falls back: {'; '.join(notes)}")
    for name, d in r["denoisers"].items():
        ff = d["first_frame"]
        lines.append("")
        lines.append(f"{name}: setup (build) {d['setup_ms']:.1f} ms; frame 0: device {ff['device_ms']:.2f} ms, "
                     f"host {ff['host_ms']:.2f} ms; statistics over {d['frames']} frames")
        lines.append(f"  {'ms':<16}{'median':>8}{'p95':>8}{'max':>8}{'MB read':>9}{'MB wrtn':>9}{'GB/s':>7}"
                     f"{'of copy':>9}")
        roof = d.get("roofline", {})
        rows = [(f"{s}", v) for s, v in d["stages"].items()]
        rows += [("device total", d["total"]), ("host", d["host"]), ("upload", d["upload"]),
                 ("download", d["download"])]
        for label, v in rows:
            line = f"  {label:<16}{_f(v['median'])}{_f(v['p95'])}{_f(v['max'])}"
            rf = roof.get(label)
            if rf is not None:
                frac = f"{100 * rf['fraction_of_copy']:8.0f}%" if rf["fraction_of_copy"] is not None else f"{'-':>9}"
                line += f"{rf['read_bytes'] / 1e6:9.1f}{rf['write_bytes'] / 1e6:9.1f}{_f(rf['gb_per_s'], 7, 1)}{frac}"
            lines.append(line)
    if r["ratios"]:
        base = r["ratios"]["baseline"]
        lines.append("")
        lines.append(f"ratios to {base} (medians, same run):")
        for n, v in r["ratios"].items():
            if n == "baseline":
                continue
            dv = f"{v['total']:.2f}x" if v["total"] is not None else "-"
            hv = f"{v['host']:.2f}x" if v["host"] is not None else "-"
            lines.append(f"  {n:<14} device {dv:>8}   host {hv:>8}")
        pr = r.get("ratio")
        if pr is not None:
            note = f" (published: {pr['published']:.2f}x; {pr['published_note']})" if "published" in pr else ""
            lines.append(f"  {pr['a']}/{pr['b']} device time: {pr['device']:.2f}x{note}")
    if r["scaling"]:
        names = list(r["denoisers"])
        lines.append("")
        lines.append("scaling (median device ms per frame, and per megapixel):")
        lines.append("  " + f"{'size':<11}" + "".join(f"{n + ' ms':>16}{'ms/MP':>10}" for n in names))
        for s in r["scaling"]:
            size = f"{s['size'][0]}x{s['size'][1]}"
            cells = "".join(f"{_f(s['denoisers'][n]['total_ms'], 16)}{_f(s['denoisers'][n]['ms_per_megapixel'], 10, 1)}"
                            for n in names)
            lines.append(f"  {size:<11}{cells}")
    return "\n".join(lines)


def write_json(path: Path, result: dict) -> None:
    write_atomic_bytes(Path(path), (json.dumps(result, indent=1) + "\n").encode())
