"""Render a sequence: 1-spp frames with first-hit features, and two-half references.

Everything Mitsuba-specific lives here and in variant.py. The layout on disk is
docs/FORMAT.md ("Sequences"); the choices are explained in docs/RENDERER.md.
"""
from __future__ import annotations

import fcntl
import hashlib
import io
import json
import math
import os
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import camera as cam
from .errors import InputError
from .atomic import write_atomic_bytes
from .sequence import (FORMAT_VERSION, MANIFEST, frame_path, reference_path, write_frame_exr, write_manifest,
                       write_reference_exr)

# Bump when a change here changes pixels or the manifest (it is part of the cache key).
# 5: clip planes from the XML sensor or the scene's bounding box.
RENDER_VERSION = 5
# Cut-out (null-transmitting) surfaces the first-hit features look through, at most.
ALPHA_TEST_STEPS = 8
# Largest reference wavefront (samples in flight): bounds memory at 720p.
MAX_WAVEFRONT = 1 << 22
INTEGRATORS = ("path", "direct", "volpath")
# Peak memory per pixel: 333 bytes measured for a 1-spp frame with features (cornell, llvm_ad_rgb:
# peak RSS 221 MB at 256x256, 532 MB at 1024x1024), plus the float64 sums of both reference halves.
BYTES_PER_PIXEL = 333 + 48
# Derived near plane as a fraction of the derived far plane (Mitsuba's default is 1e-2 / 1e4 scene units).
NEAR_FRACTION = 1e-5
# Frame 0 with more primary rays missing than this gets a warning.
MISS_WARN = 0.5
# Wall-clock seconds per frame and reference (informational; includes JIT compilation on the first frame).
TIMINGS = "timings.json"

