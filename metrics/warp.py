"""Motion compensation for the temporal metrics: frame t-1 warped into frame t.

The exact reprojection known from the G-buffer and the cameras (docs/FORMAT.md): pixel (x, y)
of frame t saw world point P (its first hit); P projects with frame t-1's world_to_clip to
continuous pixel coordinates q. Outputs and references are estimates of a pixel's area, centred
at (x + 0.5, y + 0.5), and P was sampled at that centre plus frame t's jitter, so the pixel
centre maps to q - jitter_t: bilinear taps at floor(q - jitter_t - 0.5), the denoisers' pixel
grid (denoisers/stages.py). A tap counts where frame t-1 has a hit there whose position and
normal pass the same tests the denoisers apply (core/conventions.py): squared distances
below pos_limit and NORMAL_LIMIT. Accepted taps are renormalised; a pixel with none, or a miss,
is disoccluded and masked. With identical cameras the warp is the identity on every pixel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from denoisebench.core.conventions import NORMAL_LIMIT, default_pos_limit, scene_extent

from denoisebench.core.errors import InputError

NO_GEOMETRY = "the sequence has no world positions or normals, so frames cannot be warped"


@dataclass
class Geometry:
    """What the warp needs of one frame, checked: float32 G-buffer (as stored), float64 camera."""

    position: np.ndarray  # (H, W, 3)
    normal: np.ndarray  # (H, W, 3)
    depth: np.ndarray  # (H, W), 0 on misses
    world_to_clip: np.ndarray  # (4, 4)
    jitter: np.ndarray  # (2,)

    @classmethod
    def of(cls, frame, shape: tuple[int, int], what: str) -> "Geometry | None":
        """From a renderer Frame (or any object with those attributes); None without positions or normals."""
        pos, nrm = getattr(frame, "position", None), getattr(frame, "normal", None)
        if pos is None or nrm is None:
            return None
        h, w = shape
        try:
            pos = np.asarray(pos, dtype=np.float32).reshape(h, w, 3)
            nrm = np.asarray(nrm, dtype=np.float32).reshape(h, w, 3)
            depth = getattr(frame, "depth", None)
            # Without depth a hit is a non-zero position or normal (misses are 0 in every buffer).
            depth = (np.any(pos != 0, -1) | np.any(nrm != 0, -1)).astype(np.float32) if depth is None else \
                np.asarray(depth, dtype=np.float32).reshape(h, w)
            w2c = np.asarray(frame.world_to_clip, dtype=np.float64).reshape(4, 4)
            jit = np.asarray(frame.jitter, dtype=np.float64).reshape(2)
        except (AttributeError, TypeError, ValueError) as e:
            raise InputError(f"{what}: unusable G-buffer or camera for the temporal warp ({e})") from None
        bad = ~(np.isfinite(pos).all(-1) & np.isfinite(nrm).all(-1) & np.isfinite(depth))
        if bad.any():  # as the denoisers' sanitising: a non-finite sample is a miss
            pos, nrm, depth = pos.copy(), nrm.copy(), depth.copy()
            pos[bad], nrm[bad], depth[bad] = 0.0, 0.0, 0.0
        if not (np.isfinite(w2c).all() and np.isfinite(jit).all()):
            raise InputError(f"{what}: world_to_clip and jitter must be finite")
        return cls(pos, nrm, depth, w2c, jit)


@dataclass
class Taps:
    """Four bilinear taps per pixel into frame t-1: flat indices, renormalised weights, validity."""

    index: np.ndarray  # (4, H, W) int64, flat pixel index in frame t-1 (any value where weight 0)
    weight: np.ndarray  # (4, H, W) float64, sums to 1 on valid pixels, 0 elsewhere
    valid: np.ndarray  # (H, W) bool
    identity: bool  # the cameras are identical: every pixel maps onto itself

    def _gather(self, prev: np.ndarray, weight: np.ndarray) -> np.ndarray:
        h, w = self.valid.shape
        flat = np.asarray(prev, dtype=np.float64).reshape(h * w, -1)
        out = np.zeros((h, w, flat.shape[1]))
        for k in range(4):
            out += weight[k][..., None] * flat[self.index[k]]
        return out

    def warp(self, prev: np.ndarray) -> np.ndarray:
        """Frame t-1's (H, W, C) image resampled into frame t (0 where masked), float64."""
        if self.identity:
            return np.asarray(prev, dtype=np.float64)
        return self._gather(prev, self.weight)

    def warp_variance(self, prev_var: np.ndarray) -> np.ndarray:
        """Variance of warp(X) for independent per-pixel X of variance prev_var: sum of w_k^2 var_k."""
        if self.identity:
            return np.asarray(prev_var, dtype=np.float64)
        return self._gather(prev_var, self.weight ** 2)

    def pack(self) -> dict:
        """Arrays for metrics.shared (int32 indices: exact for any image below 2^31 pixels)."""
        h, w = self.valid.shape
        if self.identity:
            return {"identity": True, "shape": np.array([h, w])}
        return {"identity": False, "shape": np.array([h, w]), "index": self.index.astype(np.int32),
                "weight": self.weight, "valid": self.valid}

    @classmethod
    def unpack(cls, d: dict) -> "Taps":
        h, w = (int(x) for x in d["shape"])
        if d["identity"]:
            return identity_taps(h, w)
        return cls(d["index"], d["weight"], d["valid"], False)


