"""What `denoisebench run` accepts (RunConfig) and its --param parsing; the options that fill it are declared in
harness/options.py."""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .defaults import DEFAULT_BLOCK_GRID, DEFAULT_DENOISERS, DEFAULT_RATIO, EXAMPLE_PARAM
from denoisebench.core.errors import InputError

OPTIONAL_METRICS = ("cvvdp",)  # off by default: minutes of CPU per sequence (docs/METRICS.md)
PRESETS = ("smoke", "quick", "hd", "paper")
EMISSION_MODES = ("separate", "filter")
"""--emission: the emission taken out before every filter and added back (the convention), or filtered
with the rest (the published filters' own behaviour); docs/ARCHITECTURE.md, "Emission"."""


@dataclass
class RunConfig:
    """Everything `denoisebench run` accepts; the CLI fills it from its arguments."""

    scenes: list[str] | None = None  # None: the renderer's default scenes (unless sequences are given)
    denoisers: list[str] = field(default_factory=lambda: list(DEFAULT_DENOISERS))
    preset: str = "quick"
    params: list[str] = field(default_factory=list)  # "method.name=value"
    device: str | None = None
    cache: Path | None = None
    sequences: list[Path] = field(default_factory=list)
    out: Path | None = None
    force: bool = False
    frames: int | None = None
    size: tuple[int, int] | None = None
    exposure: float = 0.0
    tonemap: str = "clamp"
    warmup: int = 5
    progress: bool = True
    reuse: bool = True  # link a stored run when nothing that changes it changed (harness/reuse.py)
    results_root: Path = Path("results")
    ref_ceiling: float | None = None  # dB: stop each reference once its noise ceiling reaches it
    workers: int | None = None  # render references on a LocalCluster of this many workers
    scheduler: str | None = None  # ... or on the Dask cluster at this address
    scheduler_timeout: float = 10.0
    scene_dir: Path | None = None  # where the classic scenes are (renderer: scenes/classic.py)
    # A sweep's grid points instead of `denoisers`: [{"label", "method", "values": {name: parsed value}}].
    variants: list[dict] | None = None
    command: str | None = None  # what results.json records as the command (default: the `run` command)
    metrics: list[str] = field(default_factory=list)  # optional metrics switched on with --metrics +NAME
    lock_timeout: float | None = None  # seconds to wait for another process rendering the same sequence
    ratio: tuple[str, str] = DEFAULT_RATIO  # the report's device-time ratio A/B
    ratio_given: bool = False  # --ratio named it: both methods must then be run
    metrics_workers: int | None = None  # processes scoring frames; None: one per CPU, 1: in this process
    emission: str = "separate"  # EMISSION_MODES: the `emission` parameter of every method that has one
    columns: list[str] | None = None  # the reports' summary-table metrics (None: reports.model.COMPACT)
    exr: str = "half"  # the output EXRs: half, float or none (methods.EXR_MODES)
    block_grid: str | None = DEFAULT_BLOCK_GRID  # whose grid blockiness uses for methods without one; None: none


def warn(msg: str) -> None:
    print(f"denoisebench: warning: {msg}", file=sys.stderr)


def parse_params(items: list[str], methods: list[str]) -> dict[str, dict[str, str]]:
    """Split `--param method.name=value` items into {method: {name: text}}; a parameter given twice
    keeps its last value, with a warning naming the one dropped."""
    out: dict[str, dict[str, str]] = {}
    for item in items:
        m = re.fullmatch(r"\s*([A-Za-z0-9_\-]+)\.([A-Za-z0-9_]+)\s*=(.*)", item)
        if not m:
            raise InputError(f"--param {item!r}: expected METHOD.NAME=VALUE, e.g. {EXAMPLE_PARAM}")
        meth, name, value = m.group(1), m.group(2), m.group(3).strip()
        if meth not in methods:
            raise InputError(f"--param {item!r}: {meth!r} is not among the denoisers run; run: {', '.join(methods)}")
        given = out.setdefault(meth, {})
        if name in given:
            warn(f"--param {meth}.{name} given twice: {value!r} is used, {given[name]!r} dropped")
        given[name] = value
    return out


def resolve_params(cls: type, texts: dict[str, str]) -> dict[str, Any]:
    """Parse and validate one method's --param texts against its declared parameters."""
    known = {p.name: p for p in getattr(cls, "params", ())}
    values = {}
    for name, text in texts.items():
        p = known.get(name)
        if p is None:
            valid = ", ".join(known) or "(none)"
            raise InputError(f"{cls.name}: unknown parameter {name!r}; valid: {valid}")
        try:
            values[name] = p.parse(text)
        except InputError as e:
            raise InputError(f"--param {cls.name}.{name}={text}: {e} (default {p.describe()['default']})") from None
    return cls.resolve(values)
