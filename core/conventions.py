"""The conventions more than one room must apply identically, in one home (pure NumPy).

* Demodulation: the albedo term A = max(albedo, DEMOD_EPS) per channel, 1 where the albedo is all
  zero (the denoisers' shared stages, DB_DEMOD_TERMS in denoisers/kernels/common.h, and the BMFR
  dataset export, core/bmfr_dataset.py).
* The radiance cap of sanitising (RADIANCE_MAX): every OpenCL build gets it as DB_RADIANCE_MAX
  (denoisers/cl.py), and the non-OpenCL methods clamp to it.
* The reprojection tests on a sequence's G-buffer, whether a pixel's surface was visible in the
  previous frame (docs/FORMAT.md, "Reprojection tests"): the limits and the extent they derive
  from, applied by the denoisers' shared reprojection (denoisers/stages.py), the metrics' warp
  (metrics/warp.py) and written into the BMFR dataset for the authors' code.
"""
from __future__ import annotations

import numpy as np

DEMOD_EPS = 1e-3
"""Smallest albedo divided by in demodulation (Falcor's SVGF uses the same 1e-3)."""

RADIANCE_MAX = 1e12
"""Sanitised colour is clamped to this: RADIANCE_MAX / DEMOD_EPS squared and summed over a
1024-pixel block stays finite in float32."""


def albedo_term(albedo: np.ndarray, eps: float = DEMOD_EPS) -> np.ndarray:
    """The demodulation term of an (..., 3) albedo, float32, sanitised as the shared stages do
    (non-finite -> 0, negative -> 0): max(albedo, eps) per channel, 1 where all three are 0."""
    a = np.maximum(np.nan_to_num(np.asarray(albedo, np.float32), nan=0.0, posinf=0.0, neginf=0.0), np.float32(0))
    miss = np.all(a == 0, axis=-1, keepdims=True)
    return np.where(miss, np.float32(1), np.where(a > np.float32(eps), a, np.float32(eps))).astype(np.float32)

NORMAL_LIMIT = 0.25
"""Squared normal-vector distance limit (BMFR's scenes, Koskela et al. 2019)."""

POS_LIMIT_PIXELS = 5.12
"""sqrt(pos_limit) = POS_LIMIT_PIXELS * extent / max(width, height).

BMFR used pos_limit = 0.0016 (4 cm) for room-sized (about 10 m) scenes at
1280x720: 0.04 m = 5.12 * 10 m / 1280, i.e. about five pixel footprints of
the visible extent. Scaling with the extent makes the limit unit-free; scaling
with 1/resolution keeps the accepted tap distance a fixed number of pixels.
"""

EXTENT_PERCENTILES = (0.5, 99.5)
"""Per-axis range of hit positions that defines the extent: a few far-away hits do not inflate it."""


def scene_extent(position: np.ndarray, depth: np.ndarray) -> float | None:
    """Diagonal of the (robust) bounding box of the frame's finite hit positions, or None without hits."""
    pos = np.asarray(position, dtype=np.float32).reshape(-1, 3)
    d = np.asarray(depth, dtype=np.float32).reshape(-1)
    step = max(1, d.shape[0] // 65536)  # a regular subsample of pixels is plenty for percentiles
    ok = (d[::step] > 0) & np.isfinite(d[::step]) & np.isfinite(pos[::step]).all(axis=1)
    if ok.sum() < 64:  # few hits: use them all
        step = 1
        ok = (d > 0) & np.isfinite(d) & np.isfinite(pos).all(axis=1)
    pos = pos[::step]
    if not ok.any():
        return None
    lo, hi = np.percentile(pos[ok].astype(np.float64), EXTENT_PERCENTILES, axis=0)
    ext = float(np.linalg.norm(hi - lo))
    return ext if ext > 0 else None


def default_pos_limit(extent: float, width: int, height: int) -> float:
    """The squared world-position limit derived from the scene extent (see POS_LIMIT_PIXELS)."""
    # Capped below the float32 maximum: kernels take it as a float.
    return float(min((POS_LIMIT_PIXELS * extent / max(width, height)) ** 2, 1e38))


def reprojection_limits(position: np.ndarray, depth: np.ndarray, width: int, height: int) -> dict[str, float]:
    """The squared position and normal limits the shared reprojection applies to a sequence whose first
    frame has this G-buffer (position 0 when it has no hits)."""
    ext = scene_extent(position, depth)
    return {"position_limit_squared": default_pos_limit(ext, width, height) if ext is not None else 0.0,
            "normal_limit_squared": NORMAL_LIMIT}
