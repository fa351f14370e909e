"""One method over one sequence: denoise every frame, then write and score them (metrics in a worker pool),
or link the outputs of an identical earlier run (harness/reuse.py); and the block grid each
method's blockiness is measured on."""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np
from denoisebench.metrics import image as im
from denoisebench.metrics import vdp
from denoisebench.metrics.sequence import FrameValues, SequenceMetrics
from denoisebench.core.atomic import DiskFull, disk_full
from denoisebench.core.errors import InputError
from denoisebench.core.exr import read_rgb, write_rgb
from denoisebench.reports.images import flip_levels, relmse_levels, write_png
from denoisebench.reports.schema import Results, RunRecord

from . import reuse
from .config import RunConfig
from .plan import slugify
from .progress import progress_bar


OUTPUTS_PREFIX = ".shared-outputs-"  # a method's denoised frames until they are scored (pipeline cleans stale ones)


def shared_grid(grid: tuple | None, width: int, height: int):
    """The grid of the run's --block-grid method (Plan.grid), on which the methods without blocks
    are scored; None when the run names none. The metrics get each frame's origin from it
    rather than knowing any method's offset table."""
    if grid is None:
        return None
    _, cls, values = grid
    return cls.block_grid(values, width, height)


def method_grid(cls, values: dict, shared, width: int, height: int):
    """The grid a method's blockiness is measured on: its own when it works on blocks, else `shared`."""
    hook = None if isinstance(cls, Exception) else getattr(cls, "block_grid", None)
    own = None if hook is None else hook(values, width, height)
    return own if own is not None else shared


def metrics_workers(cfg: RunConfig) -> int:
    return max(1, cfg.metrics_workers if cfg.metrics_workers is not None else (os.cpu_count() or 1))


class ClusterPool:
    """The per-frame scoring on a Dask cluster's workers (--workers N, --scheduler ADDRESS): the
    frame's output, reference and halves travel with the task; the workers write the maps into the
    result directory and read and write the scene's shared reference side, so they must see both
    at the same paths (a LocalCluster does; a farm needs a shared filesystem, docs/RENDERER.md)."""

    def __init__(self, client, out: Path):
        self.client = client
        try:
            seen = client.run(_sees, str(out), on_error="return")
        except Exception as e:  # noqa: BLE001 - a cluster that cannot run a probe cannot score
            raise InputError(f"the Dask cluster cannot score frames: {type(e).__name__}: {e}") from None
        blind = sorted(a for a, ok in seen.items() if ok is not True)
        if blind:
            raise InputError(f"worker {blind[0]} cannot write the result directory {out}: scoring on a cluster "
                             "needs it on a filesystem every worker shares")
        self.workers = max(1, len(seen))

    def submit(self, fn):
        return self.client.submit(fn, pure=False)

    def shutdown(self, cancel_futures: bool = False) -> None:
        pass  # the cluster is the executor's, closed with it


def _sees(folder: str) -> bool:
    """On a worker: whether it can create files in `folder` (the staging result directory)."""
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            return True
    except OSError:
        return False


def pool_depth(cfg: RunConfig, pool) -> int:
    """Frames scored ahead of the one being recorded: two per worker, so that a worker finds the next
    frame waiting while this process records the last one."""
    if pool is None:
        return 0
    return 2 * (pool.workers if isinstance(pool, ClusterPool) else metrics_workers(cfg))


def metrics_pool(cfg: RunConfig, cluster=None, out: Path | None = None):
    """Where the per-frame image metrics run: the Dask cluster's workers when `cluster` (a
    renderer executor) is given, else worker processes here (None for one worker: in-process).

    The metrics of frame i run there while frame i+1 is denoised, on every core.
    Spawned, not forked: the parent holds an OpenCL context and its threads.
    """
    if cluster is not None:
        return ClusterPool(cluster.ensure().client, out if out is not None else Path.cwd())
    n = metrics_workers(cfg)
    if n < 2:
        return None
    pool = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=die_with_parent,
                               initargs=(os.getpid(),))
    for _ in range(n):
        pool.submit(warm_up)  # starts the workers now, not at the first frame
    return pool


def warm_up() -> None:
    """In a new worker: import the scoring and load numba's cached FLIP loops (about 2 s of a core),
    so that the first frame does not wait for them."""
    img = np.zeros((16, 16, 3), np.float32)
    im.flip_ldr(img, img)
    im.flip_hdr(img, img)


def keep_freed_memory() -> None:
    """Let glibc keep freed blocks of any size for reuse instead of returning them to the kernel: a
    720p frame's metrics allocate and free about 0.7 GB of arrays, and fresh pages cost a fault and
    zeroing each time (it showed as system time)."""
    try:
        libc = ctypes.CDLL(None)
        libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD: allocate up to 1 GB from the heap
        libc.mallopt(-1, 1 << 31)  # M_TRIM_THRESHOLD: give the heap's top back only past 2 GB
    except (OSError, AttributeError):
        pass


