"""The plan of a run: every input a user can get wrong is checked before anything is rendered,
then the output folder is chosen and created."""
from __future__ import annotations

import datetime as _dt
import json
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from denoisebench.denoisers import registry
from denoisebench.renderer import api
from denoisebench.core.atomic import free_bytes, size_text
from denoisebench.core.sequence import Sequence
from denoisebench.reports.schema import RESULTS

from .config import EMISSION_MODES, OPTIONAL_METRICS, PRESETS, RunConfig, parse_params, resolve_params, warn
from denoisebench.core.errors import InputError
from .outpaths import Staging, check_out_dir

SCENE_FILES = (".xml", ".gltf", ".glb", ".toml")


def default_out(root: Path) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(root) / stamp
    n = 2
    while out.exists():
        out = Path(root) / f"{stamp}-{n}"
        n += 1
    return out


def check_out(cfg: RunConfig) -> Path:
    """The result folder `run` will write: refused when it holds files (unless --force) or cannot be made."""
    out = Path(cfg.out) if cfg.out is not None else default_out(cfg.results_root)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not cfg.force:
        what = "a result" if (out / RESULTS).exists() else "files"
        raise InputError(f"--out {out}: already holds {what}; pass --force to replace it or choose another --out")
    return out


def prepare_out(cfg: RunConfig) -> Path:
    """check_out, then the folder itself created (and an earlier result in it removed with --force)."""
    out = check_out(cfg)
    if out.is_dir() and any(out.iterdir()):
        clear_result(out)
    check_out_dir(out, "output directory", "; choose another with --out")
    return out


def clear_result(out: Path) -> None:
    """--force: remove what an earlier run wrote, so nothing stale mixes into the new result."""
    old = _load_json(out / RESULTS)
    scene_dirs = [s.get("dir") for s in old.get("scenes", [])] if isinstance(old, dict) else []
    for d in scene_dirs:
        if d and (out / d).is_dir() and (out / d).resolve().parent == out.resolve():
            shutil.rmtree(out / d)
    for f in (RESULTS, "metrics.json", "metrics.csv", "report.html", "report.md", "run.log"):
        (out / f).unlink(missing_ok=True)


def _load_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


@dataclass
class Plan:
    out: Path
    methods: list[str]
    classes: dict[str, Any]  # name -> class, or the Exception that stopped it loading
    params: dict[str, dict[str, Any]]
    scenes: list[str]
    sequences: list[Path]
    skipped: dict[str, str] = field(default_factory=dict)  # name -> why it cannot run here (missing extra)
    origin: dict[str, str] = field(default_factory=dict)  # label -> registry name
    dirs: dict[str, str] = field(default_factory=dict)  # label -> output folder name inside each scene
    fixed: dict[str, set] = field(default_factory=dict)  # label -> the parameters the user set (no fallback)
    grid: tuple | None = None  # (name, class, resolved values) of the method whose block grid others use
    staging: Staging | None = None  # `out` is its hidden folder; commit() moves the result to --out


def _unavailable(cls) -> str | None:
    check = getattr(cls, "unavailable", None)
    if isinstance(cls, Exception) or check is None:
        return None
    try:
        return check()
    except Exception as e:  # a broken check is a reason too, never the end of the run
        return f"availability check failed: {type(e).__name__}: {e}"


