"""A frame's two-half reference, chunk by chunk: the plan of chunks, the float64 sums kept in
reference/.partial between runs, the noise-ceiling stop (--ref-ceiling) and the time estimate."""
from __future__ import annotations

import io
import math
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from denoisebench.core.atomic import write_atomic_bytes
from denoisebench.core.sequence import reference_path, write_manifest, write_reference_exr
from .settings import Settings
from .tracer import Renderer, chunk_sum

# Partial reference sums larger than this are stored at most every SAVE_EVERY_S seconds.
SAVE_ALWAYS_BYTES = 1 << 23
SAVE_EVERY_S = 10.0
# Full-reference noise is a quarter of the halves' difference: its PSNR is theirs + 10 log10(4).
CEILING_OFFSET_DB = 10 * math.log10(4.0)


def half_psnr(a: np.ndarray, b: np.ndarray) -> float | None:
    """PSNR (dB, peak 1) between two half-references, each clamped to [0, 1]."""
    mse = float(np.mean((np.clip(a, 0, 1).astype(np.float64) - np.clip(b, 0, 1)) ** 2))
    return None if mse == 0 else 10 * math.log10(1.0 / mse)


def _partial_path(root: Path, i: int) -> Path:
    return Path(root) / "reference" / ".partial" / f"{i:04d}.npz"


def _save_partial(path: Path, state: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, **state)
    write_atomic_bytes(path, buf.getvalue())


def _load_partial(path: Path, shape) -> dict | None:
    try:
        with np.load(path) as z:
            st = {k: z[k] for k in ("sum_a", "sum_b", "done_a", "done_b")}
        if st["sum_a"].shape != shape:
            return None
        return st
    except (OSError, ValueError, KeyError, EOFError):
        return None


def _tqdm(progress: bool, **kw):
    return tqdm(disable=not progress, dynamic_ncols=True, file=sys.stderr, **kw)


