"""Camera paths: keyframed poses, read from TOML or JSON or built in code.

Pure data and NumPy, shared by the scene definitions and the renderer (which turns a pose into
Mitsuba's sensor and the world-to-clip matrix, renderer/camera.py).
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from denoisebench.core.errors import InputError

DEFAULT_FPS = 30.0
DEFAULT_FOV = 40.0


@dataclass
class Pose:
    position: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov_x: float  # full horizontal field of view, degrees

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mitsuba's look_at basis: (left, up, forward); the camera looks down +forward."""
        d = self.target - self.position
        d = d / np.linalg.norm(d)
        left = np.cross(self.up, d)
        left = left / np.linalg.norm(left)
        return left, np.cross(d, left), d


@dataclass
class Keyframe:
    time: float
    position: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float | None


@dataclass
class CameraPath:
    """Keyframed camera: frame i is at time i / fps seconds; cubic Hermite between keys, held after the last."""

    keyframes: list[Keyframe]
    fps: float = DEFAULT_FPS
    fov: float | None = None  # default for keys without one; None: the scene's
    fov_axis: str = "x"
    source: str = "built-in"

    def to_dict(self) -> dict:
        return {
            "fps": self.fps,
            "fov": self.fov,
            "fov_axis": self.fov_axis,
            "keyframes": [
                {"time": k.time, "position": k.position.tolist(), "target": k.target.tolist(),
                 "up": k.up.tolist(), **({"fov": k.fov} if k.fov is not None else {})}
                for k in self.keyframes
            ],
        }

    def _interp(self, t: float, attr: str) -> np.ndarray:
        ks = self.keyframes
        vals = [np.asarray(getattr(k, attr), dtype=np.float64) for k in ks]
        if len(ks) == 1 or t <= ks[0].time:
            return vals[0]
        if t >= ks[-1].time:
            return vals[-1]
        i = max(j for j in range(len(ks) - 1) if ks[j].time <= t)
        t0, t1 = ks[i].time, ks[i + 1].time
        if np.array_equal(vals[i], vals[i + 1]):
            return vals[i]  # a hold, exactly (the spline would round)

        def tangent(j):
            # A value repeated on a neighbouring key is a hold: no overshoot into it.
            if (j > 0 and np.array_equal(vals[j], vals[j - 1])) or \
                    (j < len(ks) - 1 and np.array_equal(vals[j], vals[j + 1])):
                return np.zeros_like(vals[j])
            a, b = max(j - 1, 0), min(j + 1, len(ks) - 1)
            return (vals[b] - vals[a]) / (ks[b].time - ks[a].time)

        h = t1 - t0
        s = (t - t0) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return h00 * vals[i] + h10 * h * tangent(i) + h01 * vals[i + 1] + h11 * h * tangent(i + 1)

    def with_hold(self, start_frame: int, frames: int) -> "CameraPath":
        """This path with the camera still for `frames` frames from `start_frame` on; later keys shift back.

        The held pose is the one the path has at `start_frame`; the hold is two equal keys, which
        `_interp` treats as constant between them.
        """
        if start_frame < 0 or frames < 2:
            raise InputError(f"camera hold: needs start_frame >= 0 and frames >= 2, got {start_frame}, {frames}")
        t0, dt = start_frame / self.fps, (frames - 1) / self.fps
        fov = None
        if all(k.fov is not None for k in self.keyframes):
            fov = float(np.interp(t0, [k.time for k in self.keyframes], [k.fov for k in self.keyframes]))
        held = [Keyframe(t0 + s, self._interp(t0, "position"), self._interp(t0, "target"),
                         self._interp(t0, "up"), fov) for s in (0.0, dt)]
        before = [k for k in self.keyframes if k.time < t0 - 1e-9]
        after = [Keyframe(k.time + dt, k.position, k.target, k.up, k.fov)
                 for k in self.keyframes if k.time > t0 + 1e-9]
        return CameraPath(before + held + after, self.fps, self.fov, self.fov_axis, self.source)

    def pose(self, frame: int, width: int, height: int, scene_fov_x: float | None = None) -> Pose:
        t = frame / self.fps
        ks = self.keyframes
        default = self.fov if self.fov is not None else None
        fovs = [k.fov if k.fov is not None else default for k in ks]
        if any(f is None for f in fovs):
            # No field of view in the path: use the scene's (given on the x axis).
            fov = scene_fov_x if scene_fov_x is not None else DEFAULT_FOV
            axis = "x"
        else:
            fov = float(np.interp(t, [k.time for k in ks], fovs))
            axis = self.fov_axis
        if axis == "y":
            fov = math.degrees(2 * math.atan(math.tan(math.radians(fov) / 2) * width / height))
        up = self._interp(t, "up")
        return Pose(self._interp(t, "position"), self._interp(t, "target"), up / np.linalg.norm(up), fov)


