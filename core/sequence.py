"""The on-disk sequence format (docs/FORMAT.md): manifest.json plus one EXR per frame.

This module is the only code that knows file names and channel names; every
other room reads sequences through `Sequence` and `Frame`.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import OpenImageIO as oiio

from .arrays import load_arrays, store_arrays
from .atomic import write_atomic_bytes
from .errors import InputError
from .exr import exr_size, read_exr_groups, write_exr

FORMAT_VERSION = 2
"""2: frames may carry the optional channels below (version 1 sequences, without them, still load)."""
MANIFEST = "manifest.json"

# Channel names inside frames/NNNN.exr, in the order they are written.
COLOR = ("R", "G", "B")
ALBEDO = ("albedo.R", "albedo.G", "albedo.B")
NORMAL = ("normal.X", "normal.Y", "normal.Z")
POSITION = ("position.X", "position.Y", "position.Z")
DEPTH = ("depth.Z",)
FRAME_CHANNELS = COLOR + ALBEDO + NORMAL + POSITION + DEPTH
# Optional groups (docs/FORMAT.md): a frame has all of a group's channels or none.
# emission + direct + indirect = colour, from the same samples; motion: screen-space
# offset (pixels, x right, y down) from a pixel's sample to where it was in the previous frame.
OPTIONAL = {
    "emission": ("emission.R", "emission.G", "emission.B"),
    "direct": ("direct.R", "direct.G", "direct.B"),
    "indirect": ("indirect.R", "indirect.G", "indirect.B"),
    "motion": ("motion.X", "motion.Y"),
}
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
    # Optional channels (None where the sequence lacks them): see OPTIONAL.
    emission: np.ndarray | None = None
    direct: np.ndarray | None = None
    indirect: np.ndarray | None = None
    motion: np.ndarray | None = None

    @property
    def channels(self) -> tuple[str, ...]:
        """The optional channels this frame carries."""
        return tuple(k for k in OPTIONAL if getattr(self, k) is not None)

    @property
    def height(self) -> int:
        return self.color.shape[0]

    @property
    def width(self) -> int:
        return self.color.shape[1]


def write_frame_exr(path: Path, color, albedo, normal, position, depth, **optional) -> None:
    """One frame's EXR; `optional` holds any of OPTIONAL's groups (None: not written)."""
    unknown = set(optional) - set(OPTIONAL)
    if unknown:
        raise ValueError(f"unknown optional channels {sorted(unknown)}")
    planes = {}
    groups: list[tuple[tuple[str, ...], Any]] = [(COLOR, color), (ALBEDO, albedo), (NORMAL, normal),
                                                (POSITION, position)]
    groups += [(OPTIONAL[k], v) for k, v in optional.items() if v is not None]
    for names, img in groups:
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
    """The required buffers and whichever optional groups the file has complete."""
    return read_exr_groups(path, {"color": COLOR, "albedo": ALBEDO, "normal": NORMAL, "position": POSITION,
                                  "depth": DEPTH}, optional=OPTIONAL)


def exr_channels(path: Path) -> tuple[str, ...]:
    """The optional groups a frame file has complete (reads the header only)."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"{path}: cannot open EXR ({oiio.geterror().strip() or 'corrupt file'})")
    have = set(inp.spec().channelnames)
    inp.close()
    return tuple(k for k, names in OPTIONAL.items() if set(names) <= have)


def nonfinite_counts(buffers: dict[str, np.ndarray]) -> dict[str, int]:
    """Per buffer, how many values are NaN or infinite (only buffers that have any)."""
    out = {}
    for k, v in buffers.items():
        n = int(v.size - np.count_nonzero(np.isfinite(v)))
        if n:
            out[k] = n
    return out


