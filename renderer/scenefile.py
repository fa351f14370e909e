"""Scene specs (TOML): a glTF file plus what glTF lacks; docs/SCENES.md has the format."""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import camera as cam
from denoisebench.core.errors import InputError
from .gltf import EMITTERS, MATERIAL_KEYS, Options

KEYS = {"gltf", "summary", "camera", "gltf_camera", "lights", "file_lights", "materials", "normals", "attribution"}
ATTRIBUTION_KEYS = {"title", "author", "licence", "licence_url", "source", "changes", "licence_file"}


@dataclass
class SceneFile:
    path: Path | None  # the spec, or None for a bare .gltf/.glb
    gltf: Path
    camera: cam.CameraPath | None
    options: Options
    summary: str = ""
    attribution: dict = field(default_factory=dict)
    text: str = ""  # the spec's own bytes, hashed into the cache key


def _check(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise InputError(f"{where}: {msg}")


def _number_list(v, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)


def _materials(data, where: str) -> dict:
    _check(isinstance(data, dict), where, "[materials] must be a table of tables, one per material name")
    out = {}
    for name, ov in data.items():
        w = f"{where}: materials.{name}"
        _check(isinstance(ov, dict), w, "expected a table")
        bad = sorted(set(ov) - MATERIAL_KEYS)
        _check(not bad, w, f"unknown key {bad[:1]} (valid: {', '.join(sorted(MATERIAL_KEYS))})")
        for k in ("base_color", "emissive"):
            _check(k not in ov or _number_list(ov[k], 3), w, f"{k} must be three numbers")
        for k in ("alpha", "metallic", "roughness", "transmission", "ior", "emissive_strength", "alpha_cutoff"):
            _check(k not in ov or (isinstance(ov[k], (int, float)) and not isinstance(ov[k], bool)), w,
                   f"{k} must be a number")
        for k in ("thin", "double_sided"):
            _check(k not in ov or isinstance(ov[k], bool), w, f"{k} must be true or false")
        _check(ov.get("alpha_mode", "OPAQUE") in ("OPAQUE", "MASK", "BLEND"), w, "alpha_mode must be OPAQUE, MASK or BLEND")
        out[name] = dict(ov)
    return out


def _lights(data, where: str) -> list[dict]:
    _check(isinstance(data, list), where, "lights must be an array of tables ([[lights]])")
    for i, d in enumerate(data):
        w = f"{where}: lights[{i}]"
        _check(isinstance(d, dict) and d.get("type") in EMITTERS, w,
               f"each light needs a type among {', '.join(sorted(EMITTERS))}")
    return [dict(d) for d in data]


def load_spec(path: Path, base: Path | None = None) -> SceneFile:
    """Read a scene spec; its `gltf` is relative to `base` (default: the spec's folder)."""
    path = Path(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise InputError(f"{path}: scene spec not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise InputError(f"{path}: malformed scene spec ({e})") from None
    where = str(path)
    bad = sorted(set(data) - KEYS)
    _check(not bad, where, f"unknown key {bad[:1]} (valid: {', '.join(sorted(KEYS))})")
    _check(isinstance(data.get("gltf"), str), where, "needs gltf = \"path/to/scene.gltf\"")
    gltf = (Path(base) if base is not None else path.parent) / data["gltf"]
    camera = cam.camera_path_from_dict(data["camera"], f"{where}: camera") if "camera" in data else None
    opts = Options(source=where)
    if "lights" in data:
        opts.lights = _lights(data["lights"], where)
    fl = data.get("file_lights", True)
    _check(isinstance(fl, bool), where, "file_lights must be true or false")
    opts.file_lights = fl
    opts.materials = _materials(data.get("materials", {}), where)
    opts.normals = data.get("normals", "flat")
    _check(opts.normals in ("flat", "smooth"), where, "normals must be \"flat\" or \"smooth\"")
    gc = data.get("gltf_camera", 0)
    _check(isinstance(gc, int) and not isinstance(gc, bool) and gc >= 0, where, "gltf_camera must be an index >= 0")
    opts.camera = gc
    attr = data.get("attribution", {})
    _check(isinstance(attr, dict) and set(attr) <= ATTRIBUTION_KEYS and all(isinstance(v, str) for v in attr.values()),
           where, f"[attribution] takes strings: {', '.join(sorted(ATTRIBUTION_KEYS))}")
    summary = data.get("summary", "")
    _check(isinstance(summary, str), where, "summary must be a string")
    return SceneFile(path, gltf, camera, opts, summary, dict(attr), text)


def bare(gltf: Path) -> SceneFile:
    """A .gltf/.glb named directly: the file's own camera and lights, defaults for the rest."""
    return SceneFile(None, Path(gltf), None, Options(source=str(gltf)))
