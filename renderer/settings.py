"""Render settings (size, frames, spp, integrator), their validation and memory check, and the seeds."""
from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass

from denoisebench.core.errors import InputError

# Largest reference wavefront (samples in flight): bounds memory at 720p.
MAX_WAVEFRONT = 1 << 22
INTEGRATORS = ("path", "direct", "volpath")
# --ref-ceiling: checks of the halves' ceiling per half (the reference stops at the first one reached).
CEILING_CHECKS = 8
# Peak memory per pixel: 333 bytes measured for a 1-spp frame with features (cornell, llvm_ad_rgb:
# peak RSS 221 MB at 256x256, 532 MB at 1024x1024), plus the float64 sums of both reference halves.
BYTES_PER_PIXEL = 333 + 48
# Disk per pixel and frame, at least: the frame EXR (22 float channels with the light split) and the
# reference (RGB and both halves), 124 bytes raw, about half of it after zip compression.
DISK_BYTES_PER_PIXEL = 62


@dataclass
class Settings:
    width: int
    height: int
    frames: int
    spp_ref: int
    seed: int = 1
    integrator: str = "path"
    max_depth: int = 3
    # Stop a frame's reference once its estimated noise ceiling reaches this PSNR (dB); spp_ref is the cap.
    ref_ceiling: float | None = None
    chunk: int | None = None  # spp per reference chunk; None: derived from the image size (chunk_spp)

    def validate(self) -> None:
        if self.width < 1 or self.height < 1:
            raise InputError(f"bad size {self.width}x{self.height}: width and height must be at least 1")
        if self.frames < 1:
            raise InputError(f"bad frame count {self.frames}: need at least 1 frame")
        if self.spp_ref < 2:
            raise InputError(f"bad reference spp {self.spp_ref}: need at least 2 (two independent halves)")
        if not 0 <= self.seed < 2**32:
            raise InputError(f"bad seed {self.seed}: must be in 0..{2**32 - 1}")
        if self.integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {self.integrator!r} (choose from {', '.join(INTEGRATORS)})")
        if self.max_depth < 1 and self.max_depth != -1:
            raise InputError(f"bad max depth {self.max_depth}: must be >= 1 (or -1 for unbounded)")
        if self.ref_ceiling is not None and not (math.isfinite(self.ref_ceiling) and 0 < self.ref_ceiling < 100):
            raise InputError(f"bad reference ceiling {self.ref_ceiling}: must be a PSNR in dB between 0 and 100")
        need, have = self.memory_estimate(), physical_memory()
        if have is not None and need > have:
            raise InputError(f"size {self.width}x{self.height} cannot be rendered here: it needs about "
                             f"{_bytes(need)} of memory ({BYTES_PER_PIXEL} bytes per pixel), this machine has "
                             f"{_bytes(have)}")

    def disk_estimate(self, frames: int | None = None) -> int:
        """Bytes a sequence's files need at least (DISK_BYTES_PER_PIXEL per pixel and frame)."""
        return self.width * self.height * (self.frames if frames is None else frames) * DISK_BYTES_PER_PIXEL

    def memory_estimate(self) -> int:
        """Bytes of memory rendering needs at this size (the per-pixel part; see BYTES_PER_PIXEL)."""
        return self.width * self.height * BYTES_PER_PIXEL

    def integrator_dict(self) -> dict:
        # Mitsuba's path integrator: max_depth=3 is camera ray + one bounce,
        # with next-event estimation (MIS) at both vertices.
        d = {"type": self.integrator}
        if self.integrator != "direct":
            d["max_depth"] = self.max_depth
        return d

    def split_depths(self) -> tuple[int, ...] | None:
        """max_depth values of the auxiliary `path` runs that split the 1-spp colour, or None.

        Mitsuba's path integrator with max_depth 1 returns only the emission seen
        by the camera ray, with max_depth 2 also the direct light (next-event
        estimation plus emitter hits of the BSDF sample, MIS-weighted); it draws
        the same random numbers in the same order as the full run up to where it
        stops. So does `volpath` in a scene without media and with binary
        opacity, whose null (cut-out) interactions do not count as bounces. With the sampler seeded identically, emission = L1, direct =
        L2 - L1, indirect = L - L2 (docs/RENDERER.md, "Light paths").
        """
        if self.integrator == "direct":
            return (1,)
        # volpath too where the scene allows (no media, no fractional opacity; the Renderer checks): it then
        # draws the same numbers in the same order up to where it stops, and a cut-out is not a bounce.
        return {1: (), 2: (1,)}.get(self.max_depth, (1, 2))

    def chunk_spp(self) -> int:
        if self.chunk is not None:
            return self.chunk
        half = self.spp_ref // 2
        chunk = max(1, min(half, MAX_WAVEFRONT // (self.width * self.height)))
        if self.ref_ceiling is not None:
            # The ceiling is checked after each pair of chunks: at least CEILING_CHECKS per half, or a
            # small image, whose half fits one wavefront, could only stop once the cap is reached.
            chunk = min(chunk, max(1, math.ceil(half / CEILING_CHECKS)))
        return chunk


def physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000
    return f"{n:.1f} PB"


def derive_seed(seed: int, *parts) -> int:
    """A 32-bit seed for one purpose; independent streams for distinct parts."""
    h = hashlib.sha256(":".join(str(p) for p in (seed,) + parts).encode()).digest()
    return int.from_bytes(h[:4], "little")
