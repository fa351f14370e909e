"""The options of `run` and `sweep`, declared once: argparse, RunConfig and the recorded command
(results.json `command`) are all generated from `RUN_OPTIONS`, so the recorded command reproduces
the run (tests/test_run.py re-runs it and gets the same reuse keys)."""
from __future__ import annotations

import shlex
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable

from denoisebench.core.errors import InputError

from .config import EMISSION_MODES, RunConfig
from .defaults import CACHE_HELP, DEFAULT_BLOCK_GRID, DEFAULT_DENOISERS, DEFAULT_RATIO, EXAMPLE_PARAM

_DEFAULTS = {f.name: (f.default_factory() if callable(f.default_factory) else f.default)  # type: ignore[misc]
             for f in fields(RunConfig)}


@dataclass(frozen=True)
class Option:
    """One command-line option and the RunConfig field(s) it fills.

    to_cfg: the parsed argparse value -> {field: value} (default: {field: value}, nothing when the
    option was not given); show: the config -> the option's tokens in the recorded command (default:
    the flag and str(value) when the field differs from RunConfig's default); record False leaves it
    out of the recorded command (where the result goes, progress bars)."""

    flag: str
    field: str | None
    help: str
    metavar: str | None = None
    type: Callable | None = None
    choices: tuple | None = None
    action: str | None = None
    default: Any = None
    group: str | None = None
    to_cfg: Callable[[Any], dict] | None = None
    show: Callable[[RunConfig], list[str]] | None = None
    record: bool = True
    run_only: bool = False  # `run` has it, `sweep` (whose grid names the methods) does not

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")

    def config(self, value) -> dict:
        if self.to_cfg is not None:
            return self.to_cfg(value)
        if self.field is None or value is None:
            return {}
        return {self.field: value}

    def tokens(self, cfg: RunConfig) -> list[str]:
        if not self.record:
            return []
        if self.show is not None:
            return self.show(cfg)
        v = getattr(cfg, self.field)
        if v == _DEFAULTS[self.field] or v is None:
            return []
        if isinstance(v, bool):
            return [self.flag]
        if isinstance(v, float):
            return [self.flag, f"{v:g}"]
        return [self.flag, str(v)]


def _split(text: str | None) -> list[str] | None:
    return None if text is None else [s for s in (t.strip() for t in text.split(",")) if s]


def _joined(flag: str, field: str, always: bool = False) -> Callable[[RunConfig], list[str]]:
    def show(cfg: RunConfig) -> list[str]:
        v = getattr(cfg, field)
        if v is None or (not always and list(v) == list(_DEFAULTS[field] or [])):
            return []
        return [flag, ",".join(v)]
    return show


def _repeated(flag: str, field: str) -> Callable[[RunConfig], list[str]]:
    return lambda cfg: [t for v in getattr(cfg, field) for t in (flag, str(v))]


def _frames(n):
    if n is not None and n < 1:
        raise InputError(f"--frames must be at least 1, got {n}")
    return {} if n is None else {"frames": n}


def _size(text):
    if text is None:
        return {}
    from denoisebench.renderer.presets import parse_size

    return {"size": parse_size(text, "--size")}


def _ratio(text):
    if text is None:
        return {}
    from .bench import parse_ratio

    return {"ratio": parse_ratio(text), "ratio_given": True}


def _metrics(text):
    if not text:
        return {}
    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if not t.startswith("+") or len(t) < 2]
    if bad:
        raise InputError(f"--metrics {text!r}: expected +NAME[,+NAME], e.g. +cvvdp")
    return {"metrics": list(dict.fromkeys(t[1:] for t in items))}


def _columns(text):
    if not text:
        return {}
    from denoisebench.reports.model import check_columns

    return {"columns": check_columns([c.strip() for c in text.split(",") if c.strip()])}


def _block_grid(text):
    t = text.strip()
    return {"block_grid": None if t.lower() == "none" else t}