def die_with_parent(parent: int) -> None:
    """In a worker: exit as soon as the parent process is gone, even killed with SIGKILL (which runs no
    clean-up), instead of waiting forever on its queue as an orphan."""
    keep_freed_memory()
    try:  # Linux: the kernel sends SIGKILL when the parent dies
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # it died before the call above took effect
        os._exit(1)

    def watch():  # elsewhere: poll
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="die-with-parent").start()


def run_method(seq, scene: dict, name: str, cls, params: dict, runtime, transform, out: Path,
               cfg: RunConfig, log, grid=None, slug: str | None = None, pool=None,
               shared=None) -> tuple[RunRecord, dict | None]:
    """Denoise every frame, then write and score them; a failure is recorded, never raised.

    The denoising runs with nothing else at work, so its device times are not those of a device
    shared with the metrics (docs/PERFORMANCE.md, "Timing in run").
    grid: the block grid `blockiness` is measured on (`method_grid`); None leaves it out.
    slug: the method's folder name inside the scene (default: the name made file-safe).
    pool: a metrics_pool(); frames are then scored in its workers, at most two per worker
    ahead of the frame being recorded (pool_depth), and recorded in order.
    shared: the scene's metrics.shared.Shared, so the reference side is computed once per frame."""
    sdir = scene["dir"]
    mdir = f"{sdir}/{slug or slugify(name)}"
    run = RunRecord(dir=mdir, outputs={k: f"{mdir}/{k}" for k in output_kinds(cfg)})
    t0 = time.perf_counter()
    if isinstance(cls, Exception):
        return run.fail(f"failed to load: {cls}"), None
    try:
        lacks = cls.lacks(params, seq.channels)
    except Exception:
        lacks = None  # bad parameters: the constructor below reports them
    if lacks:
        return run.fail(lacks), None
    done = 0
    try:
        den = cls(runtime, seq.width, seq.height, **params)
        den.reset()
        sm = SequenceMetrics(transform, warmup=cfg.warmup,
                             reference_noise_psnr=scene["reference_noise_psnr"]["mean"], half_spp=_half_spp(seq),
                             shared=shared)
        with tempfile.TemporaryDirectory(prefix=OUTPUTS_PREFIX, dir=out) as tmp:
            outputs, failure = _denoise(seq, den, Path(tmp), f"{scene['name']}: {name}", cfg.progress)
            t1 = time.perf_counter()
            run.denoise_s = round(t1 - t0, 3)
            pending: deque = deque()
            depth = pool_depth(cfg, pool)

            def record(i, frame, res, ref, timing, work, job):
                nonlocal done
                cell = None if grid is None else (*grid.origin(i), grid.bs)
                sm.add(i, res, ref, timing, static=_static(seq, i), frame=frame, block_grid=cell,
                       computed=job.result() if job is not None else work())
                done = i + 1

            try:
                for i, path, timing in progress_bar(outputs, len(outputs), f"{scene['name']}: {name} (metrics)",
                                                    cfg.progress):
                    res = np.load(path)
                    frame = seq.frame(i)  # read again: holding every frame's inputs would not fit at 720p
                    ref = seq.reference(i)
                    # The halves only feed the shared reference side: not read again once it is stored.
                    halves = seq.reference_halves(i) if sm.needs_halves(i) else None
                    work = partial(score_and_write, sm.job(i, res, ref, halves), out / mdir, i, res, cfg.exr)
                    job = pool.submit(work) if pool is not None else None
                    pending.append((i, frame, res, ref, timing, work, job))
                    while len(pending) > depth:
                        record(*pending.popleft())
                while pending:
                    record(*pending.popleft())
            finally:
                for *_, job in pending:
                    if job is not None:
                        job.cancel()
        run.metrics_s = round(time.perf_counter() - t1, 3)
        if failure is not None:
            raise failure
        result = sm.result()
    except KeyboardInterrupt:
        raise
    except Exception as e:
        full = e if isinstance(e, DiskFull) else disk_full(out, e) if isinstance(e, OSError) else None
        if full is not None:
            raise full from None  # no method can go on: the run ends with one line, and nothing half-written
        msg = f"{type(e).__name__}: {e}".strip()
        where = f" (at frame {done})" if done < len(seq) else ""
        run.fail(msg.splitlines()[0] + where if msg else type(e).__name__)
        log.write(f"--- {scene['name']} / {name} failed at frame {done}\n"
                  f"{''.join(traceback.format_exception(e))}\n")
        result = None
    run.frames_done = done
    run.wall_s = round(time.perf_counter() - t0, 3)
    return run, result


def _denoise(seq, den, folder: Path, desc: str, progress: bool) -> tuple[list, Exception | None]:
    """Every frame through the method with nothing else at work (no metric is computed meanwhile, so
    the device times are the method's alone); each output kept in `folder`. Returns [(frame, path,
    timing)] of the frames done and the exception that stopped it, if any."""
    outputs: list = []
    try:
        for i in progress_bar(range(len(seq)), len(seq), desc, progress):
            res = np.asarray(den.process(seq.frame(i)), dtype=np.float32)
            if res.shape != (seq.height, seq.width, 3):
                raise RuntimeError(f"returned shape {res.shape}, expected {(seq.height, seq.width, 3)}")
            path = folder / f"{i:04d}.npy"
            np.save(path, res)
            outputs.append((i, path, den.last_timing.as_dict() if den.last_timing is not None else None))
    except KeyboardInterrupt:
        raise
    except Exception as e:  # the frames denoised before a failure are still scored
        return outputs, e
    return outputs, None


