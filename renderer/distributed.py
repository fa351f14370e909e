"""Reference chunks on a Dask cluster (`distributed`): a LocalCluster here, or a running scheduler.

Tasks are (frame, half, chunk). Each task's seed comes from (sequence seed, frame, half, chunk)
and it returns the float64 sum of its samples (tracer.chunk_sum); the client adds the sums in the
fixed plan order (reference.ReferenceState), so references are the same bytes whatever the number of
workers, the order they finish in, or a worker dying and its task being rerun. docs/RENDERER.md,
"Distributed references".
"""
from __future__ import annotations

import logging
import math
import os
import re
import time
from collections import deque
from dataclasses import asdict
from pathlib import Path

from . import camera as cam
from denoisebench.core.errors import InputError
from .messages import reason
from .reference import ReferenceState, _Estimate, _tqdm
from .scene_spec import RENDER_VERSION, cache_key, poses, resolve_scene
from .settings import Settings, physical_memory
from .tracer import Renderer, chunk_sum
from .variant import mitsuba, variant

DEFAULT_TIMEOUT_S = 10.0
# Tasks in flight per worker: enough to keep every worker busy while the client combines in order.
IN_FLIGHT_PER_WORKER = 2

# Worker side: one loaded scene per sequence key, kept between tasks.
_renderers: dict = {}


def _job_spec(spec, s) -> dict:
    """What a worker needs to load the same scene and camera path as the client (plain data)."""
    scene, scene_dir = spec.resolve_as if spec.kind == "gltf" else (
        spec.name if spec.kind == "builtin" else str(spec.xml_path), None)
    # The chunk size travels explicitly: it is part of the key and must not depend on the worker.
    return {"scene": scene, "scene_dir": scene_dir, "camera": spec.camera.to_dict(), "camera_source": spec.camera.source,
            "settings": {**asdict(s), "chunk": s.chunk_spp()}}


def _worker_renderer(job: dict, key: str):
    """The worker's Renderer for a sequence; checks that it renders what the client asked for."""
    if key in _renderers:
        return _renderers[key]
    mi = mitsuba()  # imported here, in the (spawned) worker, never forked with its thread pools
    spec = resolve_scene(job["scene"], scene_dir=job.get("scene_dir"))
    spec.camera = cam.camera_path_from_dict(job["camera"], job["camera_source"])
    spec.camera.source = job["camera_source"]
    s = Settings(**job["settings"])
    mine = cache_key(spec, s, mi.__version__, variant())
    if mine != key:
        raise InputError(f"this worker would render different pixels (its scene files, Mitsuba {mi.__version__} "
                         f"or variant {variant()} differ from the client's)")
    r = Renderer(spec, s)
    _renderers[key] = (r, poses(spec, s))
    return _renderers[key]


def render_task(job: dict, key: str, frame: int, half: int, chunk: int, spp: int):
    """One (frame, half, chunk) on a worker: (float64 sum of the samples, seconds it took)."""
    where = _worker_name()
    try:
        r, ps = _worker_renderer(job, key)
        t0 = time.perf_counter()
        r.set_time(frame / r.spec.camera.fps)
        total = chunk_sum(r, ps[frame], r.s, frame, half, chunk, spp)
        return total, time.perf_counter() - t0
    except InputError as e:
        raise InputError(f"worker {where}: {e}") from None
    except Exception as e:  # the scene's own error, not the cluster's traceback
        raise InputError(f"worker {where}: {type(e).__name__}: {str(e).strip().splitlines()[-1] if str(e).strip() else e}") from None


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


def probe() -> dict:
    """Run on every worker before work is sent: the project and Mitsuba must import there."""
    import mitsuba  # noqa: F401  (not the variant: that is chosen when the first task loads a scene)

    return {"render_version": RENDER_VERSION, "mitsuba": mitsuba.__version__, "pid": os.getpid()}