RUN_OPTIONS: tuple[Option, ...] = (
    Option("--denoisers", "denoisers", "comma-separated registry names, run in this order (default: %(default)s)",
           default=",".join(DEFAULT_DENOISERS), to_cfg=lambda v: {"denoisers": _split(v) or []},
           show=_joined("--denoisers", "denoisers", always=True), run_only=True),
    Option("--scenes", "scenes", "comma-separated built-in scene names or scene files: Mitsuba .xml, glTF "
           ".gltf/.glb, scene spec .toml (default: the preset's default scenes)",
           to_cfg=lambda v: {} if v is None else {"scenes": _split(v)}, show=_joined("--scenes", "scenes")),
    Option("--scene-dir", "scene_dir", "where the classic scenes are (default: $DENOISEBENCH_SCENES, else "
           "../shared/scenes beside the repository)", metavar="DIR", type=Path),
    Option("--preset", "preset", "render preset: smoke, quick, hd or paper (default: %(default)s)",
           default="quick", show=lambda cfg: ["--preset", cfg.preset]),
    Option("--param", "params", f"override a denoiser parameter, e.g. {EXAMPLE_PARAM} (repeatable)",
           metavar="METHOD.NAME=VALUE", action="append", default=[], to_cfg=lambda v: {"params": list(v)},
           show=_repeated("--param", "params")),
    Option("--device", "device", "OpenCL device: gpu, cpu, platform:device or a name substring"),
    Option("--cache", "cache", CACHE_HELP, type=Path),
    Option("--sequence", "sequences", "run on an existing sequence directory (rendered or imported); repeatable",
           metavar="PATH", action="append", default=[], type=Path, to_cfg=lambda v: {"sequences": list(v)},
           show=_repeated("--sequence", "sequences")),
    Option("--out", "out", "result directory (default: a new timestamped folder under results/)", type=Path,
           record=False),
    Option("--force", "force", "replace an existing result in --out", action="store_true", record=False),
    Option("--frames", "frames", "override the preset's frame count", type=int, to_cfg=_frames),
    Option("--size", "size", "override the preset's resolution, WxH", to_cfg=_size,
           show=lambda cfg: [] if cfg.size is None else ["--size", f"{cfg.size[0]}x{cfg.size[1]}"]),
    Option("--exposure", "exposure", "display exposure in EV for metrics and previews (default 0)", type=float,
           default=0.0),
    Option("--tonemap", "tonemap", "display tonemap: clamp, reinhard or aces (default: clamp)", default="clamp"),
    Option("--warmup", "warmup", "frames excluded from the summaries (default: %(default)s)", type=int, default=5),
    Option("--no-reuse", "reuse", "recompute every method even when an identical earlier run is stored in the cache",
           action="store_true", to_cfg=lambda v: {"reuse": not v},
           show=lambda cfg: [] if cfg.reuse else ["--no-reuse"]),
    Option("--ratio", "ratio", "the report quotes the median device-time ratio of method A over B, both run "
           f"(default: {'/'.join(DEFAULT_RATIO)} when both run)", metavar="A/B", to_cfg=_ratio,
           show=lambda cfg: ["--ratio", "/".join(cfg.ratio)] if cfg.ratio_given else []),
    Option("--no-progress", "progress", "no progress bars", action="store_true",
           to_cfg=lambda v: {"progress": not v}, record=False),
    Option("--json", None, "also write the summary (every metric, rank and status) as JSON for a CI "
           "(docs/FORMAT.md)", metavar="FILE", type=Path, record=False),
    Option("--columns", "columns", "the summary table's metrics, e.g. psnr,ssim,flip_ldr,time_ms (at most 9; the "
           "rest go under 'More metrics'; `denoisebench report --columns` changes them later)", metavar="KEY[,KEY]",
           to_cfg=_columns, show=_joined("--columns", "columns")),
    Option("--exr", "exr", "output EXRs as half floats, zip-compressed (default; metrics are computed on the "
           "float32 output first), or as float32", choices=("half", "float"), default="half", group="exr",
           show=lambda cfg: {"none": ["--no-exr"], "float": ["--exr", "float"]}.get(cfg.exr, [])),
    Option("--no-exr", "exr", "write no output EXRs: only the PNG previews and the metrics", action="store_true",
           group="exr", to_cfg=lambda v: {"exr": "none"} if v else {}, show=lambda cfg: []),
    Option("--emission", "emission", "separate: every method takes the emission out before filtering and adds it "
           "back (default); filter: the emission is filtered with the rest, as the published filters do",
           choices=EMISSION_MODES, default="separate"),
    Option("--block-grid", "block_grid", "the block grid on which blockiness is measured for the methods that "
           "work on no blocks of their own: that method's, with this run's parameters for it (default: "
           "%(default)s); none measures it only for methods with blocks", metavar="METHOD",
           default=DEFAULT_BLOCK_GRID, to_cfg=_block_grid,
           show=lambda cfg: [] if cfg.block_grid == DEFAULT_BLOCK_GRID else ["--block-grid", cfg.block_grid or "none"]),
    Option("--metrics", "metrics", "switch on optional metrics: +cvvdp (ColorVideoVDP, extra [vdp]; minutes of "
           "CPU per sequence)", metavar="+NAME[,+NAME]", to_cfg=_metrics,
           show=lambda cfg: ["--metrics", ",".join("+" + m for m in cfg.metrics)] if cfg.metrics else []),
)
"""`run`'s options in --help order; RENDER_OPTIONS follow."""