def reference_plan(s: Settings) -> list[tuple[int, int, int]]:
    """(half, chunk index, spp) in the fixed order the sums are combined: halves interleaved."""
    halves = (s.spp_ref - s.spp_ref // 2, s.spp_ref // 2)
    chunk = s.chunk_spp()
    plan = []
    counts = [math.ceil(n / chunk) for n in halves]
    for c in range(max(counts)):
        for h in (0, 1):
            if c < counts[h]:
                plan.append((h, c, min(chunk, halves[h] - c * chunk)))
    return plan


class ReferenceState:
    """One frame's reference in progress: float64 sums of both halves, stored in reference/.partial."""

    def __init__(self, root: Path, i: int, s: Settings):
        self.root, self.i, self.s = Path(root), i, s
        self.plan = reference_plan(s)
        self.path = _partial_path(root, i)
        shape = (s.height, s.width, 3)
        st = _load_partial(self.path, shape) if self.path.is_file() else None
        if st is None:
            st = {"sum_a": np.zeros(shape), "sum_b": np.zeros(shape), "done_a": np.array(0), "done_b": np.array(0)}
        self.st = st
        self.saved, self.unsaved = time.monotonic(), False

    def done(self, h: int) -> int:
        return int(self.st["done_a" if h == 0 else "done_b"])

    def spp_done(self, h: int) -> int:
        return sum(n for hh, c, n in self.plan if hh == h and c < self.done(h))

    def todo(self) -> list[tuple[int, int, int]]:
        return [(h, c, n) for h, c, n in self.plan if c >= self.done(h)]

    def add(self, h: int, c: int, total: np.ndarray) -> None:
        """Add chunk c of half h (the next one in plan order) to its half's sum."""
        if c != self.done(h):
            raise RuntimeError(f"reference {self.i}: chunk {c} of half {'ab'[h]} out of order")
        key = "sum_a" if h == 0 else "sum_b"
        self.st[key] = self.st[key] + total
        self.st["done_a" if h == 0 else "done_b"] = np.array(c + 1)
        self.unsaved = True
        # At 720p the sums are 44 MB: store them after each chunk, but not more often than every few seconds.
        if time.monotonic() - self.saved >= SAVE_EVERY_S or self.s.width * self.s.height * 48 < SAVE_ALWAYS_BYTES:
            self.save()

    def save(self) -> None:
        if self.unsaved:
            _save_partial(self.path, self.st)
            self.saved, self.unsaved = time.monotonic(), False

    def ceiling(self) -> float | None:
        """Estimated PSNR of the full reference against the converged image, from the halves so far."""
        na, nb = self.spp_done(0), self.spp_done(1)
        if not na or not nb:
            return None
        p = half_psnr(self.st["sum_a"] / na, self.st["sum_b"] / nb)
        return math.inf if p is None else p + CEILING_OFFSET_DB

    def complete(self) -> bool:
        if not self.todo():
            return True
        # --ref-ceiling: stop where both halves have the same number of chunks and the ceiling is reached.
        if self.s.ref_ceiling is None or self.done(0) != self.done(1):
            return False
        c = self.ceiling()
        return c is not None and c >= self.s.ref_ceiling

    def finish(self, manifest: dict) -> None:
        na, nb = self.spp_done(0), self.spp_done(1)
        a = self.st["sum_a"] / na
        b = self.st["sum_b"] / nb
        ref = ((self.st["sum_a"] + self.st["sum_b"]) / (na + nb)).astype(np.float32)
        write_reference_exr(reference_path(self.root, self.i), ref, a.astype(np.float32), b.astype(np.float32))
        p = half_psnr(a, b)
        fm = manifest["frames"][self.i]
        fm["reference_half_psnr"] = p
        # Each half has ~2x the variance of the mean and the halves differ by
        # the sum of both: the full reference's error is ~1/4 of MSE(a, b).
        fm["reference_psnr_estimate"] = None if p is None else p + CEILING_OFFSET_DB
        if (na, nb) != tuple(manifest["spp"]["reference_halves"]):
            fm["reference_spp"] = [na, nb]  # --ref-ceiling stopped early
        write_manifest(self.root, manifest)
        self.path.unlink(missing_ok=True)


class _Estimate:
    """Prints the estimated render time once, from the measured rate of the first chunk."""

    MIN_S = 60.0  # only long renders get an estimate

    def __init__(self, name: str, bar, parallel: int = 1):
        self.name, self.bar, self.parallel, self.done = name, bar, max(1, parallel), False

    def first_chunk(self, seconds: float, spp: int, chunks_left: list[int], frames_left: int, frame_s: float) -> None:
        if self.done:
            return
        self.done = True
        est = (sum(chunks_left) * seconds / max(spp, 1)) / self.parallel + frames_left * frame_s
        if est >= self.MIN_S:
            workers = f" on {self.parallel} workers" if self.parallel > 1 else ""
            msg = (f"denoisebench: {self.name}: about {_duration(est)} to go{workers} "
                   f"(first reference chunk: {seconds:.1f} s for {spp} spp)")
            self.bar.write(msg, file=sys.stderr)


def _duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def _render_reference(r: Renderer, root: Path, i: int, pose, s: Settings, manifest: dict, progress: bool,
                      estimate: _Estimate | None = None, left: tuple = ()) -> None:
    ref = ReferenceState(root, i, s)
    todo = ref.todo()
    sensor = None
    bar = _tqdm(progress, total=len(ref.plan), initial=len(ref.plan) - len(todo), desc=f"  reference {i:04d}",
                unit="chunk", leave=False)
    try:
        for h, c, n in todo:
            if ref.complete():
                break
            if sensor is None:
                sensor = r.sensor(pose, s.width, s.height)
            t0 = time.perf_counter()
            total = chunk_sum(r, pose, s, i, h, c, n, sensor)
            if estimate is not None and not estimate.done:
                frames_left, frame_s = left
                later = [n2 for _, _, n2 in ref.plan] * max(frames_left - 1, 0)
                estimate.first_chunk(time.perf_counter() - t0, n, [n2 for _, _, n2 in todo[1:]] + later,
                                     frames_left - 1, frame_s)
            ref.add(h, c, total)
            bar.update(1)
    except BaseException:
        ref.save()  # interrupted: keep what is done
        raise
    finally:
        bar.close()
    ref.finish(manifest)
