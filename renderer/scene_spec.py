"""What to render, before Mitsuba loads anything: the scene (a built-in name, a glTF file or scene spec,
or a Mitsuba XML) resolved to a SceneSpec, its camera poses, and the cache key naming the sequence."""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from denoisebench.scenes.builtin import HOLD_FRAMES, HOLD_START, SCENES
from denoisebench.scenes.classic import CLASSIC, missing_assets
from denoisebench.scenes.classic import scene_dir as find_dir

from . import camera as cam
from . import gltf, scenefile
from denoisebench.core.errors import InputError
from .scene_xml import _xml_sensor, _XmlScene
from denoisebench.core.sequence import FORMAT_VERSION
from .settings import Settings

# Bump when a change to how sequences are rendered changes pixels or the manifest (it is part of the cache key).
# 5: clip planes from the XML sensor or the scene's bounding box.
# 6: frames with the same camera and scene state share one reference (renderer/render.py, reference_sources).
RENDER_VERSION = 6


def _file_sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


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
    # Whether depth-limited volpath runs split its colour exactly: no fractional opacity (BLEND), no media.
    volpath_split: bool = False


GLTF_SUFFIXES = (".gltf", ".glb")


def _gltf_spec(sf, cpath, name: str, source: str) -> SceneSpec:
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
                     integrator="volpath" if cutouts else None, volpath_split="BLEND" not in doc.alpha_modes(sf.options))


def resolve_scene(scene: str, camera_path: str | os.PathLike | None = None,
                  scene_dir: str | os.PathLike | None = None) -> SceneSpec:
    cpath = cam.load_camera_path(Path(camera_path)) if camera_path is not None else None
    if scene_dir is not None and not Path(scene_dir).is_dir():
        raise InputError(f"--scene-dir {scene_dir}: not a directory")
    if scene in CLASSIC:
        missing = missing_assets(scene, scene_dir)
        if missing:
            raise InputError(missing)
        root = find_dir(scene_dir)
        folder = root / CLASSIC[scene].folder
        sf = scenefile.load_spec(CLASSIC[scene].spec, base=root)
        if sf.camera is not None and len(sf.camera.keyframes) > 1:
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
        raise InputError(f"unknown scene {scene!r} (built-in: {', '.join(list(SCENES) + list(CLASSIC))}; or a path to a "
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
    if s.integrator == "volpath":  # its frames gained the light-path channels; path's keys stay valid
        ident["light_split"] = 1
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]
