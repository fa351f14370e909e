"""Timing summaries from the OpenCL framework's per-frame timings (FrameTiming.as_dict())."""
from __future__ import annotations

import numpy as np

from denoisebench.core.errors import InputError


def _stats(xs) -> dict:
    a = np.asarray(xs, dtype=np.float64)
    if a.size == 0:
        return {"median": None, "p95": None, "max": None, "n": 0}
    return {
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),  # linear interpolation between order statistics
        "max": float(a.max()),
        "n": int(a.size),
    }


def check_timing(t) -> dict:
    """Validate one timing dict; returns it with floats."""
    if not isinstance(t, dict) or not isinstance(t.get("stages", {}), dict):
        raise InputError(f"timing must be a FrameTiming.as_dict() mapping, got {type(t).__name__}")
    try:
        stages = {str(k): float(v) for k, v in t.get("stages", {}).items()}
        out = {
            "stages": stages,
            "device_ms": float(t.get("device_ms", sum(stages.values()))),
            "upload_ms": float(t.get("upload_ms", 0.0)),
            "download_ms": float(t.get("download_ms", 0.0)),
            "host_ms": float(t.get("host_ms", 0.0)),
        }
    except (TypeError, ValueError) as e:
        raise InputError(f"timing has a non-numeric value: {e}") from None
    for k, v in [*out["stages"].items(), *((k, out[k]) for k in ("device_ms", "upload_ms", "download_ms", "host_ms"))]:
        if not np.isfinite(v) or v < 0:
            raise InputError(f"timing {k} = {v} ms is not a finite nonnegative time")
    return out


def summarize_timings(timings) -> dict:
    """Median, p95 and max per stage, of the device total, host, upload and download.

    The first timing (frame 0: program build, first allocation) is reported apart
    as "first_frame" and left out of the statistics of the rest.
    """
    ts = [check_timing(t) for t in timings if t is not None]
    if not ts:
        return {"first_frame": None, "stages": {}, "total": _stats([]), "host": _stats([]),
                "upload": _stats([]), "download": _stats([]), "frames": 0}
    first, rest = ts[0], ts[1:]
    names = []
    for t in rest:
        names += [n for n in t["stages"] if n not in names]
    return {
        "first_frame": first,
        # A stage a frame did not run counts as 0 ms in that frame.
        "stages": {n: _stats([t["stages"].get(n, 0.0) for t in rest]) for n in names},
        "total": _stats([t["device_ms"] for t in rest]),
        "host": _stats([t["host_ms"] for t in rest]),
        "upload": _stats([t["upload_ms"] for t in rest]),
        "download": _stats([t["download_ms"] for t in rest]),
        "frames": len(ts),
    }
