"""Per-frame jitter and the world-to-clip matrix of a camera pose (the paths live in scenes/camera_path.py).

Pure NumPy: it must agree with Mitsuba's `perspective` sensor built from the
same pose (checked by tests/test_render_projection.py), but does not import it.
"""
from __future__ import annotations

import math

import numpy as np

from denoisebench.scenes.camera_path import (DEFAULT_FOV, DEFAULT_FPS, CameraPath, Keyframe, Pose,  # noqa: F401
                                camera_path_from_dict, load_camera_path)

NEAR = 0.01  # metres
FAR = 1000.0


def halton(index: int, base: int) -> float:
    """Radical inverse of `index` (>= 1) in `base`."""
    f, r = 1.0, 0.0
    while index > 0:
        f /= base
        r += f * (index % base)
        index //= base
    return r


def jitter(frame: int) -> tuple[float, float]:
    """Frame `frame`'s subpixel offset in pixels, in [-0.5, 0.5)^2: Halton(2, 3) from index 1."""
    return halton(frame + 1, 2) - 0.5, halton(frame + 1, 3) - 0.5


def world_to_clip(pose: Pose, width: int, height: int, near: float = NEAR, far: float = FAR) -> np.ndarray:
    """Unjittered view-projection in the docs/FORMAT.md convention (column vectors).

    ndc.x points right and ndc.y up, both in [-1, 1] over the film; ndc.z maps
    view depth [near, far] to [0, 1]; clip.w is the view depth.
    """
    left, up, fwd = pose.frame()
    right = -left
    cot_x = 1.0 / math.tan(math.radians(pose.fov_x) / 2.0)
    cot_y = cot_x * width / height
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = right, up, fwd
    view[:3, 3] = -view[:3, :3] @ pose.position
    proj = np.zeros((4, 4))
    proj[0, 0] = cot_x
    proj[1, 1] = cot_y
    proj[2, 2] = far / (far - near)
    proj[2, 3] = -far * near / (far - near)
    proj[3, 2] = 1.0
    return proj @ view


def project(w2c: np.ndarray, points: np.ndarray, width: int, height: int) -> np.ndarray:
    """World points (..., 3) to continuous pixel coordinates (..., 2), y down."""
    p = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1) @ w2c.T
    ndc = p[..., :2] / p[..., 3:4]
    return np.stack([(ndc[..., 0] * 0.5 + 0.5) * width, (0.5 - ndc[..., 1] * 0.5) * height], axis=-1)