def describe_nonfinite(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {n}" for k, n in counts.items())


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
            version = int(self.manifest.get("format_version", 1))
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{mpath}: malformed manifest (missing or bad {e})") from None
        if version > FORMAT_VERSION:
            raise InputError(f"{mpath}: format version {version} is newer than this denoisebench reads "
                             f"({FORMAT_VERSION}); update denoisebench")
        self._channels: tuple[str, ...] | None = None
        self._decoded: Path | None = None
        # Non-finite inputs are sanitised by the denoisers but cost quality: say so, once per sequence.
        self._warned = False
        counts = self.manifest.get("nonfinite_inputs")
        if isinstance(counts, dict) and any(counts.values()):
            self._warn(f"non-finite values (NaN/Inf) in the inputs, counted over all frames: "
                       f"{describe_nonfinite({k: v for k, v in counts.items() if v})}")

    def _warn(self, what: str) -> None:
        if not self._warned:
            self._warned = True
            print(f"denoisebench: warning: {self.name} ({self.root}): {what}; denoisers replace them, which costs "
                  "quality", file=sys.stderr)

    @property
    def name(self) -> str:
        return str(self.manifest.get("scene", {}).get("name", self.root.name))

    def __len__(self) -> int:
        return len(self.frames_meta)

    @property
    def channels(self) -> tuple[str, ...]:
        """The optional channels (OPTIONAL's keys) every frame of this sequence carries.

        From the manifest's `channels` where written, else from frame 0's file
        (format version 1 and imported sequences have none of them).
        """
        if self._channels is None:
            listed = self.manifest.get("channels")
            if isinstance(listed, list):
                self._channels = tuple(k for k in OPTIONAL if k in listed)
            elif len(self) and frame_path(self.root, 0).is_file():
                self._channels = exr_channels(frame_path(self.root, 0))
            else:
                self._channels = ()
        return self._channels

    def check_files(self) -> None:
        """Every frame and reference file there, with the manifest's size (headers only): a damaged
        sequence is refused before a command writes anything."""
        for i in range(len(self)):
            for path in (frame_path(self.root, i), reference_path(self.root, i)):
                wh = exr_size(path)
                if wh != (self.width, self.height):
                    raise InputError(f"{path}: size {wh[0]}x{wh[1]} does not match the manifest's "
                                     f"{self.width}x{self.height}")

    def keep_decoded(self, folder: Path | None) -> None:
        """Keep every frame's and reference's decoded buffers in `folder` (raw .npy, read back mapped)
        the first time they are read, so that later reads skip the EXR decoding. A zip EXR of a
        1280x720 frame takes ~0.45 s of one core to decode, and a run reads each frame once per
        method to denoise and once to score it. The caller owns the folder (run: the scene's scratch)."""
        self._decoded = None if folder is None else Path(folder)

    def _buffers(self, kind: str, index: int, read) -> dict[str, np.ndarray]:
        if self._decoded is None:
            return read()
        d = self._decoded / f"{kind}-{index:05d}"
        stored = load_arrays(d)
        if stored is not None:
            return stored
        buffers = read()
        try:
            store_arrays(d, buffers)
        except OSError:
            pass  # no room for the copy: the EXR is read again next time
        return buffers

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
        buffers = self._buffers("frame", index, lambda: read_frame_exr(frame_path(self.root, index)))
        if buffers["color"].shape[:2] != (self.height, self.width):
            raise InputError(
                f"{frame_path(self.root, index)}: size {buffers['color'].shape[1]}x{buffers['color'].shape[0]}"
                f" does not match manifest {self.width}x{self.height}"
            )
        if not self._warned:
            bad = nonfinite_counts(buffers)
            if bad:
                self._warn(f"frame {index} has non-finite values (NaN/Inf): {describe_nonfinite(bad)}")
        w2c, pos, jit = self.camera(index)
        ref = self.reference(index) if with_reference else None
        return Frame(index=index, world_to_clip=w2c, camera_position=pos, jitter=jit, reference=ref, **buffers)

    def reference(self, index: int) -> np.ndarray:
        return self._reference(index)["rgb"]

    def _reference(self, index: int) -> dict[str, np.ndarray]:
        """The reference file's mean ("rgb") and, where stored, its halves ("a", "b"), from one read."""
        return self._buffers("reference", index, lambda: read_exr_groups(
            reference_path(self.root, index), {"rgb": COLOR}, optional={"a": HALF_A, "b": HALF_B}))

    def reference_halves(self, index: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The reference's two independent half-sample means, (H, W, 3) each; None if not stored.

        Their difference measures the reference's own noise in any metric
        (e.g. PSNR(a, b) in a display encoding); the mean is `reference(index)`.
        """
        ch = self._reference(index)
        if "a" not in ch or "b" not in ch:
            return None
        return ch["a"], ch["b"]

    def reference_psnr(self, index: int) -> float | None:
        """PSNR between the reference's two independent halves (its noise ceiling)."""
        return self.frames_meta[index].get("reference_half_psnr")

    def frames(self, with_reference: bool = False):
        for i in range(len(self)):
            yield self.frame(i, with_reference)
