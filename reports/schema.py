"""results.json and sweep.json: their file names, format tags and versions, and their one writer and
one reader each.

The harness writes them through write_results / write_sweep and the reports read them through
read_results / read_sweep, so the formats and versions are defined here only (docs/FORMAT.md,
"results.json versions", "Sweeps").
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from denoisebench.core.atomic import write_atomic_bytes

from denoisebench.core.errors import InputError

RESULTS = "results.json"
RESULTS_FORMAT = "denoisebench-results"
# Bump when a field is removed, renamed or changes meaning; read_results refuses a newer version
# rather than misreading it. Adding an optional field needs no bump.
RESULTS_VERSION = 1

SWEEP = "sweep.json"
SWEEP_FORMAT = "denoisebench-sweep"
SWEEP_VERSION = 1  # the same rule as RESULTS_VERSION


RUN_STATUSES = ("ok", "failed", "skipped")


@dataclass
class RunRecord:
    """One method on one scene, as results.json holds it (`scenes[].runs.<method>`, docs/FORMAT.md).

    The harness builds every run record through this class and stores `as_dict()`: the fields and
    their names are defined here only."""

    status: str = "ok"  # RUN_STATUSES
    error: str | None = None  # one line, None when ok (skipped: the reason)
    frames_done: int = 0
    dir: str | None = None  # the method's folder, relative to the result
    outputs: dict = field(default_factory=dict)  # kind (exr, png, flip, relmse) -> folder, relative to the result
    wall_s: float | None = None
    # wall_s split: denoising every frame (nothing else at work), then writing and scoring them.
    denoise_s: float | None = None
    metrics_s: float | None = None
    reused: dict | None = None  # {"measured", "key"} when linked from an identical earlier run
    fallbacks: list | None = None  # one line per parameter the sequence's lacking channels changed

    def __post_init__(self):
        if self.status not in RUN_STATUSES:
            raise ValueError(f"run status must be one of {', '.join(RUN_STATUSES)}, not {self.status!r}")

    def fail(self, error: str) -> "RunRecord":
        self.status, self.error = "failed", error
        return self

    def as_dict(self) -> dict:
        """The record as stored: optional fields only when set."""
        d = asdict(self)
        for k in ("reused", "fallbacks", "denoise_s", "metrics_s"):
            if not d[k]:
                d.pop(k)
        return d


@dataclass
class Results:
    """results.json as the harness builds it (docs/FORMAT.md, "results.json"): written through
    write_results, which stamps the format and version; optional fields only when set."""

    created: str
    command: str
    preset: str | None
    warmup: int
    display: dict
    environment: dict
    heatmaps: dict
    methods: list
    ratio: list
    ratio_published: dict | None = None
    emission: str = "separate"
    columns: list | None = None
    scenes: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    skipped_metrics: dict = field(default_factory=dict)  # optional metric -> why it did not run
    metric_errors: list = field(default_factory=list)  # one line per optional metric that failed on a run

    def as_dict(self) -> dict:
        d = asdict(self)
        for k in ("ratio_published", "columns", "skipped_metrics", "metric_errors"):
            if not d[k]:
                d.pop(k)
        return d


@dataclass
class Sweep:
    """sweep.json as the harness builds it (docs/FORMAT.md, "Sweeps"), written through write_sweep."""

    created: str
    command: str
    axes: list
    points: list
    runs: list

    def as_dict(self) -> dict:
        return asdict(self)


def _write_stamped(path: Path, doc: dict, fmt: str, version: int) -> Path:
    """Write `doc` as JSON atomically, its format and version stamped first."""
    body = {"format": fmt, "version": version, **{k: v for k, v in doc.items() if k not in ("format", "version")}}
    write_atomic_bytes(path, (json.dumps(body, indent=1, default=_json_default) + "\n").encode())
    return path


def write_results(out: Path, results: Results | dict) -> Path:
    """Write OUT/results.json atomically; the format and version are stamped first."""
    doc = results.as_dict() if isinstance(results, Results) else results
    return _write_stamped(Path(out) / RESULTS, doc, RESULTS_FORMAT, RESULTS_VERSION)


def _json_default(o):
    try:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, (Path,)):
        return str(o)
    if isinstance(o, (set, tuple)):
        return list(o)
    return str(o)


def read_results(out: Path) -> dict:
    """OUT/results.json, checked: format, version, and the types of the fields the reports read."""
    out = Path(out)
    rpath = out / RESULTS
    if not rpath.is_file():
        raise InputError(f"{out}: not a denoisebench result directory (no {RESULTS})")
    results = _load_json(rpath)
    if not isinstance(results, dict) or results.get("format") != RESULTS_FORMAT:
        raise InputError(f"{rpath}: not a denoisebench results file")
    _check_version(results, rpath)
    _check_results(results, rpath)
    for sc in results.get("scenes", []):
        _input_key(sc["inputs"])
    return results


def _input_key(inputs: dict) -> None:
    """Results written before the input preview's key was `input` named it after the method that shows
    the input; it is the one key that is not the reference."""
    if "input" not in inputs:
        other = [k for k in inputs if k != "reference"]
        if len(other) == 1:
            inputs["input"] = inputs.pop(other[0])


def _load_json(path: Path):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"{path}: unreadable ({e})") from None


def _check_version(r: dict, path: Path, current: int = RESULTS_VERSION, what: str = "results") -> None:
    v = r.get("version")
    if _int(v) and 1 <= v <= current:
        return
    if _int(v) and v > current:
        raise InputError(f"{path}: {what} version {v} is newer than this denoisebench, which reads version "
                         f"{current}; update denoisebench to report it")
    shown = "missing" if "version" not in r else repr(v)
    raise InputError(f"{path}: unknown {what} version {shown} (this denoisebench reads version {current})")


def write_sweep(out: Path, doc: Sweep | dict) -> Path:
    """Write OUT/sweep.json atomically; the format and version are stamped first."""
    doc = doc.as_dict() if isinstance(doc, Sweep) else doc
    return _write_stamped(Path(out) / SWEEP, doc, SWEEP_FORMAT, SWEEP_VERSION)


def read_sweep(out: Path) -> dict:
    """OUT/sweep.json, checked: its format and version."""
    path = Path(out) / SWEEP
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"{out}: not a denoisebench sweep directory ({SWEEP}: {e})") from None
    if not isinstance(doc, dict) or doc.get("format") != SWEEP_FORMAT:
        raise InputError(f"{path}: not a denoisebench sweep file")
    _check_version(doc, path, SWEEP_VERSION, "sweep")
    if not isinstance(doc.get("runs", []), list) or not all(isinstance(r, dict) and isinstance(r.get("dir"), str)
                                                           for r in doc.get("runs", [])):
        raise _want(path, "runs", "a list of objects with a dir", doc.get("runs"))
    return doc


def find_sweep(out: Path) -> dict | None:
    """An earlier sweep.json in OUT that this version reads, or None (none there, unreadable, another format)."""
    try:
        return read_sweep(out)
    except InputError:
        return None


def _want(path: Path, where: str, what: str, v) -> InputError:
    shown = repr(v) if len(repr(v)) <= 40 else repr(v)[:40] + "…"
    return InputError(f"{path}: {where}: expected {what}, got {shown}")


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_results(r: dict, path: Path) -> None:
    """The fields the reports read have the types they need; otherwise one line naming the field."""
    if not _int(r.get("warmup", 0)):
        raise _want(path, "warmup", "an integer", r.get("warmup"))
    for key, kind in (("scenes", list), ("methods", list), ("environment", dict), ("display", dict)):
        if key in r and not isinstance(r[key], kind):
            raise _want(path, key, "a list" if kind is list else "an object", r[key])
    for i, m in enumerate(r.get("methods", [])):
        if not isinstance(m, dict) or not isinstance(m.get("name"), str):
            raise _want(path, f"methods[{i}]", "an object with a name", m)
    for i, sc in enumerate(r.get("scenes", [])):
        w = f"scenes[{i}]"
        if not isinstance(sc, dict) or not isinstance(sc.get("dir"), str):
            raise _want(path, w, "an object with a dir", sc)
        for k in ("width", "height", "frames"):
            if not _int(sc.get(k)):
                raise _want(path, f"{w}.{k}", "an integer", sc.get(k))
        if not isinstance(sc.get("runs", {}), dict) or not isinstance(sc.get("inputs"), dict):
            raise _want(path, f"{w}.runs/inputs", "objects", sc.get("runs"))
        ref = sc.get("reference_noise_psnr", {})
        if not isinstance(ref, dict) or not (ref.get("mean") is None or
                                              (isinstance(ref["mean"], (int, float)) and not isinstance(ref["mean"], bool))):
            raise _want(path, f"{w}.reference_noise_psnr.mean", "a number", ref)
        for m, run in sc.get("runs", {}).items():
            if not isinstance(run, dict) or not isinstance(run.get("outputs", {}), dict) or \
                    not _int(run.get("frames_done", 0)):
                raise _want(path, f"{w}.runs.{m}", "an object with outputs and frames_done", run)
