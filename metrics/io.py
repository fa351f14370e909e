"""metrics.json and metrics.csv: the metrics stage's own files (docs/FORMAT.md)."""
from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from renderer.atomic import write_atomic_bytes

from .errors import InputError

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
    if int(doc.get("version", 0)) > VERSION:
        raise InputError(f"{p}: metrics format version {doc.get('version')} is newer than this reader ({VERSION})")
    return doc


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