def _vec3(v, where: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{where}: expected three finite numbers, got {v!r}")
    return a


def _number(v, where: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo < float(v) < hi):
        raise InputError(f"{where}: expected a number in ({lo:g}, {hi:g}), got {v!r}")
    return float(v)


def camera_path_from_dict(data, source: str) -> CameraPath:
    if not isinstance(data, dict):
        raise InputError(f"{source}: camera path must be a table/object with 'keyframes'")
    unknown = set(data) - {"fps", "fov", "fov_axis", "keyframes"}
    if unknown:
        raise InputError(f"{source}: unknown camera path key {sorted(unknown)[0]!r}")
    fps = _number(data.get("fps", DEFAULT_FPS), f"{source}: fps", 0, 1e4)
    fov = data.get("fov")
    fov = None if fov is None else _number(fov, f"{source}: fov", 0, 180)
    axis = data.get("fov_axis", "x")
    if axis not in ("x", "y"):
        raise InputError(f"{source}: fov_axis must be \"x\" or \"y\", got {axis!r}")
    keys = data.get("keyframes")
    if not isinstance(keys, list) or not keys:
        raise InputError(f"{source}: needs a non-empty list 'keyframes'")
    out = []
    for i, k in enumerate(keys):
        where = f"{source}: keyframe {i}"
        if not isinstance(k, dict):
            raise InputError(f"{where}: expected a table/object")
        bad = set(k) - {"time", "position", "target", "up", "fov"}
        if bad:
            raise InputError(f"{where}: unknown key {sorted(bad)[0]!r}")
        for req in ("time", "position", "target"):
            if req not in k:
                raise InputError(f"{where}: missing {req!r}")
        t = k["time"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
            raise InputError(f"{where} time: expected seconds >= 0, got {t!r}")
        if out and t <= out[-1].time:
            raise InputError(f"{where} time: keyframe times must increase ({t!r} after {out[-1].time!r})")
        t = float(t)
        pos = _vec3(k["position"], f"{where} position")
        tgt = _vec3(k["target"], f"{where} target")
        up = _vec3(k.get("up", [0.0, 1.0, 0.0]), f"{where} up")
        d = tgt - pos
        if np.linalg.norm(d) < 1e-9:
            raise InputError(f"{where}: position and target coincide")
        if np.linalg.norm(up) < 1e-12:  # the test below passes a zero vector (0 < 0 is false)
            raise InputError(f"{where} up: must not be the zero vector")
        if np.linalg.norm(np.cross(up, d)) < 1e-9 * np.linalg.norm(up) * np.linalg.norm(d):
            raise InputError(f"{where}: up is parallel to the view direction")
        kf = None if k.get("fov") is None else _number(k["fov"], f"{where} fov", 0, 180)
        out.append(Keyframe(t, pos, tgt, up, kf))
    return CameraPath(out, fps, fov, axis, source)


def load_camera_path(path: Path) -> CameraPath:
    """Read a camera path from TOML (.toml) or JSON (anything else); see docs/RENDERER.md."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: camera path file not found")
    try:
        text = path.read_text()
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: malformed camera path ({e})") from None
    return camera_path_from_dict(data, str(path))
