"""The Mitsuba wrapper: a loaded scene and integrator that traces 1-spp frames with first-hit
features and the light-path split, and reference chunks. Everything Mitsuba-specific lives here
and in variant.py; the choices are explained in docs/RENDERER.md."""
from __future__ import annotations

import time

import numpy as np

from . import camera as cam
from . import gltf
from denoisebench.core.errors import InputError
from .messages import reason
from .scene_spec import SceneSpec, poses
from .scene_xml import withhold_content
from .settings import Settings, derive_seed
from .variant import is_vectorized, mitsuba

# Cut-out (null-transmitting) surfaces the first-hit features look through, at most.
ALPHA_TEST_STEPS = 8
# Derived near plane as a fraction of the derived far plane (Mitsuba's default is 1e-2 / 1e4 scene units).
NEAR_FRACTION = 1e-5


class Renderer:
    """A loaded scene and integrator; renders frames and references of one sequence."""

    def __init__(self, spec: SceneSpec, s: Settings):
        self.mi = mi = mitsuba()
        import drjit as dr

        self.dr = dr
        self.vectorized = is_vectorized()
        self.spec, self.s = spec, s
        # Mitsuba's own warnings while loading are printed lines of their own, ANSI-coloured, and may quote
        # a file; what matters of them is refused below (non-finite geometry) or raised as an error.
        level = mi.log_level()
        mi.set_log_level(mi.LogLevel.Error)
        try:
            t0 = time.perf_counter()
            if spec.kind == "builtin":
                self.scene = mi.load_dict(spec.builtin.build(mi))
            elif spec.kind == "gltf":
                doc, sf = spec.gltf
                self.scene = mi.load_dict(gltf.build(doc, sf.options, mi))
            else:
                self.scene = mi.load_file(str(spec.xml_path))
        except RuntimeError as e:
            msg = reason(e)
            if spec.kind == "xml":  # Mitsuba's message may quote a line of any file a mesh path names
                msg = withhold_content(msg, spec.xml_path)
            raise InputError(f"{spec.source}: Mitsuba cannot load the scene: {msg}") from None
        finally:
            mi.set_log_level(level)
        self.load_s = time.perf_counter() - t0
        self._check_geometry()
        self.integrator = mi.load_dict(s.integrator_dict())
        self.sampler = mi.load_dict({"type": "independent", "sample_count": 1})
        depths = s.split_depths()
        # volpath's depth-limited runs stay aligned with the full one only without media and without
        # fractional opacity (its null-or-not choice then draws depth-dependent numbers): docs/RENDERER.md.
        self.media = any(sh.is_medium_transition() for sh in self.scene.shapes())
        if s.integrator == "volpath" and (self.media or not spec.volpath_split):
            depths = None
        self.split = depths is not None
        split_type = "volpath" if s.integrator == "volpath" else "path"
        self.split_integrators = [mi.load_dict({"type": split_type, "max_depth": d}) for d in depths or ()]
        self.split_samplers = [mi.load_dict({"type": "independent", "sample_count": 1}) for _ in depths or ()]
        self.params = mi.traverse(self.scene) if spec.kind == "builtin" and spec.builtin.animate else None
        # Mask (alpha-cut) materials: features skip their cut-out parts, as a rasteriser's alpha test does.
        self.has_null = any(s.bsdf() is not None and mi.has_flag(s.bsdf().flags(), mi.BSDFFlags.Null)
                            for s in self.scene.shapes())
        # Derived from the scene and the poses alone, so every process rendering this sequence agrees.
        self.near, self.far = self.clip_planes(poses(spec, s))

    def _check_geometry(self) -> None:
        """Mitsuba loads geometry it cannot render (a sphere of radius NaN, NaN vertices) and renders it as
        missed pixels; refuse it instead, as no shape at all."""
        shapes = self.scene.shapes()
        if not shapes:
            raise InputError(f"{self.spec.source}: the scene has no shapes")
        for sh in shapes:
            bb = sh.bbox()
            lo, hi = np.array(list(bb.min), np.float64), np.array(list(bb.max), np.float64)
            empty = np.all(lo == np.inf) and np.all(hi == -np.inf)  # no vertices (yet: an animated mesh)
            if not empty and not (np.isfinite(lo).all() and np.isfinite(hi).all()):
                name = sh.id() or str(sh).split("[", 1)[0].strip()
                raise InputError(f"{self.spec.source}: shape {name!r} has non-finite geometry "
                                 "(NaN or infinite positions or size)")

    def clip_planes(self, ps: list[cam.Pose]) -> tuple[float, float]:
        """The XML sensor's clip planes, else ones that hold the whole bounding box from every pose."""
        if self.spec.clip is not None:
            return tuple(float(v) for v in self.spec.clip)
        bb = self.scene.bbox()
        lo, hi = np.array(bb.min, dtype=np.float64), np.array(bb.max, dtype=np.float64)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo)):
            return cam.NEAR, cam.FAR  # no finite geometry (e.g. an environment map alone)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        reach = max(float(np.linalg.norm(corners - p.position, axis=1).max()) for p in ps)
        # Twice the farthest corner: room for animated objects; far only bounds the ray, so it costs nothing.
        far = 2.0 * reach if reach > 0 else cam.FAR
        return far * NEAR_FRACTION, far

    def set_time(self, t: float) -> None:
        if self.params is not None:
            self.spec.builtin.animate(self.mi, self.params, t)

    def sensor(self, pose: cam.Pose, width: int, height: int):
        mi = self.mi
        return mi.load_dict({
            "type": "perspective", "fov": float(pose.fov_x), "fov_axis": "x",
            "near_clip": float(self.near), "far_clip": float(self.far),
            "to_world": mi.ScalarTransform4f().look_at(origin=pose.position.tolist(), target=pose.target.tolist(),
                                                       up=pose.up.tolist()),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "component_format": "float32", "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": 1},
        })

    def _trace(self, sensor, pos, cam_pos, fwd, samplers):
        """Radiance, first-hit features and the split runs' radiance for rays through film
        positions `pos` in [0,1]^2. samplers: one per split integrator, in the main sampler's state."""
        mi, dr = self.mi, self.dr
        ray, weight = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
        rd = mi.RayDifferential3f(ray)
        L, _, _ = self.integrator.sample(self.scene, self.sampler, rd, None, True)
        L = L * weight
        parts = tuple(integ.sample(self.scene, smp, mi.RayDifferential3f(ray), None, True)[0] * weight
                      for integ, smp in zip(self.split_integrators, samplers))
        si = self.scene.ray_intersect(ray)
        if self.has_null:
            si = self._alpha_test(ray, rd, si)
        hit = si.is_valid()
        zero3 = mi.Vector3f(0.0)
        if not self.vectorized and not hit:
            return (L, zero3, zero3, zero3, 0.0) + parts
        albedo = self._albedo(si, si.bsdf(rd), hit)
        n = si.sh_frame.n
        # Face the camera: two-sided surfaces seen from behind keep a consistent normal.
        n = dr.select(dr.dot(n, ray.d) > 0, -n, n)
        p = si.p
        depth = dr.dot(p - mi.Point3f(cam_pos), mi.Vector3f(fwd))
        return (L, dr.select(hit, mi.Vector3f(albedo), zero3), dr.select(hit, n, zero3),
                dr.select(hit, mi.Vector3f(p), zero3), dr.select(hit, depth, 0.0)) + parts

    def _alpha_test(self, ray, rd, si):
        """Continue past surfaces whose null transmission is at least 1/2 (cut-outs), along the same ray."""
        mi, dr = self.mi, self.dr
        for _ in range(ALPHA_TEST_STEPS):
            valid = si.is_valid()
            tn = si.bsdf(rd).eval_null_transmission(si, valid)
            cut = valid & ((tn[0] + tn[1] + tn[2]) >= 1.5)
            if not self.vectorized and not cut:
                break
            # Re-start on the primary ray itself (not offset along the normal), so positions stay on it.
            t = si.t * (1 + 1e-5) + 1e-4
            nxt = self.scene.ray_intersect(mi.Ray3f(ray.o + ray.d * t, ray.d), cut)
            nxt.t = nxt.t + t
            si = dr.select(cut, nxt, si) if self.vectorized else nxt
        return si

    def _albedo(self, si, bsdf, hit):
        """Noise-free first-hit albedo in [0, 1].

        Lobes with a diffuse part: Mitsuba's diffuse reflectance (the texture
        colour). Purely glossy/specular ones (conductors), where that is not
        defined: the directional albedo at the view direction, estimated with a
        fixed 4x4 stratified grid shared by all pixels, so it carries no noise.
        """
        mi, dr = self.mi, self.dr
        diffuse = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Diffuse)
        albedo = mi.Color3f(bsdf.eval_diffuse_reflectance(si, hit & diffuse))
        other = hit & ~diffuse
        if self.vectorized or bool(other):
            ctx = mi.BSDFContext()

            def body(j, acc):
                # A symbolic loop: unrolling 16 BSDF calls makes LLVM compile for half a minute.
                u = (mi.Float(j // 4) + 0.5) / 4, (mi.Float(j % 4) + 0.5) / 4
                _, w = bsdf.sample(ctx, si, u[0], mi.Point2f(u[1], u[0]), other)
                ok = dr.isfinite(w[0]) & dr.isfinite(w[1]) & dr.isfinite(w[2])
                return j + 1, acc + dr.select(ok, w, 0.0)

            _, acc = dr.while_loop((mi.UInt32(0), mi.Color3f(0.0)), lambda j, acc: j < 16, body)
            albedo = dr.select(other, acc / 16.0, albedo)
        return dr.clip(albedo, 0.0, 1.0)

    def render_frame(self, pose: cam.Pose, jit, seed: int) -> dict[str, np.ndarray]:
        """The 1-spp frame: every pixel's one sample at pixel + 0.5 + jitter (one jitter for all)."""
        mi, dr = self.mi, self.dr
        W, H = self.s.width, self.s.height
        sensor = self.sensor(pose, W, H)
        left, up, fwd = pose.frame()
        k = len(self.split_integrators)
        if self.vectorized:
            for smp in (self.sampler, *self.split_samplers):
                smp.seed(dr.opaque(mi.UInt32, seed), W * H)
            idx = dr.arange(mi.UInt32, W * H)
            y = idx // W
            x = idx - y * W
            pos = mi.Point2f((mi.Float(x) + (0.5 + jit[0])) / W, (mi.Float(y) + (0.5 + jit[1])) / H)
            out = self._trace(sensor, pos, pose.position, fwd, self.split_samplers)
            dr.eval(*out)
            L, a, n, p, d, *parts = (np.asarray(v, dtype=np.float32) for v in out)

            def img(v):
                return np.ascontiguousarray(v.T.reshape(H, W, 3)) if v.ndim == 2 else v.reshape(H, W)

            bufs = {"color": img(L), "albedo": img(a), "normal": img(n), "position": img(p), "depth": img(d)}
            parts = [img(v) for v in parts]
        else:
            # scalar_rgb: one Python call per pixel (slow; install libLLVM >= 16 for llvm_ad_rgb).
            self.sampler.seed(seed)
            bufs = {k: np.zeros((H, W, 3), np.float32) for k in ("color", "albedo", "normal", "position")}
            bufs["depth"] = np.zeros((H, W), np.float32)
            parts = [np.zeros((H, W, 3), np.float32) for _ in range(k)]
            for y in range(H):
                for x in range(W):
                    pos = mi.Point2f((x + 0.5 + jit[0]) / W, (y + 0.5 + jit[1]) / H)
                    # The split runs start from copies of the main sampler's state.
                    clones = [self.sampler.clone() for _ in range(k)]
                    L, a, n, p, d, *ps = self._trace(sensor, pos, pose.position, fwd, clones)
                    for key, v in zip(("color", "albedo", "normal", "position"), (L, a, n, p)):
                        bufs[key][y, x] = [v[0], v[1], v[2]]
                    for img, v in zip(parts, ps):
                        img[y, x] = [v[0], v[1], v[2]]
                    bufs["depth"][y, x] = d
                    self.sampler.advance()
        if self.split:
            bufs.update(split_light(bufs["color"], parts))
        return bufs

    def render_chunk(self, sensor, spp: int, seed: int) -> np.ndarray:
        """Mean of `spp` box-filtered, unjittered samples per pixel, (H, W, 3) float32."""
        img = self.mi.render(self.scene, sensor=sensor, integrator=self.integrator, spp=spp, seed=seed)
        return np.asarray(img, dtype=np.float32)[:, :, :3]


def chunk_sum(r: Renderer, pose: cam.Pose, s: Settings, i: int, half: int, chunk: int, spp: int,
              sensor=None) -> np.ndarray:
    """Task (frame i, half, chunk): the float64 sum of `spp` reference samples per pixel, (H, W, 3).

    Its seed depends only on (sequence seed, frame, half, chunk), so whichever process renders it,
    in whatever order, the sum is the same; sums are combined in plan order (ReferenceState.add).
    """
    if sensor is None:
        sensor = r.sensor(pose, s.width, s.height)
    img = r.render_chunk(sensor, spp, derive_seed(s.seed, "reference", i, "ab"[half], chunk))
    return img.astype(np.float64) * spp


def split_light(color: np.ndarray, parts: list[np.ndarray]) -> dict[str, np.ndarray]:
    """emission, direct, indirect from the colour L and the split runs' [L1[, L2]].

    Differences of float32 values taken in float64 are exact, so each buffer
    is rounded once and their sum equals the colour to within 2 ulp.
    """
    L = color.astype(np.float64)
    runs = [v.astype(np.float64) for v in parts] + [L] * (3 - len(parts))
    if not parts:  # max_depth 1: the colour is all emission
        runs = [L, L, L]
    e, d, i = runs[0], runs[1] - runs[0], runs[2] - runs[1]
    return {"emission": e.astype(np.float32), "direct": d.astype(np.float32), "indirect": i.astype(np.float32)}
