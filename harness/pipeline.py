"""The end-to-end benchmark: sequences -> denoisers -> EXR outputs and previews -> metrics -> reports.

Data flows one way and frames stream: for each sequence and each method, frames
are read, denoised, written and scored one at a time, so memory holds one frame
per method in flight, never whole sequences.

Results layout (docs/FORMAT.md, "Denoiser outputs and results"):

    OUT/results.json                 what ran, with which settings, and how it went
    OUT/metrics.json, metrics.csv    the metrics (metrics.io)
    OUT/report.html, report.md       the reports (reports/)
    OUT/<scene>/input/NNNN.png       noisy 1-spp input preview
    OUT/<scene>/reference/NNNN.png   reference preview
    OUT/<scene>/<method>/exr/NNNN.exr    denoised linear RGB
    OUT/<scene>/<method>/png/NNNN.png    preview (shared display transform)
    OUT/<scene>/<method>/flip/NNNN.png   LDR-FLIP error map (magma, 0..1)
    OUT/<scene>/<method>/relmse/NNNN.png relMSE heat map (magma, log10 1e-4..1)
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import re
import shutil
import subprocess
import tempfile
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from denoisebench import source_checkout
from denoisebench.reports.schema import RESULTS

from .errors import InputError
from .outpaths import check_out_dir

DEFAULT_DENOISERS = ("noisy", "accumulate", "bmfr", "svgf", "gf")
OPTIONAL_METRICS = ("cvvdp",)  # off by default: minutes of CPU per sequence (docs/METRICS.md)
PRESETS = ("smoke", "quick", "hd", "paper")
SCENE_FILES = (".xml", ".gltf", ".glb", ".toml")
REPO = Path(__file__).resolve().parents[1]
SHARED_PREFIX = ".shared-"  # a scene's scratch folder of reference-side metric work (metrics/shared.py)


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
    ratio: tuple[str, str] = ("bmfr", "svgf")  # the report's device-time ratio A/B
    metrics_workers: int | None = None  # processes scoring frames; None: one per CPU, 1: in this process


# ---------------------------------------------------------------------------------------
# Validation: everything a user can get wrong is checked before anything is rendered.


def parse_params(items: list[str], methods: list[str]) -> dict[str, dict[str, str]]:
    """Split `--param method.name=value` items into {method: {name: text}}."""
    out: dict[str, dict[str, str]] = {}
    for item in items:
        m = re.fullmatch(r"\s*([A-Za-z0-9_\-]+)\.([A-Za-z0-9_]+)\s*=(.*)", item)
        if not m:
            raise InputError(f"--param {item!r}: expected METHOD.NAME=VALUE, e.g. bmfr.block_size=16")
        meth, name, value = m.group(1), m.group(2), m.group(3).strip()
        if meth not in methods:
            raise InputError(f"--param {item!r}: {meth!r} is not among the denoisers run; run: {', '.join(methods)}")
        out.setdefault(meth, {})[name] = value
    return out


def resolve_params(cls: type, texts: dict[str, str]) -> dict[str, Any]:
    """Parse and validate one method's --param texts against its declared parameters."""
    from denoisebench.denoisers.errors import InputError as DenoiserInputError

    known = {p.name: p for p in getattr(cls, "params", ())}
    values = {}
    for name, text in texts.items():
        p = known.get(name)
        if p is None:
            valid = ", ".join(known) or "(none)"
            raise InputError(f"{cls.name}: unknown parameter {name!r}; valid: {valid}")
        try:
            values[name] = p.parse(text)
        except DenoiserInputError as e:
            raise InputError(f"--param {cls.name}.{name}={text}: {e} (default {p.describe()['default']})") from None
    return cls.resolve(values)


def default_out(root: Path) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(root) / stamp
    n = 2
    while out.exists():
        out = Path(root) / f"{stamp}-{n}"
        n += 1
    return out


def prepare_out(cfg: RunConfig) -> Path:
    out = Path(cfg.out) if cfg.out is not None else default_out(cfg.results_root)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not cfg.force:
            what = "a result" if (out / RESULTS).exists() else "files"
            raise InputError(f"--out {out}: already holds {what}; pass --force to replace it or choose another --out")
        _clear_result(out)
    check_out_dir(out, "output directory", "; choose another with --out")
    return out