def identity_taps(h: int, w: int) -> Taps:
    idx = np.broadcast_to(np.arange(h * w).reshape(1, h, w), (4, h, w))
    wt = np.zeros((4, h, w))
    wt[0] = 1.0
    return Taps(idx, wt, np.ones((h, w), bool), True)


def reprojection_taps(cur: Geometry, prev: Geometry, pos_limit: float, normal_limit: float = NORMAL_LIMIT) -> Taps:
    """The taps of frame t (`cur`) into frame t-1 (`prev`); see the module docstring."""
    h, w = cur.depth.shape
    if np.array_equal(cur.world_to_clip, prev.world_to_clip):
        return identity_taps(h, w)
    hit = cur.depth > 0
    p = cur.position.astype(np.float64)
    clip = np.concatenate([p, np.ones((h, w, 1))], axis=-1) @ prev.world_to_clip.T
    front = clip[..., 3] > 0
    cw = np.where(front, clip[..., 3], 1.0)
    u = (clip[..., 0] / cw * 0.5 + 0.5) * w - 0.5 - cur.jitter[0]
    v = (0.5 - clip[..., 1] / cw * 0.5) * h - 0.5 - cur.jitter[1]
    # Off-screen anyway beyond a few pixels; the clip keeps floor() in the integers.
    u, v = np.clip(u, -4.0, w + 4.0), np.clip(v, -4.0, h + 4.0)
    x0, y0 = np.floor(u), np.floor(v)
    fx, fy = u - x0, v - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    bil = ((1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy)
    idx = np.empty((4, h, w), np.int64)
    wt = np.empty((4, h, w))
    ppos = prev.position.reshape(-1, 3)
    pnrm = prev.normal.reshape(-1, 3)
    pdep = prev.depth.reshape(-1)
    for k in range(4):
        tx, ty = x0 + (k & 1), y0 + (k >> 1)
        inside = front & hit & (tx >= 0) & (ty >= 0) & (tx < w) & (ty < h)
        j = np.clip(ty, 0, h - 1) * w + np.clip(tx, 0, w - 1)
        dp = ((ppos[j] - p) ** 2).sum(-1)
        dn = ((pnrm[j] - cur.normal.astype(np.float64)) ** 2).sum(-1)
        ok = inside & (pdep[j] > 0) & (dp < pos_limit) & (dn < normal_limit)
        idx[k] = j
        wt[k] = np.where(ok, bil[k], 0.0)
    total = wt.sum(0)
    valid = total > 0
    wt /= np.where(valid, total, 1.0)
    return Taps(idx, wt, valid, False)


class Warper:
    """Streams frames' geometry and gives each frame's taps into the previous one.

    pos_limit: None derives it from the scene extent of the first frame with hits, as the
    denoisers' shared stages do (renderer.reprojection.default_pos_limit).
    """

    def __init__(self, pos_limit: float | None = None, normal_limit: float = NORMAL_LIMIT):
        self.pos_limit_param = pos_limit
        self.normal_limit = float(normal_limit)
        self.pos_limit = pos_limit
        self._prev: Geometry | None = None

    def reset(self) -> None:
        self._prev = None

    def step(self, geo: Geometry) -> Taps | None:
        """Taps of `geo`'s frame into the frame given before (None on the first frame)."""
        prev = self.advance(geo)
        return None if prev is None else self.taps(geo, prev)

    def advance(self, geo: Geometry) -> Geometry | None:
        """Take `geo` as the current frame; the previous frame's geometry when it can be warped."""
        if self.pos_limit is None:
            ext = scene_extent(geo.position, geo.depth)
            if ext is not None:
                h, w = geo.depth.shape
                self.pos_limit = default_pos_limit(ext, w, h)
        prev, self._prev = self._prev, geo
        if prev is None or prev.depth.shape != geo.depth.shape:
            return None
        return prev

    def taps(self, geo: Geometry, prev: Geometry) -> Taps:
        # Without any hit yet there is no limit; only an identical camera can be warped then.
        limit = self.pos_limit if self.pos_limit is not None else 0.0
        return reprojection_taps(geo, prev, limit, self.normal_limit)