def plan(cfg: RunConfig, create_out: bool = True) -> Plan:
    """Check every input; then (unless create_out is False) create the output directory."""
    if cfg.preset not in PRESETS:
        raise InputError(f"unknown preset {cfg.preset!r}; valid: {', '.join(PRESETS)}")
    if cfg.warmup < 0:
        raise InputError(f"--warmup must be >= 0, got {cfg.warmup}")
    if cfg.emission not in EMISSION_MODES:
        raise InputError(f"--emission {cfg.emission!r}: choose {' or '.join(EMISSION_MODES)}")
    if "cvvdp" in cfg.metrics and cfg.exr != "float":
        # ColorVideoVDP reads the output EXRs: it gets them in float32, as every other metric sees the output.
        if cfg.exr == "none":
            raise InputError("--metrics +cvvdp reads the output EXRs: drop --no-exr")
        cfg.exr = "float"
    for m in cfg.metrics:
        if m not in OPTIONAL_METRICS:
            raise InputError(f"--metrics: unknown optional metric {m!r}; valid: "
                             f"{', '.join('+' + n for n in OPTIONAL_METRICS)}")
    variants = cfg.variants or []
    # `methods` are the run's labels; `origin` maps each to its registry name (the same unless sweeping).
    if variants:
        methods = [v["label"] for v in variants]
        origin = {v["label"]: v["method"] for v in variants}
    else:
        named = [m.strip() for m in cfg.denoisers if m.strip()]
        methods = list(dict.fromkeys(named))
        _warn_duplicates("--denoisers", named)
        origin = {m: m for m in methods}
    if not methods:
        raise InputError(f"no denoisers given; valid: {', '.join(registry.names())}")
    known = registry.names()
    for m in dict.fromkeys(origin.values()):
        if m not in known:
            raise InputError(f"unknown denoiser {m!r}; valid: {', '.join(known)}")
    loaded: dict[str, Any] = {}
    for m in dict.fromkeys(origin.values()):
        try:
            loaded[m] = registry.get(m)
        except Exception as e:  # a broken plugin is a recorded failure, not the end of the run
            loaded[m] = e
    classes = {label: loaded[origin[label]] for label in methods}
    texts = parse_params(cfg.params, list(dict.fromkeys(origin.values())))
    if cfg.ratio_given:
        run_names = set(methods) | set(origin.values())
        for name in cfg.ratio:
            if name not in run_names:
                raise InputError(f"--ratio {'/'.join(cfg.ratio)}: {name!r} is not among the denoisers run "
                                 f"({', '.join(methods)})")
    fixed_values = {m: ({} if isinstance(cls, Exception) else resolve_params(cls, texts.get(m, {})))
                    for m, cls in loaded.items()}
    params: dict[str, dict[str, Any]] = {}
    fixed: dict[str, set] = {}
    for label in methods:
        cls = classes[label]
        if isinstance(cls, Exception):
            if texts.get(origin[label]):
                raise InputError(f"--param {origin[label]}.*: denoiser {origin[label]!r} failed to load ({cls})")
            params[label] = {}
            continue
        chosen = next((v["values"] for v in variants if v["label"] == label), {})
        explicit = {k: val for k, val in fixed_values[origin[label]].items()
                    if k in texts.get(origin[label], {})}
        fixed[label] = set(explicit) | set(chosen)
        # The run's emission convention, for every method that has the switch and was not told otherwise.
        conv = {"emission": cfg.emission == "separate"} if any(q.name == "emission" for q in cls.params) else {}
        params[label] = cls.resolve({**conv, **explicit, **chosen})

    grid = _grid_method(cfg, loaded, params)
    for label in methods:
        if not isinstance(classes[label], Exception):
            _check_grid(label, classes[label], params[label])

    sequences = [Path(p) for p in cfg.sequences]
    for p in sequences:
        Sequence(p)  # raises InputError naming the problem
    if cfg.scenes is None:
        scenes = [] if sequences else list(_default_scenes(cfg.preset, cfg.scene_dir))
    else:
        named = [s.strip() for s in cfg.scenes if s.strip()]
        scenes = list(dict.fromkeys(named))
        _warn_duplicates("--scenes", named)
        valid = _scene_names()
        for s in scenes:
            is_file = s.lower().endswith(SCENE_FILES)
            if s not in valid and not is_file:
                raise InputError(f"unknown scene {s!r}; valid: {', '.join(valid)} or a path to a "
                                 f"{'/'.join(SCENE_FILES)} file")
            if is_file and not Path(s).is_file():
                raise InputError(f"scene file {s} not found")
            _check_assets(s, cfg.scene_dir)
    if not scenes and not sequences:
        raise InputError(f"no scenes or sequences to run; valid scenes: {', '.join(_scene_names())}")
    opened = [Sequence(p) for p in sequences]
    for q in opened:
        q.check_files()  # a missing, empty or wrong-size frame is refused before anything is written
    counts = [len(q) for q in opened]
    pixel_frames = sum(q.width * q.height * len(q) for q in opened)
    if scenes:
        # Size, frame count and memory are checked here, before the output folder exists.
        s = api.settings_for(cfg.preset, frames=cfg.frames, size=cfg.size, ref_ceiling=cfg.ref_ceiling)
        counts.append(s.frames)
        pixel_frames += len(scenes) * s.width * s.height * s.frames
    api.check_executor(cfg.workers, cfg.scheduler, cfg.scheduler_timeout)  # even when nothing renders
    skipped = {m: why for m in methods if (why := _unavailable(classes[m])) is not None}
    dirs: dict[str, str] = {}
    for m in methods:  # labels that slug alike still get their own folders
        d, n = slugify(m), 2
        while d in dirs.values():
            d, n = f"{slugify(m)}-{n}", n + 1
        dirs[m] = d
    if cfg.warmup >= min(counts):
        raise InputError(f"--warmup {cfg.warmup} leaves no frame to summarise: the shortest sequence has "
                         f"{min(counts)} frame(s); use a smaller --warmup")
    final = check_out(cfg) if create_out else None
    if final is not None:
        _check_space(final, pixel_frames, len(methods) - len(skipped))
    staging = Staging(final) if final is not None else None
    return Plan(out=staging.dir if staging else None, methods=methods, classes=classes, params=params, scenes=scenes,
                sequences=sequences, skipped=skipped, origin=origin, dirs=dirs, fixed=fixed, staging=staging,
                grid=grid)