def _clear_result(out: Path) -> None:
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
    from denoisebench.denoisers import registry

    if cfg.preset not in PRESETS:
        raise InputError(f"unknown preset {cfg.preset!r}; valid: {', '.join(PRESETS)}")
    if cfg.warmup < 0:
        raise InputError(f"--warmup must be >= 0, got {cfg.warmup}")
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
        methods = list(dict.fromkeys(m.strip() for m in cfg.denoisers if m.strip()))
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
    fixed = {m: ({} if isinstance(cls, Exception) else resolve_params(cls, texts.get(m, {})))
             for m, cls in loaded.items()}
    params: dict[str, dict[str, Any]] = {}
    for label in methods:
        cls = classes[label]
        if isinstance(cls, Exception):
            if texts.get(origin[label]):
                raise InputError(f"--param {origin[label]}.*: denoiser {origin[label]!r} failed to load ({cls})")
            params[label] = {}
            continue
        chosen = next((v["values"] for v in variants if v["label"] == label), {})
        explicit = {k: val for k, val in fixed[origin[label]].items()
                    if k in texts.get(origin[label], {})}
        params[label] = cls.resolve({**explicit, **chosen})

    from denoisebench.renderer.sequence import Sequence

    sequences = [Path(p) for p in cfg.sequences]
    for p in sequences:
        Sequence(p)  # raises InputError naming the problem
    if cfg.scenes is None:
        scenes = [] if sequences else list(_default_scenes(cfg.preset, cfg.scene_dir))
    else:
        scenes = list(dict.fromkeys(s.strip() for s in cfg.scenes if s.strip()))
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
    counts = [len(Sequence(p)) for p in sequences]
    if scenes:
        from denoisebench.renderer import api

        # Size, frame count and memory are checked here, before the output folder exists.
        counts.append(api.settings_for(cfg.preset, frames=cfg.frames, size=cfg.size, ref_ceiling=cfg.ref_ceiling).frames)
        api.check_executor(cfg.workers, cfg.scheduler, cfg.scheduler_timeout)
    skipped = {m: why for m in methods if (why := _unavailable(classes[m])) is not None}
    dirs: dict[str, str] = {}
    for m in methods:  # labels that slug alike still get their own folders
        d, n = _slug(m), 2
        while d in dirs.values():
            d, n = f"{_slug(m)}-{n}", n + 1
        dirs[m] = d
    if cfg.warmup >= min(counts):
        raise InputError(f"--warmup {cfg.warmup} leaves no frame to summarise: the shortest sequence has "
                         f"{min(counts)} frame(s); use a smaller --warmup")
    out = prepare_out(cfg) if create_out else None
    return Plan(out=out, methods=methods, classes=classes, params=params, scenes=scenes, sequences=sequences,
                skipped=skipped, origin=origin, dirs=dirs)


def _scene_names() -> list[str]:
    from denoisebench.renderer import api

    return list(api.scene_names())


def _check_assets(scene: str, scene_dir) -> None:
    from denoisebench.renderer import api

    missing = api.missing_assets(scene, scene_dir)
    if missing:
        raise InputError(missing)


def _default_scenes(preset: str, scene_dir) -> list[str]:
    from denoisebench.renderer import api

    return list(api.default_scenes(preset, scene_dir))


# ---------------------------------------------------------------------------------------
# Environment: what a reader needs to reproduce the numbers.