# Partial reference sums larger than this are stored at most every SAVE_EVERY_S seconds.
SAVE_ALWAYS_BYTES = 1 << 23
SAVE_EVERY_S = 10.0
# Called after each stored reference chunk (tests use it to simulate a kill).
_after_chunk = None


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
        stops. With the sampler seeded identically, emission = L1, direct =
        L2 - L1, indirect = L - L2 (docs/RENDERER.md, "Light paths").
        """
        if self.integrator == "direct":
            return (1,)
        if self.integrator == "path":
            return {1: (), 2: (1,)}.get(self.max_depth, (1, 2))
        return None  # volpath: medium sampling draws numbers in a depth-dependent order

    def chunk_spp(self) -> int:
        if self.chunk is not None:
            return self.chunk
        half = self.spp_ref // 2
        return max(1, min(half, MAX_WAVEFRONT // (self.width * self.height)))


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


def _file_sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ------------------------------------------------------------------ scenes
@dataclass
class SceneSpec:
    """A scene before loading: a built-in name or a Mitsuba XML path, and its camera path."""

    name: str
    kind: str  # "builtin" | "xml" | "gltf"
    camera: cam.CameraPath
    source: str
    identity: dict = field(default_factory=dict)  # what of the scene changes pixels
    builtin: object = None
    xml_path: Path | None = None
    xml_fov: tuple = (None, None)  # the scene's own (fov, fov_axis), used when the camera path has none
    gltf: object = None  # (gltf.Document, scenefile.SceneFile)
    attribution: dict = field(default_factory=dict)  # title, author, licence, ... (shown in the report)
    integrator: str | None = None  # the integrator this scene needs when the user names none
    resolve_as: tuple = ()  # (scene, scene_dir) that resolve_scene was given, for Dask workers
    clip: tuple | None = None  # the XML sensor's (near_clip, far_clip); None: derived from the bounding box


# Mitsuba's limit on nested <include> directives (MI_XML_INCLUDE_MAX_RECURSION).
MAX_INCLUDE_DEPTH = 15


def _parse_xml(path: Path):
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise InputError(f"{path}: malformed XML ({e})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


class _XmlScene:
    """A scene XML as Mitsuba reads it: <include>s inlined and $parameters from <default>s substituted.

    Like Mitsuba's parser (src/core/xml.cpp): nodes are visited in document order; a <default>
    defines a parameter unless it is already defined; `$name` in any attribute is replaced,
    longest names first, and an undefined one is an error; relative file names (includes,
    meshes, textures) resolve against the main file's folder, after any <path> folders.
    `files` lists every file the scene opens, the XML itself and its includes first.
    """

    def __init__(self, path: Path):
        self.path = path
        self.params: dict[str, str] = {}
        self.search: list[Path] = [path.parent]
        self.files: list[Path] = [path]
        self.root = _parse_xml(path)
        self._expand(self.root, path, 0)

    def resolve(self, name: str) -> Path:
        p = Path(name)
        if p.is_absolute():
            return p
        for d in self.search:
            if (d / p).exists():
                return d / p
        return self.search[-1] / p

    def _substitute(self, el, where: Path) -> None:
        for k, v in el.attrib.items():
            if "$" not in v:
                continue
            for name in sorted(self.params, key=len, reverse=True):
                v = v.replace("$" + name, self.params[name])
            if "$" in v:
                raise InputError(f"{where}: undefined parameter in {el.tag} {k}={el.attrib[k]!r} (no <default> for it)")
            el.attrib[k] = v

    def _expand(self, parent, where: Path, depth: int) -> None:
        children = list(parent)
        for child in children:
            if not isinstance(child.tag, str):
                continue  # comments, processing instructions
            self._substitute(child, where)
            if child.tag == "default":
                name = child.get("name", "")
                if not name:
                    raise InputError(f"{where}: <default> needs a non-empty name")
                self.params.setdefault(name, child.get("value", ""))
            elif child.tag == "path" and parent is self.root:
                d = Path(child.get("value", ""))
                d = d if d.is_absolute() else where.parent / d
                if not d.is_dir():
                    raise InputError(f"{where}: <path> folder not found: {d}")
                self.search.insert(0, d)
            elif child.tag == "include":
                inc = self.resolve(child.get("filename", ""))
                if not inc.is_file():
                    raise InputError(f"{where}: included file not found: {inc}")
                if depth + 1 > MAX_INCLUDE_DEPTH:
                    raise InputError(f"{where}: more than {MAX_INCLUDE_DEPTH} nested <include>s")
                self.files.append(inc)
                sub = _parse_xml(inc)
                # An included <scene> contributes its children; any other root element is itself inlined.
                holder = ET.Element("scene")
                holder.extend(list(sub) if sub.tag == "scene" else [sub])
                self._expand(holder, inc, depth + 1)
                pos = list(parent).index(child)
                parent.remove(child)
                for j, el in enumerate(list(holder)):
                    parent.insert(pos + j, el)
                continue
            self._expand(child, where, depth)

    def referenced(self) -> list[Path]:
        """Files the scene's objects load (`filename` strings and spectrum files), resolved."""
        out = []
        for el in self.root.iter():
            if el.tag == "string" and el.get("name") == "filename" and el.get("value"):
                out.append(self.resolve(el.get("value")))
            elif el.tag == "spectrum" and el.get("filename"):
                out.append(self.resolve(el.get("filename")))
        return out


def _float_of(el, name: str):
    for f in el.findall("float"):
        if f.get("name") == name:
            try:
                v = float(f.get("value"))
            except (TypeError, ValueError):
                return None
            return v if math.isfinite(v) else None
    return None


def _xml_sensor(root, path: Path):
    """(fov, fov_axis, [origin, target, up] or None, (near, far) or None) of the XML's first sensor."""
    s = root.find("sensor")
    if s is None:
        return None, None, None, None
    fov = _float_of(s, "fov")
    axis = None
    for st in s.findall("string"):
        if st.get("name") == "fov_axis":
            axis = st.get("value")
    look = None
    tw = s.find("transform")
    if tw is not None and tw.find("lookat") is not None:
        la = tw.find("lookat")
        try:
            look = [np.array([float(v) for v in la.get(k, d).replace(",", " ").split()])
                    for k, d in (("origin", "0 0 0"), ("target", "0 0 1"), ("up", "0 1 0"))]
        except ValueError:
            look = None
    near, far = _float_of(s, "near_clip"), _float_of(s, "far_clip")
    clip = None
    if near is not None or far is not None:
        # Mitsuba's perspective defaults for the one not given.
        clip = (near if near is not None else 1e-2, far if far is not None else 1e4)
        if not 0 < clip[0] < clip[1]:
            raise InputError(f"{path}: sensor clip planes must satisfy 0 < near_clip < far_clip, got {clip}")
    return fov, axis, look, clip


