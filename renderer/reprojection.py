"""The reprojection tests on a sequence's G-buffer: whether a pixel's surface was visible in the
previous frame (docs/FORMAT.md, "Reprojection tests").

Pure NumPy. One home for the limits and the extent they derive from, because two rooms must apply
the same tests: the denoisers' shared reprojection (denoisers/stages.py) and the metrics' warp
(metrics/warp.py).
"""
from __future__ import annotations

import numpy as np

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