EXR_MODES = ("half", "float", "none")
"""--exr: the output EXRs as half floats (the default: a third of the size), float32, or none (--no-exr)."""


def output_kinds(cfg: RunConfig) -> tuple[str, ...]:
    """The per-frame output folders a run writes."""
    return tuple(k for k in reuse.KINDS if k != "exr" or cfg.exr != "none")


def score_and_write(job, folder: Path, i: int, res: np.ndarray, exr: str = "half") -> FrameValues:
    """A frame's image metrics (`job`, a SequenceMetrics.job, on the float32 output) and then its files:
    the output EXR (half, float or none), its PNG preview (the metrics' own display encoding) and the FLIP
    and relMSE heat maps (grey levels; report.html colours them). Runs in a metrics worker when there is
    a pool, so the maps are written there and not sent back."""
    fv = job()
    if exr != "none":
        write_rgb(folder / "exr" / f"{i:04d}.exr", res if fv.sanitised is None else fv.sanitised, half=exr == "half")
    write_png(folder / "png" / f"{i:04d}.png", fv.out_enc)
    if fv.flip_map is not None:
        write_png(folder / "flip" / f"{i:04d}.png", flip_levels(fv.flip_map))
    write_png(folder / "relmse" / f"{i:04d}.png", relmse_levels(fv.relmse_map))
    fv.flip_map = fv.flip_hdr_map = fv.relmse_map = fv.sanitised = None
    shared = getattr(job, "keywords", {}).get("shared")
    # The reference side is in the scene's shared store: the parent loads it there, mapped.
    return fv.drop_shared() if shared is not None and shared.folder is not None else fv


def _half_spp(seq) -> tuple[int, int] | None:
    """The reference halves' sample counts from the manifest (None: equal halves)."""
    halves = (seq.manifest.get("spp") or {}).get("reference_halves") if isinstance(seq.manifest.get("spp"), dict) else None
    try:
        na, nb = (int(v) for v in halves)
    except (TypeError, ValueError):
        return None
    return (na, nb) if na >= 1 and nb >= 1 else None


def _static(seq, i: int) -> bool | None:
    """Whether the camera is where it was in the previous frame (the report shades such frames)."""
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
    key = None
    if cfg.reuse and not isinstance(cls, Exception):
        try:
            key = reuse.run_key(seq, method or name, cls, params, device, transform.describe(), cfg.warmup,
                                extra={"exr": cfg.exr, **({} if grid is None else
                                                          {"block_grid": grid.describe()})})
        except OSError:
            key = None
    mdir = f"{scene['dir']}/{slug or slugify(name)}"
    if key is not None:
        rec = reuse.load(reuse.cache_dir(cfg), key, out / mdir)
        if rec is not None and rec.get("frames") == len(seq):
            run = RunRecord(frames_done=len(seq), dir=mdir, outputs={k: f"{mdir}/{k}" for k in output_kinds(cfg)},
                            wall_s=rec.get("wall_s"), denoise_s=rec.get("denoise_s"), metrics_s=rec.get("metrics_s"),
                            reused={"measured": rec.get("created"), "key": key})
            return run, rec["metrics"]
    run, res = run_method(seq, scene, name, cls, params, runtime, transform, out, cfg, log, grid, slug=slug, pool=pool,
                          shared=shared)
    if key is not None and run.status == "ok" and res is not None:
        reuse.store(reuse.cache_dir(cfg), key, out / mdir,
                    {"created": created, "frames": len(seq), "wall_s": run.wall_s, "denoise_s": run.denoise_s,
                     "metrics_s": run.metrics_s, "metrics": res})
    return run, res


def add_cvvdp(seq, run: RunRecord, res: dict, out: Path, cfg: RunConfig, results: Results) -> None:
    """ColorVideoVDP of the written outputs against the references, frames after the warm-up."""
    why = vdp.unavailable()
    if why is not None:
        results.skipped_metrics["cvvdp"] = why
        if cfg.progress:
            print(f"denoisebench: skipping metric cvvdp: {why}", file=sys.stderr)
        return
    first = min(cfg.warmup, len(seq) - 1)
    n = len(seq) - first
    fps = float((seq.manifest.get("camera_path") or {}).get("fps") or vdp.DEFAULT_FPS)
    try:
        v = vdp.cvvdp_sequence(lambda i: read_rgb(out / run.outputs["exr"] / f"{first + i:04d}.exr"),
                               lambda i: seq.reference(first + i), n, seq.width, seq.height, fps)
    except Exception as e:  # a metric that fails is recorded, the run goes on
        results.metric_errors.append(f"cvvdp on {seq.name} / {run.dir}: {type(e).__name__}: {e}")
        return
    res["summary"]["cvvdp"] = {"mean": v["jod"], "ci_low": None, "ci_high": None, "n": n}
    res.setdefault("sequence_metrics", {})["cvvdp"] = v
