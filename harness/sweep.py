"""Parameter sweeps: a grid of denoiser parameters run through the same pipeline as `run`.

Each grid point is one method with some parameters changed, run under a label such as
`bmfr[block_size=16]`; for each size the whole grid is one ordinary run (cache, reuse,
failures, report and viewer as usual) in OUT/<size>/. sweep.json ties them together and
the sweep report (reports/sweep.py) plots every metric and the per-stage device time
against each parameter. Layout in docs/FORMAT.md, "Sweeps".
"""
from __future__ import annotations

import datetime as _dt
import itertools
import re
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .defaults import EXAMPLE_AXIS
from denoisebench.core.errors import InputError

MAX_POINTS = 64  # a larger grid needs --yes
FORM = f"METHOD.PARAM=V1,V2,... (e.g. {EXAMPLE_AXIS}; a set parameter takes default, +a, -a or a+b)"


@dataclass
class Axis:
    method: str
    param: str
    values: list[Any]
    texts: list[str]


@dataclass
class Grid:
    axes: list[Axis]
    points: list[dict] = field(default_factory=list)  # {"label", "method", "values"}

    def methods(self) -> list[str]:
        return list(dict.fromkeys(a.method for a in self.axes))


def _bad(spec: str, why: str) -> InputError:
    return InputError(f"grid {spec!r}: {why}; form: {FORM}")


def _set_value(p, text: str, spec: str) -> tuple:
    """A set-valued parameter: `default`, `+a+b` / `-a` relative to the default, or `a+b` exactly."""
    t = text.strip()
    if t == "default":
        return tuple(p.default)
    if t[:1] in "+-":
        out = list(p.default)
        for sign, name in re.findall(r"([+-])([^+-]+)", t):
            name = name.strip()
            if sign == "+" and name not in out:
                out.append(name)
            elif sign == "-":
                if name not in out:
                    raise _bad(spec, f"{name!r} is not in the default {'+'.join(p.default)}")
                out.remove(name)
        return tuple(out)
    return tuple(s.strip() for s in t.split("+") if s.strip())


def parse_axis(spec: str) -> Axis:
    from denoisebench.denoisers import registry

    m = re.fullmatch(r"\s*([A-Za-z0-9_\-]+)\.([A-Za-z0-9_]+)\s*=(.*)", spec)
    if not m:
        raise _bad(spec, "not a grid axis")
    method, name, rest = m.group(1), m.group(2), m.group(3)
    known = registry.names()
    if method not in known:
        raise _bad(spec, f"unknown method {method!r} (valid: {', '.join(known)})")
    try:
        cls = registry.get(method)
    except InputError as e:
        raise _bad(spec, str(e)) from None
    params = {p.name: p for p in getattr(cls, "params", ())}
    if name not in params:
        raise _bad(spec, f"{method} has no parameter {name!r} (valid: {', '.join(params) or 'none'})")
    p = params[name]
    texts = [t.strip() for t in rest.split(",")]
    if not rest.strip() or any(not t for t in texts):
        raise _bad(spec, "empty value list" if not rest.strip() else "empty value in the list")
    values = []
    for t in texts:
        v = _set_value(p, t, spec) if p.kind is tuple else t  # a set's +a/-a form is checked there
        try:
            v = p.validate(v if p.kind is tuple else p.parse(v), method)
        except InputError as e:
            raise _bad(spec, f"{e} (type {p.kind.__name__}, default {p.describe()['default']})") from None
        if v in values:
            raise _bad(spec, f"value {t!r} is listed twice")
        values.append(v)
    return Axis(method, name, values, texts)


def parse_grid(specs: list[str]) -> Grid:
    """Axes per method; each method's points are the product of its own axes (other methods keep defaults)."""
    if not specs:
        raise InputError(f"no grid given; form: {FORM}")
    axes = [parse_axis(s) for s in specs]
    seen = set()
    for a in axes:
        if (a.method, a.param) in seen:
            raise InputError(f"grid axis {a.method}.{a.param} is given twice; form: {FORM}")
        seen.add((a.method, a.param))
    grid = Grid(axes)
    for method in grid.methods():
        mine = [a for a in axes if a.method == method]
        for combo in itertools.product(*(range(len(a.values)) for a in mine)):
            values = {a.param: a.values[i] for a, i in zip(mine, combo)}
            # labelled with the values as given ("features=+depth"), which are short and unique per axis
            label = f"{method}[{' '.join(f'{a.param}={a.texts[i]}' for a, i in zip(mine, combo))}]"
            grid.points.append({"label": label, "method": method, "values": values})
    return grid


def sizes_from(text: str | None) -> list[tuple[int, int] | None]:
    from denoisebench.renderer.presets import parse_size

    if text is None:
        return [None]
    parts = [t.strip() for t in text.split(",")]
    if any(not t for t in parts):
        raise InputError(f"--size {text!r}: expected WxH[,WxH...], e.g. 320x180,1280x720")
    out = [parse_size(t, "--size") for t in parts]
    if len(set(out)) != len(out):
        raise InputError(f"--size {text!r}: a size is listed twice")
    return out


def size_dir(size, cfg) -> str:
    """OUT/<this>/ holds the run at one size: WxH, else the preset's name (or "sequences" for given sequences)."""
    if size is not None:
        return f"{size[0]}x{size[1]}"
    return cfg.preset if cfg.scenes is not None or not cfg.sequences else "sequences"


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


def execute(cfg, grid: Grid, sizes: list, command: str) -> Path:
    """Run the grid at every size; returns the sweep directory (with sweep.json and the sweep report)."""
    from denoisebench.reports.schema import SWEEP, Sweep, find_sweep, write_sweep
    from denoisebench.reports.sweep import write_sweep_reports

    from . import pipeline
    from .plan import default_out, plan, prepare_out

    out = Path(cfg.out) if cfg.out is not None else default_out(cfg.results_root)
    doc = Sweep(  # format and version: stamped by reports.schema.write_sweep
        created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        command=command,
        axes=[{"method": a.method, "param": a.param, "values": [_plain(v) for v in a.values], "texts": a.texts}
              for a in grid.axes],
        points=[{"label": p["label"], "method": p["method"], "values": {k: _plain(v) for k, v in p["values"].items()}}
                for p in grid.points],
        runs=[{"size": None if s is None else list(s), "dir": size_dir(s, cfg)} for s in sizes],
    ).as_dict()
    # Every input is checked before anything is rendered or removed (unknown scenes, params, preset ...).
    plan(replace(cfg, variants=grid.points), create_out=False)
    old = find_sweep(out) if out.is_dir() else None
    if not (old is not None and all(old.get(k) == doc[k] for k in ("axes", "points", "runs"))):
        # Not an earlier, interrupted or finished, run of the same grid in `out` (which goes on there).
        prepare_out(replace(cfg, out=out))  # refuses a non-empty folder without --force
        for run in (old or {}).get("runs", []):  # --force over another sweep: its runs go too
            d = out / str(run.get("dir", ""))
            if run.get("dir") and d.is_dir() and d.resolve().parent == out.resolve():
                shutil.rmtree(d)
        (out / SWEEP).unlink(missing_ok=True)
    write_sweep(out, doc)
    for run in doc["runs"]:
        size = tuple(run["size"]) if run["size"] else None
        sub = replace(cfg, out=out / run["dir"], size=size, variants=grid.points, force=True,
                      command=command + (f"  # size {run['dir']}" if len(sizes) > 1 else ""))
        pipeline.execute(sub)
    write_sweep_reports(out)
    return out