GLTF_SUFFIXES = (".gltf", ".glb")


def _gltf_spec(sf, cpath, name: str, source: str) -> SceneSpec:
    from . import gltf

    doc = gltf.Document(sf.gltf)
    camera = cpath or sf.camera or doc.camera_path(sf.options.camera)
    if camera is None:
        raise InputError(f"{sf.path or sf.gltf}: no camera: the glTF file has none; give --camera-path or a "
                         "[camera] in a scene spec")
    root = sf.gltf.parent
    ident = {"gltf": sf.gltf.name, "converter_sha256": _file_sha(Path(gltf.__file__)),
             "files": {str(f.relative_to(root)) if f.is_relative_to(root) else str(f): _file_sha(f) for f in doc.files}}
    if sf.path is not None:
        ident["spec_sha256"] = hashlib.sha256(sf.text.encode()).hexdigest()
    attribution = {**doc.attribution(), **sf.attribution}
    if doc.ignored:
        attribution["ignored_extensions"] = ", ".join(doc.ignored)
    # Mitsuba's path integrator treats cut-outs as opaque on shadow rays; volpath (the same estimator
    # without media) lets them through, so foliage casts leaf-shaped shadows.
    cutouts = doc.has_cutouts(sf.options)
    return SceneSpec(name, "gltf", camera, source, ident, gltf=(doc, sf), attribution=attribution,
                     integrator="volpath" if cutouts else None)


def resolve_scene(scene: str, camera_path: str | os.PathLike | None = None,
                  scene_dir: str | os.PathLike | None = None) -> SceneSpec:
    from denoisebench.scenes.builtin import SCENES
    from denoisebench.scenes.classic import CLASSIC
    from denoisebench.scenes.classic import scene_dir as find_dir

    from . import scenefile

    cpath = cam.load_camera_path(Path(camera_path)) if camera_path is not None else None
    if scene_dir is not None and not Path(scene_dir).is_dir():
        raise InputError(f"--scene-dir {scene_dir}: not a directory")
    if scene in CLASSIC:
        from denoisebench.scenes.classic import missing_assets

        missing = missing_assets(scene, scene_dir)
        if missing:
            raise InputError(missing)
        root = find_dir(scene_dir)
        folder = root / CLASSIC[scene].folder
        sf = scenefile.load_spec(CLASSIC[scene].spec, base=root)
        if sf.camera is not None and len(sf.camera.keyframes) > 1:
            from denoisebench.scenes.builtin import HOLD_FRAMES, HOLD_START

            sf.camera = sf.camera.with_hold(HOLD_START, HOLD_FRAMES)  # the built-in paths' static hold
        spec = _gltf_spec(sf, cpath, scene, f"classic:{scene} ({folder})")
        spec.resolve_as = (scene, str(root))
        return spec
    p = Path(scene)
    if p.suffix.lower() in GLTF_SUFFIXES + (".toml",):
        if not p.is_file():
            raise InputError(f"{p}: scene file not found")
        p = p.resolve()
        sf = scenefile.load_spec(p) if p.suffix.lower() == ".toml" else scenefile.bare(p)
        spec = _gltf_spec(sf, cpath, p.stem, str(p))
        spec.resolve_as = (str(p), None)
        return spec
    if scene in SCENES:
        b = SCENES[scene]
        src = Path(sys.modules[type(b).__module__].__file__)
        ident = {"builtin": scene, "definition_sha256": _file_sha(src)}
        # A user path without a fov keeps the scene's own.
        return SceneSpec(scene, "builtin", cpath or b.camera, f"builtin:{scene}", ident, builtin=b,
                         xml_fov=(b.camera.fov, b.camera.fov_axis))
    p = Path(scene)
    if p.suffix.lower() != ".xml" and not p.exists():
        from denoisebench.scenes.builtin import SCENES as S

        raise InputError(f"unknown scene {scene!r} (built-in: {', '.join(list(S) + list(CLASSIC))}; or a path to a "
                         "Mitsuba .xml, glTF .gltf/.glb or scene spec .toml file)")
    if not p.is_file():
        raise InputError(f"{p}: scene file not found")
    p = p.resolve()
    xml = _XmlScene(p)
    files = xml.referenced()
    for f in files:
        if not f.is_file():
            raise InputError(f"{p}: referenced file not found: {f}")
    fov, axis, look, clip = _xml_sensor(xml.root, p)
    if cpath is None:
        for suffix in (".camera.toml", ".camera.json"):
            c = p.with_name(p.stem + suffix)
            if c.is_file():
                cpath = cam.load_camera_path(c)
                break
    if cpath is None:
        if look is None:
            raise InputError(f"{p}: no camera path given (--camera-path) and the XML has no <lookat> sensor")
        cpath = cam.camera_path_from_dict(
            {"keyframes": [{"time": 0.0, "position": look[0].tolist(), "target": look[1].tolist(),
                            "up": look[2].tolist()}]}, f"{p} (sensor)")
    def rel(f: Path) -> str:
        return str(f.relative_to(p.parent)) if f.is_relative_to(p.parent) else str(f)

    # Every file the scene opens: editing an included BSDF or a mesh is a new sequence.
    ident = {"xml": p.name, "xml_sha256": _file_sha(p), "xml_fov": [fov, axis], "xml_clip": clip,
             "includes": {rel(f): _file_sha(f) for f in xml.files[1:]},
             "files": {rel(f): _file_sha(f) for f in files}}
    spec = SceneSpec(p.stem, "xml", cpath, str(p), ident, xml_path=p, clip=clip)
    spec.xml_fov = (fov, axis)
    return spec


