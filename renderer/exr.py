"""Multi-channel float32 EXR I/O through OpenImageIO, with atomic writes."""
from __future__ import annotations

import os  # noqa: F401  (tests patch os.replace through this module)
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .atomic import atomic_target
from .errors import InputError


def write_exr(path: Path, channels: dict[str, np.ndarray]) -> None:
    """Write named single-channel planes (H, W) as one float32 EXR, atomically.

    The file appears complete or not at all: a killed writer leaves only a
    hidden temporary file, never a truncated frame.
    """
    path = Path(path)
    names = list(channels)
    planes = [np.asarray(channels[n], dtype=np.float32) for n in names]
    h, w = planes[0].shape
    for n, p in zip(names, planes):
        if p.shape != (h, w):
            raise ValueError(f"channel {n} has shape {p.shape}, expected {(h, w)}")
    pixels = np.ascontiguousarray(np.stack(planes, axis=-1))
    spec = oiio.ImageSpec(w, h, len(names), oiio.FLOAT)
    spec.channelnames = tuple(names)
    spec.attribute("compression", "zip")
    # An empty DateTime stops OpenImageIO from stamping the write time: equal inputs give equal bytes.
    spec.attribute("DateTime", "")
    with atomic_target(path) as tmp:
        out = oiio.ImageOutput.create(str(path))  # the plugin from the final name, not the .tmp
        if out is None or not out.open(str(tmp), spec):
            raise OSError(f"{path}: cannot write EXR: {oiio.geterror()}")
        ok = out.write_image(pixels)
        out.close()
        if not ok:
            raise OSError(f"{path}: EXR write failed: {oiio.geterror()}")


def read_exr(path: Path, names: list[str] | None = None) -> dict[str, np.ndarray]:
    """Read an EXR into named (H, W) float32 planes.

    Raises InputError naming the file when it is missing, truncated or corrupt,
    and naming the channel when a requested one is absent.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"{path}: cannot open EXR ({oiio.geterror().strip() or 'corrupt file'})")
    try:
        spec = inp.spec()
        have = list(spec.channelnames)
        if names is not None:
            missing = [n for n in names if n not in have]
            if missing:
                raise InputError(f"{path}: missing channel {missing[0]!r} (file has {', '.join(have)})")
        pixels = inp.read_image(oiio.FLOAT)
        if pixels is None:
            raise InputError(f"{path}: truncated or corrupt EXR ({oiio.geterror().strip()})")
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, len(have))
    want = names if names is not None else have
    return {n: np.ascontiguousarray(pixels[:, :, have.index(n)]) for n in want}


def read_rgb(path: Path, prefix: str = "") -> np.ndarray:
    """Read the `prefix`R/G/B channels of an EXR as an (H, W, 3) float32 array."""
    names = [f"{prefix}{c}" for c in "RGB"]
    ch = read_exr(path, names)
    return np.stack([ch[n] for n in names], axis=-1)


def write_rgb(path: Path, rgb: np.ndarray) -> None:
    rgb = np.asarray(rgb, dtype=np.float32)
    write_exr(path, {c: rgb[:, :, i] for i, c in enumerate("RGB")})
