"""The on-disk sequence format (docs/FORMAT.md): manifest.json plus one EXR per frame.

This module is the only code that knows file names and channel names; every
other room reads sequences through `Sequence` and `Frame`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .exr import read_exr, read_rgb, write_atomic_bytes, write_exr, write_rgb

FORMAT_VERSION = 1
MANIFEST = "manifest.json"

# Channel names inside frames/NNNN.exr, in the order they are written.
COLOR = ("R", "G", "B")
ALBEDO = ("albedo.R", "albedo.G", "albedo.B")
NORMAL = ("normal.X", "normal.Y", "normal.Z")
POSITION = ("position.X", "position.Y", "position.Z")
DEPTH = ("depth.Z",)
FRAME_CHANNELS = COLOR + ALBEDO + NORMAL + POSITION + DEPTH
# reference/NNNN.exr: the mean (R G B) and, from the renderer, its two independent halves.
HALF_A = ("half_a.R", "half_a.G", "half_a.B")
HALF_B = ("half_b.R", "half_b.G", "half_b.B")


def frame_path(root: Path, index: int) -> Path:
    return Path(root) / "frames" / f"{index:04d}.exr"


def reference_path(root: Path, index: int) -> Path:
    return Path(root) / "reference" / f"{index:04d}.exr"


@dataclass
class Frame:
    """One frame's denoiser inputs, all float32 and (H, W[, 3]), linear, world space.

    world_to_clip: (4, 4) float64, column-vector convention, unjittered; see
    docs/FORMAT.md for the pixel mapping. jitter: the frame's subpixel offset in
    pixels, each component in [-0.5, 0.5): pixel (x, y) was sampled at
    (x + 0.5 + jitter[0], y + 0.5 + jitter[1]) with y pointing down.
    depth: view-space distance along the camera's forward axis; 0 where the
    primary ray missed (normal and position are 0 there too).
    """

    index: int
    color: np.ndarray
    albedo: np.ndarray
    normal: np.ndarray
    position: np.ndarray
    depth: np.ndarray
    world_to_clip: np.ndarray
    camera_position: np.ndarray
    jitter: np.ndarray
    reference: np.ndarray | None = None

    @property
    def height(self) -> int:
        return self.color.shape[0]

    @property
    def width(self) -> int:
        return self.color.shape[1]


def _stack(ch: dict[str, np.ndarray], names) -> np.ndarray:
    return np.stack([ch[n] for n in names], axis=-1)


def write_frame_exr(path: Path, color, albedo, normal, position, depth) -> None:
    planes = {}
    for names, img in ((COLOR, color), (ALBEDO, albedo), (NORMAL, normal), (POSITION, position)):
        img = np.asarray(img, dtype=np.float32)
        for i, n in enumerate(names):
            planes[n] = img[:, :, i]
    planes[DEPTH[0]] = np.asarray(depth, dtype=np.float32)
    write_exr(path, planes)


def write_reference_exr(path: Path, mean, half_a=None, half_b=None) -> None:
    planes = {}
    for names, img in ((COLOR, mean), (HALF_A, half_a), (HALF_B, half_b)):
        if img is not None:
            img = np.asarray(img, dtype=np.float32)
            planes.update({n: img[:, :, i] for i, n in enumerate(names)})
    write_exr(path, planes)


def read_frame_exr(path: Path) -> dict[str, np.ndarray]:
    ch = read_exr(path, list(FRAME_CHANNELS))
    return {
        "color": _stack(ch, COLOR),
        "albedo": _stack(ch, ALBEDO),
        "normal": _stack(ch, NORMAL),
        "position": _stack(ch, POSITION),
        "depth": ch[DEPTH[0]],
    }


def write_manifest(root: Path, manifest: dict) -> None:
    data = json.dumps(manifest, indent=1, sort_keys=False).encode()
    write_atomic_bytes(Path(root) / MANIFEST, data)


class Sequence:
    """A sequence directory: manifest.json, frames/NNNN.exr, reference/NNNN.exr."""

    def __init__(self, root: Path):
        self.root = Path(root)
        mpath = self.root / MANIFEST
        if not mpath.is_file():
            raise InputError(f"{self.root}: not a sequence (no {MANIFEST})")
        try:
            self.manifest = json.loads(mpath.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise InputError(f"{mpath}: unreadable manifest ({e})") from None
        try:
            self.width, self.height = (int(v) for v in self.manifest["resolution"])
            self.frames_meta = list(self.manifest["frames"])
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{mpath}: malformed manifest (missing or bad {e})") from None

    @property
    def name(self) -> str:
        return str(self.manifest.get("scene", {}).get("name", self.root.name))

    def __len__(self) -> int:
        return len(self.frames_meta)

    def camera(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.frames_meta[index]
        return (
            np.asarray(m["world_to_clip"], dtype=np.float64).reshape(4, 4),
            np.asarray(m["camera_position"], dtype=np.float64),
            np.asarray(m["jitter"], dtype=np.float64),
        )

    def frame(self, index: int, with_reference: bool = False) -> Frame:
        if not 0 <= index < len(self):
            raise InputError(f"{self.root}: frame {index} out of range (0..{len(self) - 1})")
        buffers = read_frame_exr(frame_path(self.root, index))
        if buffers["color"].shape[:2] != (self.height, self.width):
            raise InputError(
                f"{frame_path(self.root, index)}: size {buffers['color'].shape[1]}x{buffers['color'].shape[0]}"
                f" does not match manifest {self.width}x{self.height}"
            )
        w2c, pos, jit = self.camera(index)
        ref = self.reference(index) if with_reference else None
        return Frame(index=index, world_to_clip=w2c, camera_position=pos, jitter=jit, reference=ref, **buffers)

    def reference(self, index: int) -> np.ndarray:
        return read_rgb(reference_path(self.root, index))

    def reference_halves(self, index: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The reference's two independent half-sample means, (H, W, 3) each; None if not stored.

        Their difference measures the reference's own noise in any metric
        (e.g. PSNR(a, b) in a display encoding); the mean is `reference(index)`.
        """
        import OpenImageIO as oiio

        path = reference_path(self.root, index)
        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            raise InputError(f"{path}: cannot open EXR ({oiio.geterror().strip() or 'corrupt file'})")
        names = set(inp.spec().channelnames)
        inp.close()
        if not set(HALF_A + HALF_B) <= names:
            return None
        ch = read_exr(path, list(HALF_A + HALF_B))
        return _stack(ch, HALF_A), _stack(ch, HALF_B)

    def reference_psnr(self, index: int) -> float | None:
        """PSNR between the reference's two independent halves (its noise ceiling)."""
        return self.frames_meta[index].get("reference_half_psnr")

    def frames(self, with_reference: bool = False):
        for i in range(len(self)):
            yield self.frame(i, with_reference)