def _scene_fov_x(spec: SceneSpec, width: int, height: int) -> float | None:
    fov, axis = spec.xml_fov
    if fov is None:
        return None
    axis = axis or "x"
    if axis == "smaller":
        axis = "x" if width <= height else "y"
    elif axis == "larger":
        axis = "y" if width <= height else "x"
    scale = {"x": 1.0, "y": width / height, "diagonal": width / math.hypot(width, height)}.get(axis, 1.0)
    return math.degrees(2 * math.atan(math.tan(math.radians(fov) / 2) * scale))


def poses(spec: SceneSpec, s: Settings) -> list[cam.Pose]:
    fx = _scene_fov_x(spec, s.width, s.height)
    return [spec.camera.pose(i, s.width, s.height, fx) for i in range(s.frames)]


def cache_key(spec: SceneSpec, s: Settings, mitsuba_version: str, variant: str,
              format_version: int = FORMAT_VERSION) -> str:
    ident = {
        "format": format_version, "render": RENDER_VERSION, "scene": spec.identity,
        "camera": spec.camera.to_dict(), "size": [s.width, s.height], "frames": s.frames,
        "spp_ref": s.spp_ref, "chunk": s.chunk_spp(), "seed": s.seed, "integrator": s.integrator_dict(),
        "mitsuba": mitsuba_version, "variant": variant,
    }
    if s.ref_ceiling is not None:  # absent otherwise, so earlier keys stay valid
        ident["ref_ceiling"] = s.ref_ceiling
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


