"""glTF 2.0 scenes: parsed with pygltflib, built with `mi.load_dict` and meshes from arrays.

pygltflib gives the document as the specification writes it (materials with their
extensions, KHR_lights_punctual, every camera); it does not decode accessors, which
`Document.accessor` does with one strided NumPy view per accessor. What is converted and how:
docs/SCENES.md.
"""
from __future__ import annotations

import base64
import math
import os
import sys
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib

from . import camera as cam
from denoisebench.core.errors import InputError
from .messages import reason

# Extensions whose meaning the conversion honours (a file may require these).
SUPPORTED = {
    "KHR_lights_punctual", "KHR_materials_emissive_strength", "KHR_materials_transmission",
    "KHR_materials_ior", "KHR_materials_volume", "KHR_texture_transform",
}
_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_WRAP = {10497: "repeat", 33071: "clamp", 33648: "mirror"}
_NEAREST = {9728, 9984, 9986}
_MODES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES", 5: "TRIANGLE_STRIP",
          6: "TRIANGLE_FAN"}
# Sun and sky used when neither the file nor the scene spec has a light (docs/SCENES.md).
DEFAULT_LIGHTS = [{"type": "sunsky", "sun_direction": [0.38, 0.8, 0.46], "turbidity": 3.0}]
MATERIAL_KEYS = {"base_color", "alpha", "metallic", "roughness", "transmission", "ior", "thin", "emissive",
                 "emissive_strength", "alpha_mode", "alpha_cutoff", "double_sided"}


@dataclass
class Options:
    """What a scene spec adds to a glTF file (renderer/scenefile.py)."""

    lights: list[dict] | None = None  # Mitsuba emitter dicts; None: the file's, else the default
    file_lights: bool = True  # keep the file's KHR_lights_punctual lights
    materials: dict[str, dict] = field(default_factory=dict)  # overrides by material name
    normals: str = "flat"  # for primitives without NORMAL: "flat" (the glTF rule) or "smooth"
    camera: int = 0  # which of the file's cameras is the default pose
    source: str = ""  # the spec file, for messages


def _local_file(doc_path: Path, uri: str, what: str) -> Path:
    """The file a glTF URI names, which must lie inside the glTF file's folder (or be a data: URI,
    handled by the caller): no absolute path, no `..` out of it, percent-encoded or not, no scheme."""
    name = urllib.parse.unquote(uri)
    scheme = urllib.parse.urlsplit(uri).scheme
    rel = Path(os.path.normpath(name))
    if (scheme and len(scheme) > 1) or rel.is_absolute() or os.path.isabs(name) or rel.parts[:1] == ("..",) \
            or "\x00" in name:
        raise InputError(f"{doc_path}: {what} URI {uri!r} is outside the glTF file's folder (only relative "
                         "paths inside it and data: URIs are read)")
    return doc_path.parent / rel


def _data_uri(uri: str) -> bytes:
    try:
        return base64.b64decode(uri.split(",", 1)[1])
    except (IndexError, ValueError):
        raise InputError(f"malformed data URI {uri[:40]}...") from None