def _check_grid(label: str, cls, values: dict):
    """A method's own block grid (a plugin's broken hook is one line, before anything runs)."""
    hook = getattr(cls, "block_grid", None)  # a plugin need not derive from Denoiser
    try:
        return None if hook is None else hook(values, 64, 64)
    except Exception as e:
        raise InputError(f"{label}: its block_grid() failed: {type(e).__name__}: {e}") from None


def _grid_method(cfg: RunConfig, loaded: dict, params: dict) -> tuple | None:
    """--block-grid: the method (and its values: this run's when it runs, else its defaults) whose grid
    the methods without blocks are scored on."""
    name = cfg.block_grid
    if name is None:
        return None
    if name not in registry.names():
        raise InputError(f"--block-grid {name!r}: unknown denoiser; valid: {', '.join(registry.names())} or none")
    cls = loaded.get(name)
    if cls is None:
        try:
            cls = registry.get(name)
        except Exception as e:
            raise InputError(f"--block-grid {name}: the denoiser failed to load ({e})") from None
    if isinstance(cls, Exception):
        raise InputError(f"--block-grid {name}: the denoiser failed to load ({cls})")
    values = params[name] if name in params else cls.resolve({})
    if _check_grid(name, cls, values) is None:
        raise InputError(f"--block-grid {name}: {name} works on no block grid; name a method that does, or none")
    return name, cls, values


# Bytes a result needs per pixel and frame, at least (what compression leaves of the raw sizes, about
# half): per method the EXR output and three PNGs (21 raw), per scene the two previews (6) and the shared
# reference side of the metrics while the scene runs (about 90, docs/METRICS.md).
OUTPUT_BYTES = {"method": 10, "scene": 48}


def _check_space(out: Path, pixel_frames: int, methods: int) -> None:
    """Refuse a run whose result clearly cannot fit where it is written (renders check their own)."""
    need = pixel_frames * (methods * OUTPUT_BYTES["method"] + OUTPUT_BYTES["scene"])
    free = free_bytes(out)
    if free is not None and need > free:
        raise InputError(f"--out {out}: the result needs at least about {size_text(need)} of disk space and "
                         f"{size_text(free)} is free there; free some space or choose another --out")


def _warn_duplicates(option: str, named: list[str]) -> None:
    twice = [n for n in dict.fromkeys(named) if named.count(n) > 1]
    if twice:
        warn(f"{option} names {', '.join(twice)} more than once; each runs once")


def _scene_names() -> list[str]:
    return list(api.scene_names())


def _check_assets(scene: str, scene_dir) -> None:
    missing = api.missing_assets(scene, scene_dir)
    if missing:
        raise InputError(missing)


def _default_scenes(preset: str, scene_dir) -> list[str]:
    return list(api.default_scenes(preset, scene_dir))


def slugify(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.\-]+", "-", str(name)).strip("-.") or "scene"
    return s
