"""The end-to-end benchmark: sequences -> denoisers -> EXR outputs and previews -> metrics -> reports.

Data flows one way and frames stream: for each sequence and each method, frames
are read, denoised, written and scored one at a time, so memory holds one frame
per method in flight, never whole sequences.

execute() is the glue: config.py (RunConfig), plan.py (inputs checked, output folder),
provenance.py (commit, versions), previews.py (per sequence), methods.py (one method over
one sequence, or its reuse), and reports/schema.py (results.json).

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
import shutil
import sys
import tempfile
import time
from pathlib import Path

from denoisebench.denoisers import registry
from denoisebench.denoisers.cl import Runtime
from denoisebench.metrics.display import DisplayTransform
from denoisebench.metrics.io import write_metrics
from denoisebench.metrics.shared import Shared
from denoisebench.renderer import api
from denoisebench.core.atomic import DiskFull
from denoisebench.core.sequence import Sequence
from denoisebench.reports import write_reports
from denoisebench.reports.images import FLIP_SCALE, RELMSE_SCALE
from denoisebench.reports.schema import Results, RunRecord
from denoisebench.reports.schema import write_results as write_results_json

from .config import RunConfig
from .options import command_line
from .methods import add_cvvdp, keep_freed_memory, method_grid, metrics_pool, run_or_reuse, shared_grid
from .plan import Plan, clear_result, plan, slugify
from .previews import describe_sequence, previews
from .progress import run_bar
from .provenance import environment

SHARED_PREFIX = ".shared-"  # a scene's scratch folder of reference-side metric work (metrics/shared.py)


def gather_sequences(cfg: RunConfig, p: Plan, ex=None) -> list[Path]:
    """Render what is missing (through the cache, references on the executor `ex` when given) and
    return every sequence directory."""
    paths = []
    if not p.scenes:
        return list(p.sequences)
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


def execute(cfg: RunConfig) -> Path:
    """Run the benchmark described by `cfg`; returns the result directory."""
    transform = DisplayTransform(cfg.exposure, cfg.tonemap)
    runtime = Runtime(cfg.device)
    p = plan(cfg)  # every input checked first; the result is built in p.out, a staging folder beside --out
    assert p.staging is not None
    try:
        _run(cfg, p, runtime, transform)
    except DiskFull as e:
        p.staging.abort()  # which also gives the space back
        raise DiskFull(str(e).replace(str(p.staging.dir), str(p.staging.final))) from None
    except BaseException:
        p.staging.abort()  # nothing half-written at --out: a retry needs no --force
        raise
    return p.staging.commit(clear_result)


def _run(cfg: RunConfig, p: Plan, runtime, transform) -> None:
    keep_freed_memory()
    # One cluster (--workers, --scheduler) renders the missing references and then scores the frames.
    with api.executor(cfg.workers, cfg.scheduler, cfg.scheduler_timeout) as ex:
        _run_on(cfg, p, runtime, transform, ex)


def _run_on(cfg: RunConfig, p: Plan, runtime, transform, ex) -> None:
    started = _dt.datetime.now(_dt.timezone.utc)
    t0 = time.perf_counter()
    # Local metric workers start (imports, numba's cached loops) while the references render; a
    # cluster's pool is made after them, from the cluster the renders started.
    pool = metrics_pool(cfg) if ex is None else None
    try:
        seq_paths = gather_sequences(cfg, p, ex)
    except BaseException:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        raise
    render_s = time.perf_counter() - t0

    results = Results(  # format and version: stamped by reports.schema.write_results
        created=started.isoformat(timespec="seconds"),
        command=cfg.command or command_line(cfg),
        preset=cfg.preset if p.scenes else None,
        warmup=cfg.warmup,
        display=transform.describe(),
        environment=environment(runtime),
        heatmaps=_heatmap_scales(),
        methods=[_describe_method(m, p.classes[m], p.params[m], p.skipped.get(m), p.origin.get(m, m))
                 for m in p.methods],
        ratio=list(cfg.ratio),
        ratio_published=registry.published_ratio(*cfg.ratio),
        emission=cfg.emission,
        columns=list(cfg.columns) if cfg.columns else None,
        timing={"render_s": round(render_s, 3)},
    )
    metrics_results: dict[str, dict[str, dict]] = {}
    used: set[str] = set()
    if ex is not None:
        pool = metrics_pool(cfg, ex, p.out)
    overall = run_bar(len(seq_paths) * len(p.methods), cfg.progress)
    try:
        with open(p.out / "run.log", "w") as log:
            for path in seq_paths:
                seq = Sequence(path)
                sdir = slugify(seq.name)
                n = 2
                while sdir in used:
                    sdir = f"{slugify(seq.name)}-{n}"
                    n += 1
                used.add(sdir)
                scratch = Path(tempfile.mkdtemp(prefix=SHARED_PREFIX, dir=p.out))
                try:
                    seq.keep_decoded(scratch / "decoded")  # every method reads the same frames
                    scene = describe_sequence(seq, sdir, transform)
                    grid = shared_grid(p.grid, seq.width, seq.height)
                    scene["block_grid"] = None if grid is None else {"method": p.grid[0], **grid.describe()}
                    results.scenes.append(scene)
                    previews(seq, p.out, sdir, transform, cfg)
                    _run_scene(seq, scene, sdir, grid, p, cfg, runtime, transform, log, results, metrics_results,
                               pool, Shared(scratch), overall)
                finally:
                    shutil.rmtree(scratch, ignore_errors=True)
        for m, why in p.skipped.items():
            if cfg.progress:
                print(f"denoisebench: skipping {m}: {why}", file=sys.stderr)
    finally:
        if overall is not None:
            overall.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    results.timing["total_s"] = round(time.perf_counter() - t0, 3)
    write_results(p.out, results, metrics_results)
    write_reports(p.out)


def _run_scene(seq, scene: dict, sdir: str, grid, p: Plan, cfg: RunConfig, runtime, transform, log, results: Results,
               metrics_results: dict, pool, shared, overall=None) -> None:
    """Every method of the plan on one sequence, into scene["runs"] and metrics_results."""
    for m in p.methods:
        if overall is not None:
            overall.set_description_str(f"run ({seq.name}: {m})"[:60])
            overall.update(0)
        if m in p.skipped:
            scene["runs"][m] = RunRecord(status="skipped", error=p.skipped[m]).as_dict()
            if overall is not None:
                overall.update(1)
            continue
        cls, params, fallbacks = p.classes[m], p.params[m], []
        mgrid = method_grid(cls, params, grid, seq.width, seq.height)
        if not isinstance(cls, Exception):
            try:  # what this sequence lacks, the method's defaults do without
                params, fallbacks = cls.adapt(params, seq.channels, p.fixed.get(m, ()))
            except Exception:
                pass  # bad parameters: run_method records the failure
        run, res = run_or_reuse(seq, scene, m, cls, params, runtime, transform, p.out, cfg,
                                log, results.environment["device"], results.created, mgrid,
                                method=p.origin.get(m, m), slug=p.dirs.get(m), pool=pool,
                                shared=shared)
        run.fallbacks = fallbacks or None
        scene["runs"][m] = run.as_dict()
        if overall is not None:
            overall.update(1)
        if res is not None and "cvvdp" in cfg.metrics and "cvvdp" not in results.skipped_metrics:
            add_cvvdp(seq, run, res, p.out, cfg, results)
        if res is not None:
            metrics_results.setdefault(sdir, {})[m] = res
        if run.status != "ok" and cfg.progress:
            print(f"denoisebench: {m} failed on {seq.name}: {run.error}", file=sys.stderr)


def _heatmap_scales() -> dict:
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


def write_results(out: Path, results: Results, metrics_results: dict) -> None:
    meta = {
        "display": results.display,
        "warmup": results.warmup,
        "device": results.environment.get("device"),
        "reference_noise_psnr": {s["dir"]: s["reference_noise_psnr"]["mean"] for s in results.scenes},
    }
    write_metrics(out, metrics_results, meta)
    write_results_json(out, results)