class Document:
    """A glTF file with its buffers read and every external file checked (no Mitsuba yet)."""

    def __init__(self, path: Path):
        self.path = path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: glTF file not found")
        try:
            head = path.open("rb").read(4)
        except OSError as e:
            raise InputError(f"{path}: cannot read ({e.strerror})") from None
        is_glb = head == b"glTF"
        if not is_glb and head.lstrip()[:1] != b"{":
            raise InputError(f"{path}: not a glTF 2.0 file (neither JSON nor GLB)")
        try:
            gl = pygltflib.GLTF2().load_binary(str(path)) if is_glb else pygltflib.GLTF2().load_json(str(path))
        except Exception as e:  # pygltflib raises whatever its JSON/struct decoding raises
            raise InputError(f"{path}: not a glTF 2.0 file ({type(e).__name__}: {reason(e)[:200]})") from None
        if gl is None or gl.asset is None or not str(getattr(gl.asset, "version", "") or "").startswith("2."):
            raise InputError(f"{path}: not a glTF 2.0 file (asset.version must be 2.x)")
        self.gl = gl
        for ext in gl.extensionsRequired or []:
            if ext not in SUPPORTED:
                raise InputError(f"{path}: requires the unsupported glTF extension {ext} "
                                 f"(supported: {', '.join(sorted(SUPPORTED))})")
        self.ignored = sorted(set(gl.extensionsUsed or []) - SUPPORTED)
        self.files: list[Path] = [path]
        self.buffers = [self._buffer(i, b) for i, b in enumerate(gl.buffers or [])]
        self.image_bytes: dict[int, bytes] = {}
        self.image_files: dict[int, Path] = {}
        for i, img in enumerate(gl.images or []):
            if img.uri and not img.uri.startswith("data:"):
                f = _local_file(path, img.uri, f"image {i}")
                if not f.is_file():
                    raise InputError(f"{f}: texture file not found (image {i} of {path})")
                self.image_files[i] = f
                self.files.append(f)
        self._check_primitives()

    def _buffer(self, i: int, b) -> bytes:
        if b.uri is None:
            blob = self.gl.binary_blob()
            if blob is None:
                raise InputError(f"{self.path}: buffer {i} has no uri and the file has no binary chunk")
            data = blob
        elif b.uri.startswith("data:"):
            data = _data_uri(b.uri)
        else:
            f = _local_file(self.path, b.uri, f"buffer {i}")
            if not f.is_file():
                raise InputError(f"{f}: buffer file not found (buffer {i} of {self.path})")
            data = f.read_bytes()
            self.files.append(f)
        if len(data) < (b.byteLength or 0):
            raise InputError(f"{self.path}: buffer {i} holds {len(data)} bytes, byteLength says {b.byteLength}")
        return data

    def _check_primitives(self) -> None:
        for mi_, mesh in enumerate(self.gl.meshes or []):
            for pi, prim in enumerate(mesh.primitives):
                mode = 4 if prim.mode is None else prim.mode
                if mode not in (4, 5, 6):
                    raise InputError(f"{self.path}: mesh {mi_} ({mesh.name}) primitive {pi} is "
                                     f"{_MODES.get(mode, mode)}, not triangles")
                if prim.attributes.POSITION is None:
                    raise InputError(f"{self.path}: mesh {mi_} primitive {pi} has no POSITION")

    # ------------------------------------------------------------------ data
    def accessor(self, index: int) -> np.ndarray:
        """Accessor `index` as a (count, width) array (a strided view; float32 for normalised ints)."""
        gl = self.gl
        try:
            a = gl.accessors[index]
        except (IndexError, TypeError):
            raise InputError(f"{self.path}: accessor {index} does not exist") from None
        if a.sparse is not None:
            raise InputError(f"{self.path}: accessor {index} is sparse, which is not supported")
        if a.componentType not in _COMPONENTS or a.type not in _WIDTH:
            raise InputError(f"{self.path}: accessor {index} has an invalid type {a.componentType}/{a.type}")
        dt = np.dtype(_COMPONENTS[a.componentType])
        width = _WIDTH[a.type]
        if a.bufferView is None:
            return np.zeros((a.count, width), dt)
        bv = gl.bufferViews[a.bufferView]
        buf = self.buffers[bv.buffer]
        item = dt.itemsize * width
        stride = bv.byteStride or item
        start = (bv.byteOffset or 0) + (a.byteOffset or 0)
        end = start + stride * (a.count - 1) + item if a.count else start
        if end > (bv.byteOffset or 0) + bv.byteLength or end > len(buf):
            raise InputError(f"{self.path}: accessor {index} runs past the end of its buffer view")
        arr = np.ndarray((a.count, width), dtype=dt, buffer=buf, offset=start, strides=(stride, dt.itemsize))
        if a.normalized and dt.kind in "iu":
            arr = np.maximum(arr / float(np.iinfo(dt).max), -1.0).astype(np.float32)
        return arr

    def image(self, index: int, mi, srgb: bool, rgba: bool = True):
        """Image `index` as a float32 RGBA (or RGB) mi.Bitmap: linearised from sRGB when `srgb`, else as stored."""
        img = self.gl.images[index]
        if index in self.image_files:
            data = self.image_files[index].read_bytes()
        elif img.uri:
            data = _data_uri(img.uri)
        elif img.bufferView is not None:
            bv = self.gl.bufferViews[img.bufferView]
            data = self.buffers[bv.buffer][(bv.byteOffset or 0):(bv.byteOffset or 0) + bv.byteLength]
        else:
            raise InputError(f"{self.path}: image {index} has neither uri nor bufferView")
        stream = mi.MemoryStream()
        stream.write(data)
        stream.seek(0)
        try:
            bmp = mi.Bitmap(stream)
        except RuntimeError as e:
            raise InputError(f"{self.image_files.get(index, self.path)}: cannot decode image {index} "
                             f"({reason(e)})") from None
        bmp.set_srgb_gamma(bool(srgb) and bmp.srgb_gamma())
        fmt = mi.Bitmap.PixelFormat.RGBA if rgba else mi.Bitmap.PixelFormat.RGB
        return bmp.convert(fmt, mi.Struct.Type.Float32, srgb_gamma=False)

    # ------------------------------------------------------------------ structure
    def nodes(self):
        """(node index, world matrix) for every node of the default scene, parents first."""
        gl = self.gl
        roots = (gl.scenes[gl.scene or 0].nodes if gl.scenes else
                 [i for i in range(len(gl.nodes or [])) if not any(i in (n.children or []) for n in gl.nodes)])
        stack = [(i, np.eye(4)) for i in reversed(roots or [])]
        seen = set()
        while stack:
            i, parent = stack.pop()
            if i in seen:
                raise InputError(f"{self.path}: node {i} appears twice in the node hierarchy")
            seen.add(i)
            m = parent @ _local_matrix(gl.nodes[i])
            yield i, m
            stack.extend((c, m) for c in reversed(gl.nodes[i].children or []))

    def camera_path(self, index: int = 0) -> cam.CameraPath | None:
        """The pose of the node carrying camera `index` (a one-keyframe path), or None without cameras."""
        gl = self.gl
        if not gl.cameras:
            return None
        if not 0 <= index < len(gl.cameras):
            raise InputError(f"{self.path}: camera {index} does not exist (the file has {len(gl.cameras)})")
        c = gl.cameras[index]
        if c.type != "perspective" or c.perspective is None:
            raise InputError(f"{self.path}: camera {index} is {c.type}; only perspective cameras are supported")
        for i, m in self.nodes():
            if gl.nodes[i].camera == index:
                r = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
                pos, fwd, up = m[:3, 3], -r[:, 2], r[:, 1]
                data = {"fov": math.degrees(c.perspective.yfov), "fov_axis": "y",
                        "keyframes": [{"time": 0.0, "position": pos.tolist(), "target": (pos + fwd).tolist(),
                                       "up": up.tolist()}]}
                return cam.camera_path_from_dict(data, f"{self.path} (camera {index}: {c.name or 'unnamed'})")
        raise InputError(f"{self.path}: camera {index} is not attached to any node of the scene")

    def has_lights(self) -> bool:
        ext = (self.gl.extensions or {}).get("KHR_lights_punctual") or {}
        return bool(ext.get("lights")) or any(_emission(m)[0].any() for m in self.gl.materials or [])

    def alpha_modes(self, opts: Options) -> set[str]:
        """The alpha modes of the materials (after the spec's overrides)."""
        return {opts.materials.get(m.name, {}).get("alpha_mode", m.alphaMode or "OPAQUE") for m in self.gl.materials or []}

    def has_cutouts(self, opts: Options) -> bool:
        """Whether any material is MASK or BLEND."""
        return bool(self.alpha_modes(opts) - {"OPAQUE"})

    def attribution(self) -> dict:
        a = self.gl.asset
        extras = a.extras if isinstance(a.extras, dict) else {}
        out = {k: v for k, v in (("copyright", a.copyright), ("title", extras.get("scene")),
                                 ("author", extras.get("author")), ("licence", extras.get("licence"))) if v}
        lic = self.path.parent / "LICENSE.txt"
        if lic.is_file():
            out["licence_file"] = str(lic)
        return out