def _git(*args: str) -> str | None:
    """git in the checkout the package runs from; None when installed (a commit of whatever repository
    encloses site-packages would be someone else's)."""
    checkout = source_checkout()
    if checkout is None:
        return None
    try:
        r = subprocess.run(["git", "-C", str(checkout), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def _dist_version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def environment(runtime) -> dict:
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    dev = runtime.describe() if runtime is not None else {}
    return {
        "git_commit": commit,
        "git_dirty": bool(dirty) if dirty is not None else None,
        "denoisebench": _dist_version("denoisebench"),
        "mitsuba": _dist_version("mitsuba"),
        "pyopencl": _dist_version("pyopencl"),
        "pocl": _dist_version("pocl-binary-distribution"),
        "opencl_platform": dev.get("platform_version"),
        "python": platform.python_version(),
        "os": platform.platform(),
        "device": dev,
    }


# ---------------------------------------------------------------------------------------
# Sequences


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.\-]+", "-", str(name)).strip("-.") or "scene"
    return s


def gather_sequences(cfg: RunConfig, p: Plan) -> list[Path]:
    """Render what is missing (through the cache) and return every sequence directory."""
    from denoisebench.renderer import api

    paths = []
    if not p.scenes:
        return list(p.sequences)
    with api.executor(cfg.workers, cfg.scheduler, cfg.scheduler_timeout) as ex:
        for scene in p.scenes:
            kw = {}
            if cfg.cache is not None:
                kw["cache_dir"] = cfg.cache
            if cfg.frames is not None:
                kw["frames"] = cfg.frames
            if cfg.size is not None:
                kw["size"] = cfg.size
            if cfg.scene_dir is not None:
                kw["scene_dir"] = cfg.scene_dir
            paths.append(Path(api.ensure_sequence(scene, cfg.preset, progress=cfg.progress, ref_ceiling=cfg.ref_ceiling,
                                                  executor=ex, lock_timeout=cfg.lock_timeout, **kw)))
    return paths + list(p.sequences)


def _mean(values) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else None


def reference_noise_psnr(seq, transform) -> list[float | None]:
    """Per frame, PSNR between the reference's two independent halves in the metrics' display encoding.

    The metrics compare display-encoded images, so the reference's noise ceiling is measured the
    same way. Sequences without stored halves (e.g. imported) fall back to the manifest's value.
    """
    from denoisebench.metrics.image import psnr

    out = []
    for i in range(len(seq)):
        halves = seq.reference_halves(i)
        if halves is None:
            out.append(seq.reference_psnr(i))
            continue
        a, b = (transform.encode(h, f"reference half {i}") for h in halves)
        out.append(psnr(a, b))
    return out


def describe_sequence(seq, sdir: str, transform) -> dict:
    """The scene and render settings the report prints (from the sequence's manifest)."""
    m = dict(seq.manifest)
    ref_psnr = reference_noise_psnr(seq, transform)
    settings = {k: v for k, v in m.items() if k not in ("frames",)}
    return {
        "name": seq.name,
        "dir": sdir,
        "sequence": str(seq.root.resolve()),
        "width": seq.width,
        "height": seq.height,
        "frames": len(seq),
        "settings": settings,
        "reference_noise_psnr": {"mean": _mean(ref_psnr), "per_frame": ref_psnr},
        "inputs": {"noisy": f"{sdir}/input", "reference": f"{sdir}/reference"},
        "runs": {},
    }


def _progress(iterable, total: int, desc: str, enabled: bool):
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="frame", leave=False, dynamic_ncols=True, file=sys.stderr)


def write_input_previews(seq, out: Path, sdir: str, transform, enabled: bool) -> None:
    from denoisebench.reports.images import write_png

    for i in _progress(range(len(seq)), len(seq), f"{seq.name}: input and reference previews", enabled):
        f = seq.frame(i)
        write_png(out / sdir / "input" / f"{i:04d}.png", transform.encode(_sanitised(f.color), "noisy input"))
        write_png(out / sdir / "reference" / f"{i:04d}.png", transform.encode(seq.reference(i), "reference"))


def previews(seq, out: Path, sdir: str, transform, cfg: RunConfig) -> None:
    """Input and reference previews, linked from an identical earlier run where one exists."""
    from . import reuse

    kinds = ("input", "reference")
    key = None
    if cfg.reuse:
        try:
            key = reuse.preview_key(seq, transform.describe())
        except OSError:
            key = None
        if key is not None:
            rec = reuse.load(_cache_dir(cfg), key, out / sdir, kinds)
            if rec is not None and rec.get("frames") == len(seq):
                return
    write_input_previews(seq, out, sdir, transform, cfg.progress)
    if key is not None:
        reuse.store(_cache_dir(cfg), key, out / sdir, {"frames": len(seq)}, kinds)