class DaskExecutor:
    """A Dask client for reference chunks: `workers` starts a LocalCluster, `scheduler` joins one."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None,
                 timeout: float = DEFAULT_TIMEOUT_S):
        if (workers is None) == (scheduler is None):
            raise InputError("give either a worker count (--workers) or a scheduler address (--scheduler)")
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError as e:
            raise InputError(f"distributed rendering needs dask[distributed] ({e}); pip install distributed") from None
        self.cluster = None
        self.address = scheduler
        quiet = logging.CRITICAL  # task errors reach the client as one line
        if workers is not None:
            if workers < 1:
                raise InputError(f"--workers must be at least 1, got {workers}")
            # spawn, not fork: LLVM's thread pools are not fork-safe; Mitsuba is imported in the worker.
            # A worker that cannot reach the scheduler within the timeout fails the start, not hangs it.
            with dask.config.set({"distributed.worker.multiprocessing-method": "spawn",
                                  "distributed.worker.daemon": False,
                                  "distributed.comm.timeouts.connect": f"{max(timeout, 10.0 * workers):.0f}s"}):
                try:
                    self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                host="127.0.0.1", dashboard_address=None, silence_logs=quiet)
                except (OSError, RuntimeError, TimeoutError) as e:
                    raise InputError(f"--workers {workers}: the local Dask cluster did not start ({reason(e)})") from None
            self.address = self.cluster.scheduler_address
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError, ValueError) as e:
                why = "no scheduler answered" if isinstance(e, (OSError, TimeoutError)) else str(e)
                raise InputError(f"--scheduler {scheduler}: {why} within {timeout:g} s") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout if workers is None else max(timeout, 120.0))
        except (OSError, TimeoutError):
            self.close()
            raise InputError(f"--scheduler {self.address}: no worker joined within {timeout:g} s "
                             f"(start one with `dask worker {self.address}`)") from None
        self._check_workers()

    def _check_workers(self) -> None:
        got = self.client.run(probe, on_error="return")
        for addr, res in sorted(got.items()):
            if isinstance(res, BaseException):
                # The worker's ImportError may arrive wrapped (it failed while unpickling the probe).
                m = re.search(r"No module named '([^']+)'", str(res))
                missing = (getattr(res, "name", None) if isinstance(res, ImportError) else None) or (m and m.group(1))
                what = (f"cannot import {missing.split('.')[0]}" if missing
                        else f"{type(res).__name__}: {str(res).strip().splitlines()[-1] if str(res).strip() else ''}")
                self.close()
                raise InputError(f"worker {addr}: {what}; install denoisebench and Mitsuba there "
                                 "(pip install -e . in a checkout of the same commit)")
        self.info = got

    @property
    def n_workers(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {})) or 1

    def worker_pids(self) -> dict:
        return self.client.run(os.getpid)

    def references(self, spec, s, key: str, root: Path, manifest: dict, frames: list[int], progress: bool) -> None:
        """Render the references of `frames` on the cluster; sums combined in plan order per frame."""
        if not frames:
            return
        job = _job_spec(spec, s)
        states = {i: ReferenceState(root, i, s) for i in frames}
        tasks = [(i, h, c, n) for i in frames for h, c, n in states[i].todo()]
        done_before = sum(len(states[i].plan) for i in frames) - len(tasks)
        nw = self.n_workers
        bar = _tqdm(progress, total=done_before + len(tasks), initial=done_before,
                    desc=f"{spec.name} references ({nw} worker{'s' if nw != 1 else ''})", unit="chunk")
        estimate = _Estimate(spec.name, bar, nw)
        window: deque = deque()
        pending = iter(tasks)
        finished: set = set()

        def fill():
            limit = IN_FLIGHT_PER_WORKER * max(self.n_workers, 1)
            while len(window) < limit:
                t = next(pending, None)
                if t is None:
                    return
                i, h, c, n = t
                if i in finished:
                    continue
                fut = self.client.submit(render_task, job, key, i, h, c, n, pure=False,
                                         key=f"ref-{key}-{i}-{h}-{c}")
                window.append((t, fut))

        try:
            fill()
            while window:
                (i, h, c, n), fut = window.popleft()
                st = states[i]
                if i in finished:
                    fut.cancel()
                    fill()
                    continue
                total, seconds = _result(fut)
                del fut
                if not estimate.done:
                    estimate.first_chunk(seconds, n, [t[3] for t in tasks[1:]], 0, 0.0)
                st.add(h, c, total)
                del total
                bar.update(1)
                if st.complete():
                    st.finish(manifest)
                    finished.add(i)
                    skipped = [w for w in window if w[0][0] == i]
                    for w in skipped:
                        w[1].cancel()
                        window.remove(w)
                    bar.total = done_before + len(tasks) - _skipped(tasks, states, finished)
                    bar.refresh()
                fill()
        except BaseException:
            for _, fut in window:
                fut.cancel()
            for st in states.values():
                st.save()  # interrupted: keep what is done
            raise
        finally:
            bar.close()
        for i in frames:
            if i not in finished:
                states[i].finish(manifest)

    def close(self) -> None:
        try:
            self.client.close()
        except Exception:
            pass
        if self.cluster is not None:
            try:
                self.cluster.close()
            except Exception:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _skipped(tasks, states, finished) -> int:
    """Chunks of finished frames that were never needed (--ref-ceiling stopped them early)."""
    n = 0
    for i in finished:
        st = states[i]
        n += sum(1 for t in tasks if t[0] == i and t[2] >= st.done(t[1]))
    return n


def _result(fut):
    try:
        return fut.result()
    except InputError:
        raise
    except Exception as e:
        from distributed.client import FutureCancelledError

        if isinstance(e, FutureCancelledError):
            raise InputError("the cluster cancelled a reference task (scheduler lost?)") from None
        name = type(e).__name__
        if name == "KilledWorker":
            raise InputError(f"reference task {fut.key} killed its worker repeatedly; see the workers' logs") from None
        msg = str(e).strip().splitlines()
        raise InputError(f"reference task {fut.key} failed: {name}: {msg[-1] if msg else ''}") from None


class LazyExecutor:
    """Starts (or joins) the cluster only when a reference is actually missing."""

    def __init__(self, workers, scheduler, timeout):
        self.args = (workers, scheduler, timeout)
        self.ex: DaskExecutor | None = None

    def ensure(self) -> DaskExecutor:
        if self.ex is None:
            w, sch, t = self.args
            self.ex = DaskExecutor(workers=w, scheduler=sch, timeout=t)
        return self.ex

    def references(self, *a, **kw) -> None:
        self.ensure().references(*a, **kw)

    def close(self) -> None:
        if self.ex is not None:
            self.ex.close()
            self.ex = None


WORKER_BYTES = 1 << 30  # a local worker process: Mitsuba, the scene and a reference wavefront, at least


def max_local_workers() -> int:
    """Local worker processes this machine can run: one per core, as many as its memory holds."""
    mem = physical_memory()
    by_memory = max(1, mem // WORKER_BYTES) if mem else 1 << 30
    return max(1, min(os.cpu_count() or 1, by_memory))


def open_executor(workers: int | None, scheduler: str | None, timeout: float = DEFAULT_TIMEOUT_S):
    """A LazyExecutor, or None when neither is given (render in this process)."""
    if workers is None and scheduler is None:
        return None
    if workers is not None and scheduler is not None:
        raise InputError("--workers and --scheduler exclude each other")
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    if workers is not None and workers > max_local_workers():
        cores, mem = os.cpu_count() or 1, physical_memory()
        raise InputError(f"--workers {workers}: this machine has {cores} core(s)"
                         + (f" and {mem / 1e9:.1f} GB of memory" if mem else "")
                         + f", room for at most {max_local_workers()} local workers (one per core, "
                         f"{WORKER_BYTES / 1e9:.0f} GB each); for more, start a Dask cluster and give --scheduler")
    if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
        raise InputError(f"--scheduler-timeout must be a positive number of seconds, got {timeout!r}")
    return LazyExecutor(workers, scheduler, float(timeout))