# ------------------------------------------------------------------ Mitsuba
class Renderer:
    """A loaded scene and integrator; renders frames and references of one sequence."""

    def __init__(self, spec: SceneSpec, s: Settings):
        from .variant import is_vectorized, mitsuba

        self.mi = mi = mitsuba()
        import drjit as dr

        self.dr = dr
        self.vectorized = is_vectorized()
        self.spec, self.s = spec, s
        try:
            t0 = time.perf_counter()
            if spec.kind == "builtin":
                self.scene = mi.load_dict(spec.builtin.build(mi))
            elif spec.kind == "gltf":
                from . import gltf

                doc, sf = spec.gltf
                self.scene = mi.load_dict(gltf.build(doc, sf.options, mi))
            else:
                self.scene = mi.load_file(str(spec.xml_path))
        except RuntimeError as e:
            lines = [ln for ln in str(e).splitlines() if ln.strip()]
            raise InputError(f"{spec.source}: Mitsuba cannot load the scene: {lines[-1] if lines else e}") from None
        self.load_s = time.perf_counter() - t0
        self.integrator = mi.load_dict(s.integrator_dict())
        self.sampler = mi.load_dict({"type": "independent", "sample_count": 1})
        depths = s.split_depths()
        self.split = depths is not None
        self.split_integrators = [mi.load_dict({"type": "path", "max_depth": d}) for d in depths or ()]
        self.split_samplers = [mi.load_dict({"type": "independent", "sample_count": 1}) for _ in depths or ()]
        self.params = mi.traverse(self.scene) if spec.kind == "builtin" and spec.builtin.animate else None
        # Mask (alpha-cut) materials: features skip their cut-out parts, as a rasteriser's alpha test does.
        self.has_null = any(s.bsdf() is not None and mi.has_flag(s.bsdf().flags(), mi.BSDFFlags.Null)
                            for s in self.scene.shapes())
        # Derived from the scene and the poses alone, so every process rendering this sequence agrees.
        self.near, self.far = self.clip_planes(poses(spec, s))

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


# Full-reference noise is a quarter of the halves' difference: its PSNR is theirs + 10 log10(4).
CEILING_OFFSET_DB = 10 * math.log10(4.0)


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


def half_psnr(a: np.ndarray, b: np.ndarray) -> float | None:
    """PSNR (dB, peak 1) between two half-references, each clamped to [0, 1]."""
    mse = float(np.mean((np.clip(a, 0, 1).astype(np.float64) - np.clip(b, 0, 1)) ** 2))
    return None if mse == 0 else 10 * math.log10(1.0 / mse)


# ------------------------------------------------------------------ sequence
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
    from tqdm import tqdm

    return tqdm(disable=not progress, dynamic_ncols=True, file=sys.stderr, **kw)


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


def manifest_for(spec: SceneSpec, s: Settings, key: str, mitsuba_version: str, variant: str,
                 clip: tuple[float, float] = (cam.NEAR, cam.FAR)) -> dict:
    near, far = clip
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
        "channels": ["emission", "direct", "indirect"] if s.split_depths() is not None else [],
        "light_split": ("emission = path max_depth 1, direct = max_depth 2 minus 1, indirect = the colour minus "
                        "max_depth 2, same seed and samples as the colour" if s.split_depths() is not None else None),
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
    from .variant import mitsuba, variant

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
    root.mkdir(parents=True, exist_ok=True)
    with _Lock(root, lock_timeout):
        if _is_complete(root, s.frames):
            return root  # another process finished it while we waited
        for d in (root, root / "frames", root / "reference", root / "reference" / ".partial"):
            for tmp in d.glob(".*.tmp") if d.is_dir() else ():
                tmp.unlink(missing_ok=True)  # left by a killed writer; we hold the lock
        manifest = manifest_for(spec, s, key, mi.__version__, var, (r.near, r.far))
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

        need_ref = [i for i in range(s.frames)
                    if not reference_path(root, i).is_file() or "reference_half_psnr" not in manifest["frames"][i]]
        if executor is None:
            _render_here(r, root, ps, s, manifest, timings, need_ref, write_timings, progress)
        else:
            _render_frames(r, root, ps, manifest, timings, write_timings, progress, spec.name)
            executor.references(spec, s, key, root, manifest, need_ref, progress)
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


def _adopt_references(old_root: Path, root: Path, manifest: dict) -> None:
    """Hard-link (or copy) the complete references of `old_root` that `root` lacks."""
    import shutil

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
        if _after_chunk is not None:
            _after_chunk(self.i, h, c)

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
