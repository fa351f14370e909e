"""An analytic synthetic sequence: a ground plane and a few boxes, ray cast in NumPy.

Frames are `renderer.sequence.Frame` objects whose camera (world_to_clip,
jitter, camera_position) and G-buffer (position, normal, depth, albedo) are
mutually consistent under the convention of docs/FORMAT.md, so reprojection
can be tested exactly. Colour is a sun-lit Lambertian shading with hard box
shadows plus sky light; the "1-spp" noise is multiplicative, mean-preserving
(exponential-like), so `reference` (the noise-free shading at the same
sample) is its expectation. Not a path tracer: it exercises the denoisers'
data paths, timing and temporal logic without Mitsuba.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from denoisebench.renderer.camera import jitter as halton_jitter
from denoisebench.core.exr import write_rgb
from denoisebench.core.sequence import Frame, frame_path, reference_path, write_frame_exr, write_manifest

SKY_TOP = np.array([0.35, 0.55, 1.0], dtype=np.float32)
SKY_HORIZON = np.array([0.9, 0.9, 1.0], dtype=np.float32)
SUN_DIR = np.array([0.45, 0.8, 0.4]) / np.linalg.norm([0.45, 0.8, 0.4])
SUN = 3.0
AMBIENT = 0.35

# (min corner, max corner, albedo) in metres at scale 1.
BOXES = (
    ((-2.5, 0.0, -1.5), (-0.5, 1.5, 0.5), (0.8, 0.25, 0.2)),
    ((0.8, 0.0, -2.5), (2.2, 2.5, -1.1), (0.2, 0.7, 0.3)),
    ((0.5, 0.0, 1.0), (1.5, 0.8, 2.0), (0.25, 0.35, 0.85)),
)
GROUND_HALF = 8.0


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL-style projection: camera looks down -z, clip z in [-w, w]."""
    t = 1.0 / math.tan(math.radians(fov_y_deg) / 2)
    return np.array([
        [t / aspect, 0, 0, 0],
        [0, t, 0, 0],
        [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
        [0, 0, -1, 0],
    ], dtype=np.float64)


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-view matrix and the camera-to-world rotation (columns right, up, back)."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    upv = np.cross(right, fwd)
    rot = np.stack([right, upv, -fwd], axis=1)
    view = np.eye(4)
    view[:3, :3] = rot.T
    view[:3, 3] = -rot.T @ eye
    return view, rot


@dataclass
class SyntheticSequence:
    """A deterministic synthetic sequence; index it or iterate it for `Frame`s.

    scale: world units per metre (1000 gives a millimetre scene with the same images).
    static: the camera never moves. cut_at: from this frame on, the camera and
    the scene jump 40 m along x and the camera turns by 180 degrees: a camera
    cut to a place no earlier frame saw. jitter: Halton(2,3)
    subpixel offsets, else 0. nan_fraction: share of pixels whose colour is
    replaced by NaN, +Inf or -Inf (and 1/10 of that share of G-buffer values).
    """

    width: int = 128
    height: int = 72
    frames: int = 8
    seed: int = 0
    scale: float = 1.0
    static: bool = False
    cut_at: int | None = None
    jitter: bool = True
    nan_fraction: float = 0.0
    noise: bool = True
    fov_y: float = 50.0
    orbit_deg_per_frame: float = 0.6
    _cache: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return self.frames

    def __iter__(self):
        for i in range(self.frames):
            yield self[i]

    def camera(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(world_to_clip, camera_position, jitter) of a frame."""
        t = 0 if self.static else index
        ang = math.radians(35.0 + self.orbit_deg_per_frame * t)
        origin = self._origin(index)
        if self.cut_at is not None and index >= self.cut_at:
            ang += math.pi
        eye = np.array([7.0 * math.sin(ang), 3.2 + 0.01 * t, 7.0 * math.cos(ang)]) * self.scale + origin
        target = np.array([0.0, 0.6, 0.0]) * self.scale + origin
        view, _ = look_at(eye, target)
        proj = perspective(self.fov_y, self.width / self.height, 0.05 * self.scale, 100.0 * self.scale)
        jit = np.array(halton_jitter(index)) if self.jitter else np.zeros(2)
        return proj @ view, eye, jit

    def _origin(self, index: int) -> np.ndarray:
        cut = self.cut_at is not None and index >= self.cut_at
        return np.array([40.0 * self.scale if cut else 0.0, 0.0, 0.0])

    def __getitem__(self, index: int) -> Frame:
        if index < 0:
            index += self.frames
        if not 0 <= index < self.frames:
            raise IndexError(index)
        w2c, eye, jit = self.camera(index)
        W, H, s = self.width, self.height, self.scale
        inv = np.linalg.inv(w2c)
        xs = (np.arange(W) + 0.5 + jit[0]) / W * 2 - 1
        ys = 1 - (np.arange(H) + 0.5 + jit[1]) / H * 2
        ndc = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None], 0.5, 1.0), axis=-1).reshape(-1, 4)
        wp = ndc @ inv.T
        d = wp[:, :3] / wp[:, 3:] - eye
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        origin = self._origin(index)
        eye_world, eye = eye, eye - origin  # intersect in scene-local coordinates

        t_hit = np.full(d.shape[0], np.inf)
        nrm = np.zeros_like(d)
        alb = np.zeros_like(d)
        # Ground plane y = 0 inside |x|, |z| < GROUND_HALF.
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = -eye[1] / d[:, 1]
        pg = eye + tg[:, None] * d
        okg = (tg > 0) & (np.abs(pg[:, 0]) < GROUND_HALF * s) & (np.abs(pg[:, 2]) < GROUND_HALF * s)
        t_hit[okg] = tg[okg]
        nrm[okg] = (0, 1, 0)
        check = (np.floor(pg[:, 0] / s) + np.floor(pg[:, 2] / s)) % 2 == 0
        alb[okg] = np.where(check[okg, None], 0.7, 0.25)
        for lo, hi, colour in BOXES:
            tb, nb = _ray_box(eye, d, np.array(lo) * s, np.array(hi) * s)
            closer = tb < t_hit
            t_hit[closer] = tb[closer]
            nrm[closer] = nb[closer]
            alb[closer] = colour
        hit = np.isfinite(t_hit)
        pos_local = eye + np.where(hit, t_hit, 0)[:, None] * d
        fwd = _forward(eye, s)
        depth = np.where(hit, (pos_local - eye) @ fwd, 0.0)
        pos = np.where(hit[:, None], pos_local + origin, 0.0)

        lit = np.clip(nrm @ SUN_DIR, 0, None)
        shadow = np.zeros(d.shape[0], dtype=bool)
        shadow_origin = pos_local + nrm * (1e-4 * s)
        sun = np.broadcast_to(SUN_DIR, d.shape)
        for lo, hi, _ in BOXES:
            tb, _n = _ray_box_many(shadow_origin, sun, np.array(lo) * s, np.array(hi) * s)
            shadow |= np.isfinite(tb)
        irr = AMBIENT + SUN * lit * (~shadow)
        sky = SKY_HORIZON + (SKY_TOP - SKY_HORIZON) * np.clip(d[:, 1:2], 0, 1)
        ref = np.where(hit[:, None], alb * irr[:, None], sky)

        rng = np.random.default_rng([self.seed, index])
        if self.noise:
            # Mean-1 multiplicative noise with a heavy tail (fireflies).
            g = rng.gamma(0.5, 2.0, size=(d.shape[0], 1))
            color = np.where(hit[:, None], ref * g, ref)
        else:
            g = np.ones((d.shape[0], 1))
            color = ref.copy()
        # The optional split (docs/FORMAT.md): sky seen by the camera ray is emission, the sun
        # direct light, the ambient term stands in for indirect light; they sum to the colour.
        emission = np.where(hit[:, None], 0.0, ref)
        direct = np.where(hit[:, None], alb * (SUN * lit * (~shadow))[:, None] * g, 0.0)
        indirect = np.where(hit[:, None], alb * AMBIENT * g, 0.0)

        def img(a, c=3):
            return np.ascontiguousarray(a.reshape(H, W, c) if c > 1 else a.reshape(H, W), dtype=np.float32)

        color, albedo, normal, position, depthi = img(color), img(alb), img(nrm), img(pos), img(depth, 1)
        if self.nan_fraction > 0:
            bad = rng.random((H, W)) < self.nan_fraction
            vals = rng.choice(np.array([np.nan, np.inf, -np.inf], dtype=np.float32), size=(H, W, 3))
            color[bad] = vals[bad]
            for buf in (albedo, normal, position):
                g = rng.random((H, W)) < self.nan_fraction / 10
                buf[g] = np.nan
            g = rng.random((H, W)) < self.nan_fraction / 10
            depthi[g] = np.inf
        return Frame(index=index, color=color, albedo=albedo, normal=normal, position=position, depth=depthi,
                     world_to_clip=w2c, camera_position=eye_world, jitter=jit, reference=img(ref),
                     emission=img(emission), direct=img(direct), indirect=img(indirect))


def _forward(eye, s):
    f = np.array([0.0, 0.6, 0.0]) * s - eye
    return f / np.linalg.norm(f)


def _ray_box(o, d, lo, hi):
    """Slab test of rays (origin o, dirs d) against an AABB: t (inf on miss) and hit normals."""
    return _ray_box_many(np.broadcast_to(o, d.shape), d, lo, hi)


def _ray_box_many(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t0 = (lo - o) * inv
        t1 = (hi - o) * inv
    tmin = np.minimum(t0, t1)
    tmax = np.maximum(t0, t1)
    tmin = np.nan_to_num(tmin, nan=-np.inf)
    tmax = np.nan_to_num(tmax, nan=np.inf)
    tn = tmin.max(axis=1)
    tf = tmax.min(axis=1)
    ok = (tf >= np.maximum(tn, 0)) & (tn > 0)
    t = np.where(ok, tn, np.inf)
    axis = tmin.argmax(axis=1)
    n = np.zeros_like(d)
    rows = np.arange(d.shape[0])
    n[rows, axis] = -np.sign(d[rows, axis])
    return t, n


def write_sequence(seq: SyntheticSequence, root) -> Path:
    """Write `seq` as a sequence directory (docs/FORMAT.md) through renderer.sequence's writers."""
    root = Path(root)
    frames = []
    for f in seq:
        write_frame_exr(frame_path(root, f.index), f.color, f.albedo, f.normal, f.position, f.depth,
                        **{k: getattr(f, k) for k in f.channels})
        write_rgb(reference_path(root, f.index), f.reference)
        frames.append({"index": f.index, "world_to_clip": f.world_to_clip.tolist(),
                       "camera_position": list(map(float, f.camera_position)), "jitter": list(map(float, f.jitter))})
    write_manifest(root, {
        "format": 1,
        "scene": {"name": "synthetic", "kind": "synthetic", "scale": seq.scale, "seed": seq.seed},
        "resolution": [seq.width, seq.height],
        "frame_count": len(frames),
        "frames": frames,
    })
    return root
