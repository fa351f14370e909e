"""metrics.json and metrics.csv: the metrics stage's own files (docs/FORMAT.md)."""
from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from denoisebench.core.atomic import write_atomic_bytes

from denoisebench.core.errors import InputError

FORMAT = "denoisebench.metrics"
VERSION = 1
JSON_NAME = "metrics.json"
CSV_NAME = "metrics.csv"
CSV_HEADER = ("scene", "method", "frame", "metric", "value")
DEVICE_KEYS = ("device", "platform", "platform_version", "opencl_version", "driver_version", "compute_units", "type")


def _plain(x):
    """JSON-safe copy: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return str(x)


def device_info(meta: dict) -> dict | None:
    """The device description recorded next to every timing: meta["device"] as a
    Runtime.describe() mapping, or a name with meta["opencl_version"]."""
    dev = meta.get("device")
    if isinstance(dev, dict):
        return {k: dev[k] for k in DEVICE_KEYS if k in dev} or dict(dev)
    if dev is None and "opencl_version" not in meta:
        return None
    out = {"device": None if dev is None else str(dev)}
    for k in DEVICE_KEYS[1:]:
        if k in meta:
            out[k] = meta[k]
    return out


def _check_results(results) -> None:
    if not isinstance(results, dict):
        raise InputError("metrics results must be a {scene: {method: result}} mapping")
    for scene, methods in results.items():
        if not isinstance(methods, dict):
            raise InputError(f"metrics results for scene {scene!r} must be a {{method: result}} mapping")
        for method, r in methods.items():
            if not isinstance(r, dict) or "frames" not in r or "index" not in r:
                raise InputError(f"metrics result {scene}/{method} is not a SequenceMetrics.result()")
            n = len(r["index"])
            for metric, series in r["frames"].items():
                if len(series) != n:
                    raise InputError(f"metrics result {scene}/{method}: series {metric!r} has {len(series)} "
                                     f"values for {n} frames")


def csv_text(results: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_HEADER)
    for scene, methods in results.items():
        for method, r in methods.items():
            frames = r["frames"]
            for pos, frame in enumerate(r["index"]):
                for metric, series in frames.items():
                    v = series[pos]
                    if v is None or not math.isfinite(float(v)):
                        continue  # undefined for this frame (e.g. tpsnr of the first frame)
                    w.writerow((scene, method, int(frame), metric, repr(float(v))))
    return buf.getvalue()


def write_metrics(out_dir, results: dict, meta: dict | None = None) -> tuple[Path, Path]:
    """Write out_dir/metrics.json and out_dir/metrics.csv, each atomically (temp file + os.replace)."""
    meta = dict(meta or {})
    _check_results(results)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dev = _plain(device_info(meta))
    res = _plain(results)
    for methods in res.values():
        for r in methods.values():
            if isinstance(r.get("timing"), dict):
                r["timing"]["device"] = dev
    doc = {"format": FORMAT, "version": VERSION, "meta": _plain(meta), "results": res}
    jpath, cpath = out_dir / JSON_NAME, out_dir / CSV_NAME
    write_atomic_bytes(jpath, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode("utf-8"))
    write_atomic_bytes(cpath, csv_text(res).encode("utf-8"))
    return jpath, cpath


def _json_path(path) -> Path:
    p = Path(path)
    return p / JSON_NAME if p.is_dir() else p


def read_metrics(path) -> dict:
    """Read metrics.json (given the file or its directory)."""
    p = _json_path(path)
    if not p.is_file():
        raise InputError(f"{p}: metrics file not found")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{p}: not a readable metrics.json ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"{p}: not a denoisebench metrics.json")
    version = doc.get("version", 0)
    if isinstance(version, bool) or not isinstance(version, int):
        raise InputError(f"{p}: version: expected an integer, got {version!r}")
    if version > VERSION:
        raise InputError(f"{p}: metrics format version {doc.get('version')} is newer than this reader ({VERSION})")
    _check_types(doc, p)
    return doc


def _is_num(v) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def _bad(p: Path, where: str, want: str, v) -> InputError:
    shown = repr(v) if len(repr(v)) <= 40 else repr(v)[:40] + "…"
    return InputError(f"{p}: {where}: expected {want}, got {shown}")


def _flat(st, p: Path, where: str) -> None:
    """A statistics object: every value a number or null."""
    if not isinstance(st, dict):
        raise _bad(p, where, "an object", st)
    for k, v in st.items():
        if not _is_num(v):
            raise _bad(p, f"{where}.{k}", "a number", v)


# Timing fields that hold one number (everything else in a timing summary nests objects of them).
_SCALARS = {"median", "p95", "max", "min", "mean", "n", "frames", "device_ms", "host_ms", "upload_ms", "download_ms"}


def _check_timing(t, p: Path, where: str) -> None:
    for k, v in t.items():
        if k == "device":
            continue
        if isinstance(v, dict) and k not in _SCALARS:
            _check_timing(v, p, f"{where}.{k}")
        elif not _is_num(v):
            raise _bad(p, f"{where}.{k}", "a number", v)


def _check_types(doc: dict, p: Path) -> None:
    """Wrong types (a string or list where a number belongs) are one clear line, not a traceback later."""
    results = doc.get("results")
    if not isinstance(results, dict):
        raise _bad(p, "results", "an object", results)
    for scene, methods in results.items():
        if not isinstance(methods, dict):
            raise _bad(p, f"results.{scene}", "an object", methods)
        for method, r in methods.items():
            w = f"results.{scene}.{method}"
            if not isinstance(r, dict):
                raise _bad(p, w, "an object", r)
            index = r.get("index", [])
            if not isinstance(index, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in index):
                raise _bad(p, f"{w}.index", "a list of frame numbers", index)
            frames = r.get("frames", {})
            if not isinstance(frames, dict):
                raise _bad(p, f"{w}.frames", "an object", frames)
            for k, series in frames.items():
                if not isinstance(series, list) or len(series) != len(index):
                    raise _bad(p, f"{w}.frames.{k}", f"a list of {len(index)} values", series)
                for i, v in enumerate(series):
                    if not _is_num(v):
                        raise _bad(p, f"{w}.frames.{k}[{i}]", "a number", v)
            summary = r.get("summary", {})
            if not isinstance(summary, dict):
                raise _bad(p, f"{w}.summary", "an object", summary)
            for k, st in summary.items():
                if not isinstance(st, dict):
                    raise _bad(p, f"{w}.summary.{k}", "an object", st)
                _flat(st, p, f"{w}.summary.{k}")
            timing = r.get("timing")
            if timing is not None and not isinstance(timing, dict):
                raise _bad(p, f"{w}.timing", "an object", timing)
            _check_timing(timing or {}, p, f"{w}.timing")
            una = r.get("undefined", {})
            if not isinstance(una, dict) or not all(isinstance(v, str) for v in una.values()):
                raise _bad(p, f"{w}.undefined", "an object of reasons", una)


def read_metrics_csv(path) -> list[dict]:
    """Rows of metrics.csv (given the file or its directory) as dicts; frame int, value float."""
    p = Path(path)
    p = p / CSV_NAME if p.is_dir() else p
    if not p.is_file():
        raise InputError(f"{p}: metrics file not found")
    with open(p, newline="", encoding="utf-8") as f:
        r = csv.reader(f)
        header = next(r, None)
        if tuple(header or ()) != CSV_HEADER:
            raise InputError(f"{p}: header is {header}, expected {','.join(CSV_HEADER)}")
        rows = []
        for line, row in enumerate(r, start=2):
            try:
                scene, method, frame, metric, value = row
                rows.append({"scene": scene, "method": method, "frame": int(frame), "metric": metric,
                             "value": float(value)})
            except ValueError:
                raise InputError(f"{p}:{line}: malformed row {row}") from None
    return rows