def _local_matrix(node) -> np.ndarray:
    if node.matrix is not None:
        return np.asarray(node.matrix, float).reshape(4, 4).T  # glTF stores column-major
    t = np.asarray(node.translation if node.translation is not None else [0, 0, 0], float)
    x, y, z, w = node.rotation if node.rotation is not None else [0, 0, 0, 1]
    s = np.asarray(node.scale if node.scale is not None else [1, 1, 1], float)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = r * s
    m[:3, 3] = t
    return m


def _emission(mat) -> tuple[np.ndarray, object]:
    ext = mat.extensions or {}
    strength = float((ext.get("KHR_materials_emissive_strength") or {}).get("emissiveStrength", 1.0))
    return np.asarray(mat.emissiveFactor or [0, 0, 0], float) * strength, mat.emissiveTexture


def _triangles(idx: np.ndarray, mode: int) -> np.ndarray:
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    k = np.arange(max(len(idx) - 2, 0))
    if mode == 5:  # strip: every other triangle swaps two vertices to keep the winding
        odd = k % 2
        return np.stack([idx[k], idx[k + 1 + odd], idx[k + 2 - odd]], axis=1)
    return np.stack([np.full_like(k, idx[0]) if len(idx) else k, idx[k + 1], idx[k + 2]], axis=1)


