"""Built-in scenes: Mitsuba 3 scene dictionaries plus a camera path each.

World units are metres. `build(mi)` returns the scene's shapes, materials and
emitters only; the renderer adds its own sensor and integrator. `animate`
(optional) moves scene parameters per frame time in seconds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .camera_path import CameraPath, Keyframe


@dataclass
class BuiltinScene:
    name: str
    summary: str
    build: Callable
    camera: CameraPath
    animate: Callable | None = None
    state: Callable | None = None  # time -> what `animate` set, recorded per frame in the manifest
    # Presets whose default scene set (what `denoisebench run` renders unless scenes are named) has it.
    presets: tuple[str, ...] = ("smoke", "quick", "hd", "paper")


# Every moving path holds still for HOLD_FRAMES frames from HOLD_START on, so that every
# report has a static-camera stretch; at frame 4 it lies inside the smoke preset's 13 frames
# (frames 4-11 static) and the quick preset's 30 (frames 4-11), and motion precedes it.
HOLD_START = 4
HOLD_FRAMES = 8


def _path(keys, fov: float, hold: bool = True) -> CameraPath:
    frames = [Keyframe(float(t), np.asarray(p, float), np.asarray(q, float), np.array([0.0, 1.0, 0.0]), None)
              for t, p, q in keys]
    path = CameraPath(frames, fps=30.0, fov=fov, fov_axis="x")
    return path.with_hold(HOLD_START, HOLD_FRAMES) if hold and len(frames) > 1 else path


def _rect(mi, center, rotate=None, scale=(1, 1), bsdf=None):
    T = mi.ScalarTransform4f
    m = T().translate(list(center))
    if rotate is not None:
        m = m @ T().rotate(rotate[0], rotate[1])
    m = m @ T().scale([scale[0], scale[1], 1.0])
    d = {"type": "rectangle", "to_world": m}
    if bsdf is not None:
        d["bsdf"] = bsdf
    return d


def _diffuse(rgb):
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(rgb)}}


def _bitmap(mi, pixels: np.ndarray, scale: float = 1.0) -> dict:
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(pixels, dtype=np.float32)),
            "filter_type": "bilinear", "raw": True, "to_uv": mi.ScalarTransform4f().scale([scale, scale, 1.0])}


# ---------------------------------------------------------------- cornell
def _cornell(mi) -> dict:
    d = mi.cornell_box()
    for k in ("sensor", "integrator"):
        d.pop(k, None)
    return d


def _cornell_path() -> CameraPath:
    # Slow orbit (-4..4 degrees about the box's vertical axis) with a dolly in
    # from 2.9 m to 2.7 m; the frustum stays inside the box opening.
    keys = []
    for i in range(9):
        t = i * 0.5
        a = math.radians(-4.0 + 2.0 * i)
        r = 2.9 - 0.05 * i
        keys.append((t, (r * math.sin(a), 0.0, r * math.cos(a)), (0.0, -0.05, 0.0)))
    return _path(keys, fov=48.0)


# ---------------------------------------------------------------- textured room
def _stripes(n: int = 256) -> np.ndarray:
    """High-frequency albedo: thin stripes over a fine two-tone grid, values in [0.05, 0.85]."""
    y, x = np.mgrid[0:n, 0:n] / n
    stripes = 0.5 + 0.5 * np.sign(np.sin(2 * np.pi * 24 * (x + 0.3 * y)))
    grid = ((np.floor(x * 32) + np.floor(y * 32)) % 2)
    base = np.stack([0.15 + 0.6 * stripes, 0.1 + 0.35 * grid, 0.6 - 0.45 * stripes * grid], axis=-1)
    return np.clip(base, 0.05, 0.85)


def _room(mi) -> dict:
    T = mi.ScalarTransform4f
    white = _diffuse((0.7, 0.7, 0.7))
    floor = {
        "type": "roughplastic", "alpha": 0.12, "int_ior": 1.5,
        "diffuse_reflectance": {"type": "checkerboard", "color0": {"type": "rgb", "value": [0.08, 0.08, 0.1]},
                                "color1": {"type": "rgb", "value": [0.8, 0.78, 0.72]},
                                "to_uv": T().scale([16.0, 16.0, 1.0])},
    }
    wall = {"type": "diffuse", "reflectance": _bitmap(mi, _stripes(), scale=2.0)}
    return {
        "type": "scene",
        "floor": _rect(mi, (0, 0, 0), ([1, 0, 0], -90), (2, 2), floor),
        "ceiling": _rect(mi, (0, 3, 0), ([1, 0, 0], 90), (2, 2), white),
        "back": _rect(mi, (0, 1.5, -2), None, (2, 1.5), wall),
        "front": _rect(mi, (0, 1.5, 2), ([0, 1, 0], 180), (2, 1.5), white),
        "left": _rect(mi, (-2, 1.5, 0), ([0, 1, 0], 90), (2, 1.5), _diffuse((0.6, 0.25, 0.2))),
        "right": _rect(mi, (2, 1.5, 0), ([0, 1, 0], -90), (2, 1.5), wall),
        "gold": {"type": "sphere", "center": [-0.55, 0.45, -0.6], "radius": 0.45,
                 "bsdf": {"type": "roughconductor", "material": "Au", "alpha": 0.18}},
        "block": {"type": "cube", "to_world": T().translate([0.7, 0.35, -0.3]).rotate([0, 1, 0], 30).scale(0.35),
                  "bsdf": {"type": "roughplastic", "alpha": 0.25,
                           "diffuse_reflectance": _bitmap(mi, _stripes(128)[::-1], scale=1.0)}},
        # Small light: sharp shadows, hard for 1-spp next-event estimation.
        "light": {"type": "sphere", "center": [0.3, 2.55, 0.2], "radius": 0.06,
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [180.0, 170.0, 150.0]}}},
    }


def _room_path() -> CameraPath:
    keys = [(0.5 * i, (-0.6 + 0.15 * i, 1.5 - 0.03 * i, 1.8), (-0.1 + 0.05 * i, 0.7, -1.0)) for i in range(9)]
    return _path(keys, fov=70.0)


# ---------------------------------------------------------------- pillars (disocclusion)
def _pillars(mi) -> dict:
    T = mi.ScalarTransform4f
    y, x = np.mgrid[0:256, 0:512] / 256.0
    poster = np.stack([0.5 + 0.4 * np.sin(9 * x), 0.45 + 0.4 * np.sin(7 * y + 2 * x),
                       0.5 + 0.4 * np.cos(5 * x * y + 1)], -1)
    d = {
        "type": "scene",
        # Next-event estimation picks the sun 4 times as often as the dim sky.
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.25, 0.3, 0.4]}, "sampling_weight": 1.0},
        "sun": {"type": "directional", "direction": [0.4, -1.0, -0.5], "sampling_weight": 4.0,
                "irradiance": {"type": "rgb", "value": [2.6, 2.4, 2.1]}},
        "floor": _rect(mi, (0, 0, -1.0), ([1, 0, 0], -90), (4.5, 3), _diffuse((0.45, 0.42, 0.38))),
        "backdrop": _rect(mi, (0, 1.25, -3.0), None, (4.5, 1.25),
                          {"type": "diffuse", "reflectance": _bitmap(mi, poster)}),
        "rail": {"type": "cube", "to_world": T().translate([0, 1.6, -1.0]).scale([2.9, 0.02, 0.02]),
                 "bsdf": _diffuse((0.2, 0.2, 0.22))},
    }
    for i in range(17):
        x = -2.8 + 0.35 * i
        d[f"pillar{i:02d}"] = {
            "type": "cylinder", "p0": [x, 0.0, -1.0], "p1": [x, 1.8, -1.0], "radius": 0.035,
            "bsdf": _diffuse((0.75, 0.72, 0.68) if i % 2 else (0.7, 0.3, 0.25)),
        }
    return d


def _pillars_path() -> CameraPath:
    # Lateral pan at 0.6 m/s: strong parallax between the fence and the backdrop.
    keys = [(0.5 * i, (-1.2 + 0.3 * i, 1.2, 1.5), (-1.2 + 0.3 * i + 0.1, 1.0, -3.0)) for i in range(9)]
    return _path(keys, fov=60.0)


# ---------------------------------------------------------------- moving light
def _moving_light(mi) -> dict:
    d = _room(mi)
    d["light"]["center"] = [0.0, 0.0, 0.0]
    d["light"]["to_world"] = mi.ScalarTransform4f()
    return d


def _light_position(t: float) -> list[float]:
    a = 2 * math.pi * t / 4.0  # one turn in 4 s
    return [1.1 * math.cos(a), 2.2, -0.3 + 1.1 * math.sin(a)]


def _animate_light(mi, params, t: float) -> None:
    r = 0.06
    params["light.to_world"] = mi.ScalarTransform4f().translate(_light_position(t)).scale(r)
    params.update()


def _static_room_path() -> CameraPath:
    return _path([(0.0, (0.0, 1.4, 1.8), (0.0, 0.6, -1.0))], fov=70.0)


SCENES: dict[str, BuiltinScene] = {
    s.name: s
    for s in (
        BuiltinScene("cornell", "Cornell box, slow orbit and dolly: diffuse GI, colour bleeding, soft shadows",
                     _cornell, _cornell_path()),
        BuiltinScene("room", "textured room: checkerboard/striped albedo, rough gold and plastic, small light (sharp shadows)",
                     _room, _room_path()),
        # Not at 1280x720, where the real interiors take its place.
        BuiltinScene("pillars", "thin pillars and a rail before a textured backdrop, lateral pan: disocclusions",
                     _pillars, _pillars_path(), presets=("smoke", "quick")),
        BuiltinScene("moving-light", "textured room with a still camera and an orbiting light: temporal lag",
                     _moving_light, _static_room_path(), animate=_animate_light,
                     state=lambda t: {"light_position": _light_position(t)}, presets=()),
    )
}