RENDER_OPTIONS: tuple[Option, ...] = (
    Option("--ref-ceiling", "ref_ceiling", "render reference chunks until the halves' noise ceiling reaches DB (the "
           "spp is the cap)", metavar="DB", type=float),
    Option("--workers", "workers", "render references (and, in run, score the frames) on a local Dask cluster of N "
           "worker processes", metavar="N",
           type=int, group="cluster"),
    Option("--scheduler", "scheduler", "render references (and, in run, score the frames) on a running Dask cluster "
           "(`dask scheduler`, "
           "`dask worker ADDRESS`)", metavar="ADDRESS", group="cluster"),
    Option("--scheduler-timeout", "scheduler_timeout", "seconds to wait for the scheduler and its first worker "
           "(default %(default)s)", metavar="S", type=float, default=10.0),
    Option("--lock-timeout", "lock_timeout", "when another process is rendering the same sequence, wait at most S "
           "seconds for it (default: wait until it finishes)", metavar="S", type=float, record=False),
)
"""The reference options `render` and `run` share."""


def add_arguments(p, options, helps: dict | None = None) -> None:
    """The options as argparse arguments (mutually exclusive where they share a `group`); `helps`
    replaces the help of some flags (sweep's --size takes a list)."""
    groups: dict = {}
    for o in options:
        if o.group and o.group not in groups:
            groups[o.group] = p.add_mutually_exclusive_group()
        target = groups[o.group] if o.group else p
        kw: dict = {"help": (helps or {}).get(o.flag, o.help)}
        for key in ("metavar", "choices", "action"):
            if getattr(o, key) is not None:
                kw[key] = getattr(o, key)
        if o.type is not None and o.action != "store_true":
            kw["type"] = o.type
        if o.action != "store_true":
            kw["default"] = list(o.default) if isinstance(o.default, list) else o.default
        target.add_argument(o.flag, **kw)


def run_options(command: str = "run") -> tuple[Option, ...]:
    return tuple(o for o in RUN_OPTIONS + RENDER_OPTIONS if command == "run" or not o.run_only)


def config(args, command: str = "run", **over) -> RunConfig:
    """A RunConfig from parsed arguments; `over` replaces fields (sweep's sizes and methods)."""
    values: dict = {}
    for o in run_options(command):
        if o.field in over or not hasattr(args, o.dest):
            continue
        values.update(o.config(getattr(args, o.dest)))
    values.update(over)
    return RunConfig(**values)


def command_line(cfg: RunConfig, command: str = "run", head: list[str] | tuple = ()) -> str:
    """The command that reproduces `cfg` (results.json `command`): every recorded option that differs
    from its default, shell-quoted."""
    parts = ["denoisebench", command, *head]
    for o in run_options(command):
        parts += o.tokens(cfg)
    return shlex.join(parts)