# ---------------------------------------------------------------------- Mitsuba
class _Builder:
    def __init__(self, doc: Document, opts: Options, mi):
        self.doc, self.opts, self.mi = doc, opts, mi
        self.images: dict[tuple, np.ndarray] = {}
        self.textures: dict[tuple, object] = {}
        self.bsdfs: dict[int, tuple] = {}
        names = {m.name for m in doc.gl.materials or []}
        for name in opts.materials:
            if name not in names:
                raise InputError(f"{opts.source or doc.path}: material override for {name!r}, "
                                 f"which {doc.path.name} does not have")

    def _image(self, index: int, srgb: bool, rgba: bool = True):
        key = (index, srgb, rgba)
        if key not in self.images:
            self.images[key] = self.doc.image(index, self.mi, srgb, rgba)
        return self.images[key]

    def _texture(self, info, srgb: bool, channels, scale, kind: str):
        """A Mitsuba bitmap texture: image channels times `scale` (cached by everything that shapes it)."""
        gl = self.doc.gl
        t = gl.textures[info.index]
        if t.source is None:
            return None
        if (getattr(info, "texCoord", 0) or 0) != 0:
            raise InputError(f"{self.doc.path}: texture {info.index} uses TEXCOORD_{info.texCoord}; only TEXCOORD_0 is supported")
        tt = (info.extensions or {}).get("KHR_texture_transform") or {}
        sampler = gl.samplers[t.sampler] if t.sampler is not None and gl.samplers else None
        key = (t.source, srgb, tuple(channels), tuple(np.ravel(scale)), kind,
               sampler and (sampler.wrapS, sampler.magFilter), str(sorted(tt.items())))
        if key in self.textures:
            return self.textures[key]
        mi = self.mi
        if tuple(channels) == (0, 1, 2) and kind == "color" and np.all(np.asarray(scale) == 1.0):
            px = None
            bmp = self._image(t.source, srgb, rgba=False)  # no copy: the common case of an unscaled colour
        else:
            px = np.array(self._image(t.source, srgb), copy=False)[..., list(channels)] * np.asarray(scale, np.float32)
        if kind == "normal":
            n = px * 2 - 1
            n[..., :2] *= float(getattr(info, "scale", 1.0) or 1.0)
            n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-8)
            px = n * 0.5 + 0.5
        if px is not None:
            bmp = mi.Bitmap(np.ascontiguousarray(px, np.float32))
        d = {"type": "bitmap", "bitmap": bmp, "raw": True,
             "filter_type": "nearest" if sampler and sampler.magFilter in _NEAREST else "bilinear",
             "wrap_mode": _WRAP.get(sampler.wrapS if sampler and sampler.wrapS else 10497, "repeat")}
        if tt:
            d["to_uv"] = _uv_transform(mi, tt)
        self.textures[key] = mi.load_dict(d)
        return self.textures[key]

    def bsdf(self, index: int | None):
        """(BSDF object, emitted radiance dict or None) for material `index`."""
        if index in self.bsdfs:
            return self.bsdfs[index]
        mi = self.mi
        mat = self.doc.gl.materials[index] if index is not None else None
        ov = self.opts.materials.get(mat.name, {}) if mat is not None and mat.name else {}
        pbr = mat.pbrMetallicRoughness if mat is not None else None
        ext = (mat.extensions or {}) if mat is not None else {}
        factor = np.asarray(pbr.baseColorFactor if pbr and pbr.baseColorFactor else [1, 1, 1, 1], float)
        rgb = np.asarray(ov.get("base_color", factor[:3]), float)
        alpha = float(ov.get("alpha", factor[3]))
        metallic = float(ov.get("metallic", pbr.metallicFactor if pbr and pbr.metallicFactor is not None else 1.0))
        rough = float(ov.get("roughness", pbr.roughnessFactor if pbr and pbr.roughnessFactor is not None else 1.0))
        trans = float(ov.get("transmission", (ext.get("KHR_materials_transmission") or {}).get("transmissionFactor", 0.0)))
        ior = float(ov.get("ior", (ext.get("KHR_materials_ior") or {}).get("ior", 1.5)))
        vol = ext.get("KHR_materials_volume")
        # The glTF rule: transmission without KHR_materials_volume (or with zero thickness) is thin-walled.
        thin = bool(ov.get("thin", vol is None or float(vol.get("thicknessFactor", 0.0)) <= 0.0))
        mode = ov.get("alpha_mode", (mat.alphaMode if mat is not None else None) or "OPAQUE")
        cutoff = float(ov.get("alpha_cutoff", mat.alphaCutoff if mat is not None and mat.alphaCutoff is not None else 0.5))
        two = bool(ov.get("double_sided", bool(mat.doubleSided) if mat is not None else False))

        bct = pbr.baseColorTexture if pbr else None
        base = self._texture(bct, True, (0, 1, 2), rgb, "color") if bct else None
        if base is None:
            base = {"type": "rgb", "value": rgb.tolist()}
        mrt = pbr.metallicRoughnessTexture if pbr else None
        m_tex = self._texture(mrt, False, (2,), metallic, "data") if mrt else None
        r_tex = self._texture(mrt, False, (1,), rough, "data") if mrt else None
        if trans >= 1.0 and metallic == 0.0 and m_tex is None:
            kind = "thindielectric" if thin else ("roughdielectric" if rough > 0 or r_tex is not None else "dielectric")
            d = {"type": kind, "int_ior": ior, "ext_ior": 1.0}
            if kind == "roughdielectric":
                d.update(distribution="ggx", alpha=max(rough, 1e-3) ** 2)
            if bct or np.any(rgb != 1.0):
                d["specular_transmittance"] = base
            two = False  # dielectrics are two-sided by construction
        else:
            d = {"type": "principled", "base_color": base, "metallic": metallic if m_tex is None else m_tex,
                 "roughness": rough if r_tex is None else r_tex, "eta": max(ior, 1.0 + 1e-4)}
            if trans > 0:
                d["spec_trans"] = trans
        nt = mat.normalTexture if mat is not None else None
        if nt is not None:
            ntex = self._texture(nt, False, (0, 1, 2), 1.0, "normal")
            if ntex is not None:
                d = {"type": "normalmap", "normalmap": ntex, "bsdf": d}
        if two:
            d = {"type": "twosided", "bsdf": d}
        if mode == "MASK" or mode == "BLEND":
            if bct:
                a_tex = np.array(self._image(self.doc.gl.textures[bct.index].source, True), copy=False)[..., 3] * alpha
                op = (a_tex >= cutoff).astype(np.float32) if mode == "MASK" else a_tex.astype(np.float32)
                t = self.doc.gl.textures[bct.index]
                sampler = self.doc.gl.samplers[t.sampler] if t.sampler is not None and self.doc.gl.samplers else None
                # MASK is binary: nearest, so no texel edge becomes a semi-transparent band (which would also
                # break the depth-limited volpath runs' alignment: docs/RENDERER.md, "Light paths").
                opacity = mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(op[..., None]), "raw": True,
                                        "filter_type": "nearest" if mode == "MASK" else "bilinear",
                                        "wrap_mode": _WRAP.get(sampler.wrapS if sampler and sampler.wrapS else 10497, "repeat")})
            else:
                opacity = float(alpha >= cutoff) if mode == "MASK" else alpha
            if not (isinstance(opacity, float) and opacity >= 1.0):
                d = {"type": "mask", "opacity": opacity, "bsdf": d}
        try:
            obj = mi.load_dict(d)
        except RuntimeError as e:
            raise InputError(f"{self.doc.path}: material {index} ({mat.name if mat else ''}): {reason(e)}") from None
        emit = None
        if mat is not None:
            e_rgb, e_tex = _emission(mat)
            if "emissive" in ov or "emissive_strength" in ov:
                e_rgb = np.asarray(ov.get("emissive", mat.emissiveFactor or [0, 0, 0]), float) * float(
                    ov.get("emissive_strength", (ext.get("KHR_materials_emissive_strength") or {}).get("emissiveStrength", 1.0)))
            if e_rgb.any():
                rad = self._texture(e_tex, True, (0, 1, 2), e_rgb, "color") if e_tex is not None else None
                emit = {"type": "area", "radiance": rad if rad is not None else {"type": "rgb", "value": e_rgb.tolist()}}
        self.bsdfs[index] = (obj, emit)
        return self.bsdfs[index]

    def mesh(self, name: str, prim, m: np.ndarray):
        mi, doc = self.mi, self.doc
        a = prim.attributes
        pos = doc.accessor(a.POSITION).astype(np.float32)[:, :3]
        nrm = doc.accessor(a.NORMAL).astype(np.float32)[:, :3] if a.NORMAL is not None else None
        uv = doc.accessor(a.TEXCOORD_0).astype(np.float32)[:, :2] if a.TEXCOORD_0 is not None else None
        idx = (doc.accessor(prim.indices).reshape(-1).astype(np.uint32) if prim.indices is not None
               else np.arange(len(pos), dtype=np.uint32))
        faces = _triangles(idx, 4 if prim.mode is None else prim.mode)
        if len(faces) == 0:
            return None
        if faces.max() >= len(pos):
            raise InputError(f"{doc.path}: {name}: an index points past the {len(pos)} vertices")
        lin = m[:3, :3]
        pos = (pos @ lin.T.astype(np.float32) + m[:3, 3].astype(np.float32)).astype(np.float32)
        bad = int((~np.isfinite(pos).all(axis=1)).sum())
        if bad:  # corrupt data or a degenerate node transform; Mitsuba would drop them silently
            raise InputError(f"{doc.path}: {name}: {bad} of {len(pos)} vertex positions are not finite "
                             "(NaN or infinite, after the node transforms)")
        if nrm is not None:
            nrm = nrm @ np.linalg.inv(lin).astype(np.float32)
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        if np.linalg.det(lin) < 0:
            faces = faces[:, [0, 2, 1]]  # a mirroring transform flips the winding
        bsdf, emit = self.bsdf(prim.material)
        props = mi.Properties()
        props["bsdf"] = bsdf
        if emit is not None:
            props["emitter"] = mi.load_dict(emit)
        smooth = nrm is None and self.opts.normals == "smooth"
        mesh = mi.Mesh(name, len(pos), len(faces), props=props, has_vertex_normals=nrm is not None or smooth,
                       has_vertex_texcoords=uv is not None)
        p = mi.traverse(mesh)
        p["vertex_positions"] = mi.Float(pos.ravel())
        p["faces"] = mi.UInt32(np.ascontiguousarray(faces, np.uint32).ravel())
        if nrm is not None:
            p["vertex_normals"] = mi.Float(nrm.ravel())
        if uv is not None:
            p["vertex_texcoords"] = mi.Float(np.ascontiguousarray(uv).ravel())
        p.update()
        if smooth:
            mesh.recompute_vertex_normals()
        return mesh

    def lights(self) -> dict:
        doc, mi = self.doc, self.mi
        out = {}
        if self.opts.file_lights:
            lights = ((doc.gl.extensions or {}).get("KHR_lights_punctual") or {}).get("lights") or []
            for i, m in doc.nodes():
                ref = ((doc.gl.nodes[i].extensions or {}).get("KHR_lights_punctual") or {}).get("light")
                if ref is None:
                    continue
                if not 0 <= ref < len(lights):
                    raise InputError(f"{doc.path}: node {i} refers to light {ref}, which does not exist")
                out[f"light_{i:04d}"] = _punctual(mi, lights[ref], m, f"{doc.path}: light {ref}")
        extra = self.opts.lights
        if extra is None and not out and not doc.has_lights():
            extra = DEFAULT_LIGHTS
        for j, d in enumerate(extra or []):
            out[f"spec_light_{j:02d}"] = emitter_dict(mi, d)
        return out


