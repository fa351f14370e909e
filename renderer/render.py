"""Render a sequence: what is missing of its 1-spp frames and references, under a lock, into the cache.

The layout on disk is docs/FORMAT.md ("Sequences"); the choices are explained in docs/RENDERER.md.
The scene and settings are resolved in scene_spec.py and settings.py, traced in tracer.py, and the
references accumulated in reference.py.
"""
from __future__ import annotations

import fcntl
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from . import camera as cam
from denoisebench.core.atomic import ensure_space, write_atomic_bytes
from denoisebench.core.errors import InputError
from .reference import _Estimate, _render_reference, _tqdm
from .scene_spec import SceneSpec, cache_key, poses
from denoisebench.core.sequence import FORMAT_VERSION, MANIFEST, frame_path, reference_path, write_frame_exr, write_manifest
from .settings import Settings, derive_seed
from .tracer import Renderer
from .variant import mitsuba, variant

# Frame 0 with more primary rays missing than this gets a warning.
MISS_WARN = 0.5
# Wall-clock seconds per frame and reference (informational; includes JIT compilation on the first frame).
TIMINGS = "timings.json"


class _Lock:
    """Exclusive right to write one sequence; waits for another holder (the kernel frees it if that dies)."""

    def __init__(self, root: Path, timeout: float | None = None):
        self.path = Path(root) / ".lock"
        self.timeout = timeout

    def __enter__(self):
        self.f = open(self.path, "w")
        if self._try():
            return self
        limit = "" if self.timeout is None else f" (at most {self.timeout:g} s, --lock-timeout)"
        print(f"denoisebench: another process is rendering {self.path.parent.name}; waiting for it{limit}",
              file=sys.stderr)
        t0 = time.monotonic()
        while not self._try():
            if self.timeout is not None and time.monotonic() - t0 >= self.timeout:
                self.f.close()
                raise InputError(f"{self.path.parent}: another process is still rendering this sequence after "
                                 f"{self.timeout:g} s; try again later or raise --lock-timeout") from None
            time.sleep(0.2)
        return self

    def _try(self) -> bool:
        try:
            fcntl.flock(self.f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError:
            return False

    def __exit__(self, *exc):
        fcntl.flock(self.f, fcntl.LOCK_UN)
        self.f.close()


def _is_complete(root: Path, frames: int) -> bool:
    try:
        done = json.loads((root / MANIFEST).read_text()).get("complete")
    except (OSError, json.JSONDecodeError, AttributeError):
        return False
    return bool(done) and all(frame_path(root, i).is_file() and reference_path(root, i).is_file()
                              for i in range(frames))


def reference_sources(spec: SceneSpec, frames: list[dict]) -> list[int]:
    """Per frame, the earliest frame whose reference it shares: the one with the same camera (pose and
    projection) and the same animation state. A reference is box-filtered and unjittered (the
    jitter moves only the 1-spp frame), so such frames would render the same image's estimate again:
    a static hold renders its reference once, at the preset's spp, instead of once per frame. A
    built-in scene animated without a recorded state shares nothing."""
    b = spec.builtin
    if b is not None and b.animate is not None and b.state is None:
        return [f["index"] for f in frames]
    first: dict[str, int] = {}
    return [first.setdefault(json.dumps([f["world_to_clip"], f["camera_position"], f["fov_x"], f.get("animation")]),
                             f["index"]) for f in frames]


def manifest_for(spec: SceneSpec, s: Settings, key: str, mitsuba_version: str, variant: str,
                 clip: tuple[float, float] = (cam.NEAR, cam.FAR), split: bool | None = None) -> dict:
    """split: whether frames carry the light-path channels (None: whenever the settings allow it)."""
    near, far = clip
    if split is None:
        split = s.split_depths() is not None
    split_by = "volpath" if s.integrator == "volpath" else "path"
    frames = []
    for i, pose in enumerate(poses(spec, s)):
        _, _, fwd = pose.frame()
        frames.append({
            "index": i,
            "time": i / spec.camera.fps,
            "world_to_clip": cam.world_to_clip(pose, s.width, s.height, near, far).tolist(),
            "camera_position": pose.position.tolist(),
            "camera_forward": fwd.tolist(),
            "camera_target": pose.target.tolist(),
            "camera_up": pose.up.tolist(),
            "fov_x": pose.fov_x,
            "jitter": list(cam.jitter(i)),
            "seed": derive_seed(s.seed, "frame", i),
        })
        if spec.builtin is not None and spec.builtin.state is not None:
            frames[-1]["animation"] = spec.builtin.state(i / spec.camera.fps)
    for f, j in zip(frames, reference_sources(spec, frames)):
        if j != f["index"]:
            f["reference_of"] = j
    return {
        "format_version": FORMAT_VERSION,
        "complete": False,
        "cache_key": key,
        "scene": {"name": spec.name, "kind": spec.kind, "source": spec.source, **spec.identity},
        **({"attribution": spec.attribution} if spec.attribution else {}),
        "camera_path": {"source": spec.camera.source, **spec.camera.to_dict()},
        "resolution": [s.width, s.height],
        "frame_count": s.frames,
        "spp": {"frame": 1, "reference": s.spp_ref, "reference_halves": [s.spp_ref - s.spp_ref // 2, s.spp_ref // 2],
                "reference_chunk": s.chunk_spp()},
        "seed": s.seed,
        "seeds": "frame: sha256('SEED:frame:I'); reference chunk: sha256('SEED:reference:I:HALF:CHUNK'); first 4 bytes LE",
        "integrator": s.integrator_dict(),
        "channels": ["emission", "direct", "indirect"] if split else [],
        "light_split": (f"emission = {split_by} max_depth 1, direct = max_depth 2 minus 1, indirect = the colour "
                        "minus max_depth 2, same seed and samples as the colour" if split else None),
        "reconstruction_filter": "box",
        "jitter": "Halton(2,3) at index frame+1, minus 0.5 (pixels)",
        "camera": {"model": "pinhole", "near": near, "far": far,
                   "clip_source": "scene sensor" if spec.clip is not None else "bounding box",
                   "ndc": "x right, y up in [-1,1]; z in [0,1] from near to far; clip.w = view depth"},
        "reference_psnr": "reference_half_psnr: PSNR(dB, peak 1, clamped to [0,1]) between the two halves",
        "mitsuba": {"version": mitsuba_version, "variant": variant},
        "frames": frames,
    }


def sequence_root(spec: SceneSpec, s: Settings, cache_dir: Path, mitsuba_version: str, variant: str) -> tuple[Path, str]:
    key = cache_key(spec, s, mitsuba_version, variant)
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in spec.name)
    return Path(cache_dir) / f"{safe}-{s.width}x{s.height}-{s.frames}f-{s.spp_ref}spp-{key}", key


def render_sequence(spec: SceneSpec, s: Settings, cache_dir: Path, progress: bool = True, executor=None,
                    lock_timeout: float | None = None) -> Path:
    """Render what is missing of the sequence; return its directory.

    executor: None renders references in this process; a renderer.distributed.DaskExecutor renders
    their chunks on its workers. Both give the same bytes (docs/RENDERER.md, "Distributed references").
    """
    s.validate()

    mi = mitsuba()
    var = variant()
    root, key = sequence_root(spec, s, cache_dir, mi.__version__, var)
    mpath = root / MANIFEST
    if _is_complete(root, s.frames):
        return root
    # Load the scene first: a scene Mitsuba rejects fails before anything is written.
    r = Renderer(spec, s)
    if executor is not None and hasattr(executor, "ensure"):
        executor.ensure()  # and so does a cluster that cannot be reached
    # Refused before hours of work, not after them (and before anything is written).
    ensure_space(root, s.disk_estimate(sum(not reference_path(root, i).is_file() for i in range(s.frames))))
    root.mkdir(parents=True, exist_ok=True)
    with _Lock(root, lock_timeout):
        if _is_complete(root, s.frames):
            return root  # another process finished it while we waited
        for d in (root, root / "frames", root / "reference", root / "reference" / ".partial"):
            for tmp in d.glob(".*.tmp") if d.is_dir() else ():
                tmp.unlink(missing_ok=True)  # left by a killed writer; we hold the lock
        manifest = manifest_for(spec, s, key, mi.__version__, var, (r.near, r.far), r.split)
        # A format-1 sequence of the same settings has the same references (its frames lack the
        # optional channels): reuse them instead of rendering them again.
        old_key = cache_key(spec, s, mi.__version__, var, format_version=1)
        old_root = root.with_name(f"{root.name[:-len(key)]}{old_key}")
        _adopt_references(old_root, root, manifest)
        if mpath.is_file():
            try:
                old = json.loads(mpath.read_text())
                for f, o in zip(manifest["frames"], old.get("frames", [])):
                    for k in ("reference_half_psnr", "reference_psnr_estimate", "reference_spp"):
                        if k in o:
                            f[k] = o[k]
            except (OSError, json.JSONDecodeError):
                pass
        write_manifest(root, manifest)
        ps = poses(spec, s)
        try:
            timings = json.loads((root / TIMINGS).read_text())["frames"]
        except (OSError, ValueError, KeyError, TypeError):
            timings = {}

        def write_timings():
            write_atomic_bytes(root / TIMINGS, json.dumps(
                {"variant": var, "cpu_count": os.cpu_count(), "scene_load_s": round(r.load_s, 3),
                 "frames": timings}, indent=1).encode())

        need_ref = [i for i in range(s.frames) if manifest["frames"][i].get("reference_of", i) == i and (
                    not reference_path(root, i).is_file() or "reference_half_psnr" not in manifest["frames"][i])]
        if executor is None:
            _render_here(r, root, ps, s, manifest, timings, need_ref, write_timings, progress)
        else:
            _render_frames(r, root, ps, manifest, timings, write_timings, progress, spec.name)
            executor.references(spec, s, key, root, manifest, need_ref, progress)
        _share_references(root, manifest)
        manifest["complete"] = True
        write_manifest(root, manifest)
        _rmdir_quiet(root / "reference" / ".partial")
    return root


def _render_one_frame(r: Renderer, root: Path, i: int, pose, manifest: dict, tm: dict) -> None:
    fm = manifest["frames"][i]
    t0 = time.perf_counter()
    b = r.render_frame(pose, fm["jitter"], fm["seed"])
    write_frame_exr(frame_path(root, i), **b)
    if i == 0:
        _warn_misses(r.spec, b["depth"], r.near, r.far)
    tm["frame_s"] = round(time.perf_counter() - t0, 4)


def _render_frames(r: Renderer, root: Path, ps, manifest: dict, timings: dict, write_timings, progress: bool,
                   name: str) -> None:
    """The 1-spp frames only (their references are rendered elsewhere)."""
    todo = [i for i in range(len(ps)) if not frame_path(root, i).is_file()]
    bar = _tqdm(progress, total=len(ps), initial=len(ps) - len(todo), desc=f"{name} frames", unit="frame")
    try:
        for i in todo:
            r.set_time(manifest["frames"][i]["time"])
            _render_one_frame(r, root, i, ps[i], manifest, timings.setdefault(str(i), {}))
            write_timings()
            bar.update(1)
    finally:
        bar.close()


def _render_here(r: Renderer, root: Path, ps, s: Settings, manifest: dict, timings: dict, need_ref: list,
                 write_timings, progress: bool) -> None:
    bar = _tqdm(progress, total=s.frames, desc=f"{r.spec.name} frames", unit="frame")
    estimate = _Estimate(r.spec.name, bar)
    frame_s = 0.0
    try:
        for i, pose in enumerate(ps):
            fm = manifest["frames"][i]
            need_frame = not frame_path(root, i).is_file()
            if not (need_frame or i in need_ref):
                bar.update(1)
                continue
            r.set_time(fm["time"])
            tm = timings.setdefault(str(i), {})
            if need_frame:
                _render_one_frame(r, root, i, pose, manifest, tm)
                frame_s = tm["frame_s"]
            if i in need_ref:
                t0 = time.perf_counter()
                left = (sum(1 for j in need_ref if j >= i), frame_s)
                _render_reference(r, root, i, pose, s, manifest, progress, estimate, left)
                tm["reference_s"] = round(time.perf_counter() - t0, 4)
            write_timings()
            bar.update(1)
    finally:
        bar.close()


def _link(src: Path, dst: Path) -> None:
    """dst becomes src's file (a hard link, else a copy), atomically."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.link.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


SHARED_FIELDS = ("reference_half_psnr", "reference_psnr_estimate", "reference_spp")


def _share_references(root: Path, manifest: dict) -> None:
    """Give each frame that shares another's reference (`reference_of`) that reference and its noise figures."""
    frames = manifest["frames"]
    for f in frames:
        j = f.get("reference_of")
        if j is None:
            continue
        src, dst = reference_path(root, j), reference_path(root, f["index"])
        if not (dst.is_file() and os.path.samefile(src, dst)):
            _link(src, dst)
        for k in SHARED_FIELDS:
            if k in frames[j]:
                f[k] = frames[j][k]
    write_manifest(root, manifest)


def _adopt_references(old_root: Path, root: Path, manifest: dict) -> None:
    """Hard-link (or copy) the complete references of `old_root` that `root` lacks."""
    try:
        old = json.loads((old_root / MANIFEST).read_text())
    except (OSError, json.JSONDecodeError):
        return
    if not old.get("complete") or old.get("format_version") != 1:
        return
    for f, o in zip(manifest["frames"], old.get("frames", [])):
        src, dst = reference_path(old_root, f["index"]), reference_path(root, f["index"])
        if dst.is_file() or not src.is_file() or "reference_half_psnr" not in o:
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = dst.with_name(f".{dst.name}.adopt.tmp")
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
        for k in ("reference_half_psnr", "reference_psnr_estimate", "reference_spp"):
            if k in o:
                f[k] = o[k]
    write_manifest(root, manifest)


def _warn_misses(spec: SceneSpec, depth: np.ndarray, near: float, far: float) -> None:
    miss = float(np.mean(depth <= 0))
    if miss > MISS_WARN:
        print(f"denoisebench: warning: {spec.name}: {miss:.0%} of frame 0's pixels miss the scene (clip planes "
              f"{near:g} to {far:g} scene units); denoisers will spread light into the empty pixels",
              file=sys.stderr)


def _rmdir_quiet(d: Path) -> None:
    try:
        d.rmdir()
    except OSError:
        pass