def _sanitised(img):
    import numpy as np

    # The raw 1-spp input may hold NaN/Inf samples; previews show them as black.
    return np.nan_to_num(np.asarray(img, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)


# ---------------------------------------------------------------------------------------
# One method over one sequence


def block_grid(params: dict, width: int, height: int):
    """BMFR's block grid with this run's bmfr parameters (defaults when bmfr does not run).

    `blockiness` of every method is measured on it; the metrics get its per-frame origin from
    here rather than reading BMFR's offset table themselves.
    """
    from denoisebench.denoisers.bmfr import BMFR, BlockGrid

    prm = {q.name: q.default for q in BMFR.params}
    prm.update(params.get("bmfr") or {})
    return BlockGrid(width, height, int(prm["block_size"]), bool(prm["block_offsets"]))


def metrics_workers(cfg: RunConfig) -> int:
    return max(1, cfg.metrics_workers if cfg.metrics_workers is not None else (os.cpu_count() or 1))


def metrics_pool(cfg: RunConfig):
    """Worker processes for the per-frame image metrics (None for one worker: in-process).

    The metrics of frame i run there while frame i+1 is denoised, on every core.
    Spawned, not forked: the parent holds an OpenCL context and its threads.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    n = metrics_workers(cfg)
    return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) if n >= 2 else None


def run_method(seq, scene: dict, name: str, cls, params: dict, runtime, transform, out: Path,
               cfg: RunConfig, log, grid=None, slug: str | None = None, pool=None,
               shared=None) -> tuple[dict, dict | None]:
    """Denoise, write and score every frame; a failure is recorded, never raised.

    grid: the block grid `blockiness` is measured on (`block_grid`); None leaves it out.
    slug: the method's folder name inside the scene (default: the name made file-safe).
    pool: a metrics_pool(); frames are then scored in its workers, at most one per worker
    ahead of the frame being denoised, and recorded in order.
    shared: the scene's metrics.shared.Shared, so the reference side is computed once per frame."""
    from collections import deque

    import numpy as np

    from denoisebench.metrics.sequence import SequenceMetrics
    from denoisebench.renderer.exr import write_rgb
    from denoisebench.reports.images import flip_heatmap, relmse_heatmap, write_png

    sdir = scene["dir"]
    mdir = f"{sdir}/{slug or _slug(name)}"
    run = {"status": "ok", "error": None, "frames_done": 0, "dir": mdir,
           "outputs": {k: f"{mdir}/{k}" for k in ("exr", "png", "flip", "relmse")}, "wall_s": None}
    t0 = time.perf_counter()
    if isinstance(cls, Exception):
        run.update(status="failed", error=f"failed to load: {cls}")
        return run, None
    try:
        lacks = cls.lacks(params, seq.channels)
    except Exception:
        lacks = None  # bad parameters: the constructor below reports them
    if lacks:
        run.update(status="failed", error=lacks)
        return run, None
    done = 0
    try:
        den = cls(runtime, seq.width, seq.height, **params)
        den.reset()
        sm = SequenceMetrics(transform, warmup=cfg.warmup,
                             reference_noise_psnr=scene["reference_noise_psnr"]["mean"], half_spp=_half_spp(seq),
                             shared=shared)
        pending: deque = deque()
        depth = metrics_workers(cfg) if pool is not None else 0

        def record(i, frame, res, ref, halves, timing, job):
            nonlocal done
            cell = None if grid is None else (*grid.origin(i), grid.bs)
            rec = sm.add(i, res, ref, timing, static=_static(seq, i), frame=frame, ref_halves=halves,
                         block_grid=cell, computed=job.result() if job is not None else None)
            shown = getattr(rec, "out_display", None)  # the metrics' own display encoding of this frame
            if shown is None:
                shown = transform.encode(res, f"{name} frame {i}")
            write_png(out / mdir / "png" / f"{i:04d}.png", shown)
            if getattr(rec, "flip_map", None) is not None:
                write_png(out / mdir / "flip" / f"{i:04d}.png", flip_heatmap(rec.flip_map))
            if getattr(rec, "relmse_map", None) is not None:
                write_png(out / mdir / "relmse" / f"{i:04d}.png", relmse_heatmap(rec.relmse_map))
            done = i + 1

        try:
            for i in _progress(range(len(seq)), len(seq), f"{scene['name']}: {name}", cfg.progress):
                frame = seq.frame(i)
                res = den.process(frame)
                res = np.asarray(res, dtype=np.float32)
                if res.shape != (seq.height, seq.width, 3):
                    raise RuntimeError(f"returned shape {res.shape}, expected {(seq.height, seq.width, 3)}")
                ref = seq.reference(i)
                halves = seq.reference_halves(i)
                timing = den.last_timing.as_dict() if den.last_timing is not None else None
                job = pool.submit(sm.job(i, res, ref, halves)) if pool is not None else None
                write_rgb(out / mdir / "exr" / f"{i:04d}.exr", res)
                pending.append((i, frame, res, ref, halves, timing, job))
                while len(pending) > depth:
                    record(*pending.popleft())
        except Exception:
            # The frames denoised before a failure keep their outputs and metrics.
            while pending:
                record(*pending.popleft())
            raise
        else:
            while pending:
                record(*pending.popleft())
        finally:
            for *_, job in pending:
                if job is not None:
                    job.cancel()
        result = sm.result()
    except KeyboardInterrupt:
        raise
    except Exception as e:
        msg = f"{type(e).__name__}: {e}".strip()
        where = f" (at frame {done})" if done < len(seq) else ""
        run.update(status="failed", error=msg.splitlines()[0] + where if msg else type(e).__name__)
        log.write(f"--- {scene['name']} / {name} failed at frame {done}\n{traceback.format_exc()}\n")
        result = None
    run["frames_done"] = done
    run["wall_s"] = round(time.perf_counter() - t0, 3)
    return run, result


def _half_spp(seq) -> tuple[int, int] | None:
    """The reference halves' sample counts from the manifest (None: equal halves)."""
    halves = (seq.manifest.get("spp") or {}).get("reference_halves") if isinstance(seq.manifest.get("spp"), dict) else None
    try:
        na, nb = (int(v) for v in halves)
    except (TypeError, ValueError):
        return None
    return (na, nb) if na >= 1 and nb >= 1 else None


def _cache_dir(cfg: RunConfig) -> Path:
    if cfg.cache is not None:
        return Path(cfg.cache)
    from denoisebench.renderer.api import default_cache_dir

    return Path(default_cache_dir())


def _static(seq, i: int) -> bool | None:
    """Whether the camera is where it was in the previous frame (the report shades such frames)."""
    import numpy as np

    if i == 0:
        return None
    a, pa, _ = seq.camera(i - 1)
    b, pb, _ = seq.camera(i)
    return bool(np.array_equal(a, b) and np.array_equal(pa, pb))


def run_or_reuse(seq, scene: dict, name: str, cls, params: dict, runtime, transform, out: Path, cfg: RunConfig,
                 log, device: dict, created: str, grid=None, method: str | None = None,
                 slug: str | None = None, pool=None, shared=None) -> tuple[dict, dict | None]:
    """run_method, or the stored outputs of an identical earlier run (see harness/reuse.py).

    `name` is the run's label; `method` the registry name, which is what the reuse key holds,
    so a sweep's grid point reuses a plain run with the same parameters and vice versa.
    """
    from . import reuse

    key = None
    if cfg.reuse and not isinstance(cls, Exception):
        try:
            key = reuse.run_key(seq, method or name, cls, params, device, transform.describe(), cfg.warmup,
                                extra=None if grid is None else {"block_grid": [grid.bs, grid.offsets]})
        except OSError:
            key = None
    mdir = f"{scene['dir']}/{slug or _slug(name)}"
    if key is not None:
        rec = reuse.load(_cache_dir(cfg), key, out / mdir)
        if rec is not None and rec.get("frames") == len(seq):
            run = {"status": "ok", "error": None, "frames_done": len(seq), "dir": mdir,
                   "outputs": {k: f"{mdir}/{k}" for k in reuse.KINDS}, "wall_s": rec.get("wall_s"),
                   "reused": {"measured": rec.get("created"), "key": key}}
            return run, rec["metrics"]
    run, res = run_method(seq, scene, name, cls, params, runtime, transform, out, cfg, log, grid, slug=slug, pool=pool,
                          shared=shared)
    if key is not None and run["status"] == "ok" and res is not None:
        reuse.store(_cache_dir(cfg), key, out / mdir,
                    {"created": created, "frames": len(seq), "wall_s": run["wall_s"], "metrics": res})
    return run, res


# ---------------------------------------------------------------------------------------
# The whole run


def execute(cfg: RunConfig) -> Path:
    """Run the benchmark described by `cfg`; returns the result directory."""
    from denoisebench.denoisers.cl import Runtime
    from denoisebench.metrics.display import DisplayTransform
    from denoisebench.metrics.shared import Shared
    from denoisebench.renderer.sequence import Sequence

    transform = DisplayTransform(cfg.exposure, cfg.tonemap)
    runtime = Runtime(cfg.device)
    p = plan(cfg)  # creates the output directory last, once every input is known to be good
    started = _dt.datetime.now(_dt.timezone.utc)
    t0 = time.perf_counter()
    try:
        seq_paths = gather_sequences(cfg, p)
    except BaseException:
        _rmdir_if_empty(p.out)  # a result folder is never left empty
        raise
    render_s = time.perf_counter() - t0

    results = {  # format and version: stamped by reports.schema.write_results
        "created": started.isoformat(timespec="seconds"),
        "command": cfg.command or cfg_command(cfg),
        "preset": cfg.preset if p.scenes else None,
        "warmup": cfg.warmup,
        "display": transform.describe(),
        "environment": environment(runtime),
        "heatmaps": _heatmap_scales(),
        "methods": [_describe_method(m, p.classes[m], p.params[m], p.skipped.get(m), p.origin.get(m, m))
                    for m in p.methods],
        "ratio": list(cfg.ratio),
        "scenes": [],
        "timing": {"render_s": round(render_s, 3)},
    }
    metrics_results: dict[str, dict[str, dict]] = {}
    used: set[str] = set()
    for stale in p.out.glob(SHARED_PREFIX + "*"):  # left by an interrupted run
        shutil.rmtree(stale, ignore_errors=True)
    pool = metrics_pool(cfg)
    try:
        with open(p.out / "run.log", "w") as log:
            for path in seq_paths:
                seq = Sequence(path)
                sdir = _slug(seq.name)
                n = 2
                while sdir in used:
                    sdir = f"{_slug(seq.name)}-{n}"
                    n += 1
                used.add(sdir)
                scene = describe_sequence(seq, sdir, transform)
                grid = block_grid(p.params, seq.width, seq.height)
                scene["block_grid"] = {"block_size": grid.bs, "offsets": grid.offsets,
                                       "source": "BMFR's grid and offset table (denoisers/bmfr.py)"}
                results["scenes"].append(scene)
                previews(seq, p.out, sdir, transform, cfg)
                scratch = Path(tempfile.mkdtemp(prefix=SHARED_PREFIX, dir=p.out))
                try:
                    _run_scene(seq, scene, sdir, grid, p, cfg, runtime, transform, log, results, metrics_results,
                               pool, Shared(scratch))
                finally:
                    shutil.rmtree(scratch, ignore_errors=True)
        for m, why in p.skipped.items():
            if cfg.progress:
                print(f"denoisebench: skipping {m}: {why}", file=sys.stderr)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    results["timing"]["total_s"] = round(time.perf_counter() - t0, 3)
    write_results(p.out, results, metrics_results)
    from denoisebench.reports import write_reports

    write_reports(p.out)
    return p.out


def _run_scene(seq, scene: dict, sdir: str, grid, p: Plan, cfg: RunConfig, runtime, transform, log, results: dict,
               metrics_results: dict, pool, shared) -> None:
    """Every method of the plan on one sequence, into scene["runs"] and metrics_results."""
    for m in p.methods:
        if m in p.skipped:
            scene["runs"][m] = {"status": "skipped", "error": p.skipped[m], "frames_done": 0,
                                "dir": None, "outputs": {}, "wall_s": None}
            continue
        # A sweep's BMFR grid point is measured on its own block grid.
        mgrid = (block_grid({"bmfr": p.params[m]}, seq.width, seq.height)
                 if p.origin.get(m) == "bmfr" and m != "bmfr" else grid)
        run, res = run_or_reuse(seq, scene, m, p.classes[m], p.params[m], runtime, transform, p.out, cfg,
                                log, results["environment"]["device"], results["created"], mgrid,
                                method=p.origin.get(m, m), slug=p.dirs.get(m), pool=pool,
                                shared=shared)
        scene["runs"][m] = run
        if res is not None and "cvvdp" in cfg.metrics and "cvvdp" not in results.get("skipped_metrics", {}):
            _add_cvvdp(seq, run, res, p.out, cfg, results)
        if res is not None:
            metrics_results.setdefault(sdir, {})[m] = res
        if run["status"] != "ok" and cfg.progress:
            print(f"denoisebench: {m} failed on {seq.name}: {run['error']}", file=sys.stderr)


def _add_cvvdp(seq, run: dict, res: dict, out: Path, cfg: RunConfig, results: dict) -> None:
    """ColorVideoVDP of the written outputs against the references, frames after the warm-up."""
    from denoisebench.metrics import vdp
    from denoisebench.renderer.exr import read_rgb

    why = vdp.unavailable()
    if why is not None:
        results.setdefault("skipped_metrics", {})["cvvdp"] = why
        if cfg.progress:
            print(f"denoisebench: skipping metric cvvdp: {why}", file=sys.stderr)
        return
    first = min(cfg.warmup, len(seq) - 1)
    n = len(seq) - first
    fps = float((seq.manifest.get("camera_path") or {}).get("fps") or vdp.DEFAULT_FPS)
    try:
        v = vdp.cvvdp_sequence(lambda i: read_rgb(out / run["outputs"]["exr"] / f"{first + i:04d}.exr"),
                               lambda i: seq.reference(first + i), n, seq.width, seq.height, fps)
    except Exception as e:  # a metric that fails is recorded, the run goes on
        results.setdefault("metric_errors", []).append(f"cvvdp on {seq.name} / {run['dir']}: {type(e).__name__}: {e}")
        return
    res["summary"]["cvvdp"] = {"mean": v["jod"], "ci_low": None, "ci_high": None, "n": n}
    res.setdefault("sequence_metrics", {})["cvvdp"] = v


def _rmdir_if_empty(d: Path) -> None:
    try:
        d.rmdir()
    except OSError:
        pass


def _heatmap_scales() -> dict:
    from denoisebench.reports.images import FLIP_SCALE, RELMSE_SCALE

    return {"flip": dict(FLIP_SCALE), "relmse": dict(RELMSE_SCALE)}


def _describe_method(name: str, cls, params: dict, skipped: str | None = None, method: str | None = None) -> dict:
    if isinstance(cls, Exception):
        d = {"name": name, "error": str(cls), "params": {}, "describe": None}
    else:
        try:
            inputs = list(cls.needs(cls.resolve(params)))
        except Exception:
            inputs = None  # bad parameters: recorded when the run fails
        d = {"name": name, "params": {k: _jsonable(v) for k, v in params.items()}, "describe": cls.describe(),
             "inputs": inputs}
    if method is not None and method != name:
        d["method"] = method  # the registry name of a sweep's grid point
    if skipped is not None:
        d["skipped"] = skipped
    return d


def _jsonable(v):
    return list(v) if isinstance(v, tuple) else v


def cfg_command(cfg: RunConfig) -> str:
    parts = ["denoisebench", "run", "--preset", cfg.preset, "--denoisers", ",".join(cfg.denoisers)]
    if cfg.scenes is not None:
        parts += ["--scenes", ",".join(cfg.scenes)]
    if cfg.scene_dir is not None:
        parts += ["--scene-dir", str(cfg.scene_dir)]
    for s in cfg.sequences:
        parts += ["--sequence", str(s)]
    for prm in cfg.params:
        parts += ["--param", prm]
    if cfg.device:
        parts += ["--device", cfg.device]
    if cfg.frames is not None:
        parts += ["--frames", str(cfg.frames)]
    if cfg.size is not None:
        parts += ["--size", f"{cfg.size[0]}x{cfg.size[1]}"]
    if cfg.exposure:
        parts += ["--exposure", f"{cfg.exposure:g}"]
    if cfg.tonemap != "clamp":
        parts += ["--tonemap", cfg.tonemap]
    if cfg.warmup != 5:
        parts += ["--warmup", str(cfg.warmup)]
    if cfg.ref_ceiling is not None:
        parts += ["--ref-ceiling", f"{cfg.ref_ceiling:g}"]
    if cfg.workers is not None:
        parts += ["--workers", str(cfg.workers)]
    if cfg.scheduler is not None:
        parts += ["--scheduler", cfg.scheduler]
    if not cfg.reuse:
        parts.append("--no-reuse")
    if cfg.metrics:
        parts += ["--metrics", ",".join("+" + m for m in cfg.metrics)]
    return " ".join(parts)


def write_results(out: Path, results: dict, metrics_results: dict) -> None:
    from denoisebench.metrics.io import write_metrics
    from denoisebench.reports.schema import write_results as write_results_json

    meta = {
        "display": results["display"],
        "warmup": results["warmup"],
        "device": results["environment"].get("device"),
        "reference_noise_psnr": {s["dir"]: s["reference_noise_psnr"]["mean"] for s in results["scenes"]},
    }
    write_metrics(out, metrics_results, meta)
    write_results_json(out, results)