def _uv_transform(mi, tt: dict):
    ox, oy = tt.get("offset", [0.0, 0.0])
    r = float(tt.get("rotation", 0.0))
    sx, sy = tt.get("scale", [1.0, 1.0])
    c, s = math.cos(r), math.sin(r)
    m = np.array([[c * sx, s * sy, 0, ox], [-s * sx, c * sy, 0, oy], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    return mi.ScalarTransform4f(m)


def _punctual(mi, light: dict, m: np.ndarray, where: str) -> dict:
    """KHR_lights_punctual -> Mitsuba: candela -> W/sr and lux -> W/m^2 one to one (docs/SCENES.md)."""
    rgb = (np.asarray(light.get("color", [1, 1, 1]), float) * float(light.get("intensity", 1.0))).tolist()
    pos = m[:3, 3]
    fwd = -m[:3, 2] / np.linalg.norm(m[:3, 2])
    kind = light.get("type")
    if kind == "directional":
        return {"type": "directional", "direction": fwd.tolist(), "irradiance": {"type": "rgb", "value": rgb}}
    if kind == "point":
        return {"type": "point", "position": pos.tolist(), "intensity": {"type": "rgb", "value": rgb}}
    if kind == "spot":
        spot = light.get("spot") or {}
        outer = math.degrees(float(spot.get("outerConeAngle", math.pi / 4)))
        inner = math.degrees(float(spot.get("innerConeAngle", 0.0)))
        up = m[:3, 1] / np.linalg.norm(m[:3, 1])
        return {"type": "spot", "intensity": {"type": "rgb", "value": rgb}, "cutoff_angle": outer,
                "beam_width": min(inner, outer * 0.999),
                "to_world": mi.ScalarTransform4f().look_at(origin=pos.tolist(), target=(pos + fwd).tolist(),
                                                           up=up.tolist())}
    raise InputError(f"{where}: unknown light type {kind!r}")


EMITTERS = {"sunsky", "directional", "constant", "point", "spot"}  # none reads a file the cache key would miss
_SPECTRA = {"irradiance", "radiance", "intensity"}


def emitter_dict(mi, d: dict) -> dict:
    """A scene-spec light (a Mitsuba emitter's parameters) as a load_dict entry; sunsky is turned Y-up."""
    out = {}
    for k, v in d.items():
        out[k] = {"type": "rgb", "value": list(v)} if k in _SPECTRA and isinstance(v, list) else v
    if out.get("type") == "sunsky":
        # Mitsuba's sky is Z-up in its local frame; sun_direction is given in world space.
        out["to_world"] = mi.ScalarTransform4f().rotate([1, 0, 0], -90)
    return out


def build(doc: Document, opts: Options, mi) -> dict:
    """The Mitsuba scene dictionary: one mesh per primitive instance, the lights, no sensor or integrator."""
    b = _Builder(doc, opts, mi)
    scene = {"type": "scene"}
    gl = doc.gl
    for i, m in doc.nodes():
        node = gl.nodes[i]
        if node.mesh is None:
            continue
        for j, prim in enumerate(gl.meshes[node.mesh].primitives):
            name = f"mesh_{i:05d}_{j:02d}"
            mesh = b.mesh(name, prim, m)
            if mesh is not None:
                scene[name] = mesh
    if len(scene) == 1:
        raise InputError(f"{doc.path}: the scene has no triangles")
    scene.update(b.lights())
    if doc.ignored:
        print(f"denoisebench: {doc.path.name}: ignoring unsupported optional glTF extensions "
              f"{', '.join(doc.ignored)}", file=sys.stderr)
    return scene
