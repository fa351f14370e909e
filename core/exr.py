"""Multi-channel float32 EXR I/O through OpenImageIO, with atomic writes."""
from __future__ import annotations

import os  # noqa: F401  (tests patch os.replace through this module)
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .atomic import atomic_target, ensure_space
from .errors import InputError


HALF_MAX = 65504.0  # the largest finite half float


def write_exr(path: Path, channels: dict[str, np.ndarray], half: bool = False) -> None:
    """Write named single-channel planes (H, W) as one float32 EXR (half: float16, values clamped to
    +-HALF_MAX), zip-compressed, atomically.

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
    if half:
        pixels = np.clip(pixels, -HALF_MAX, HALF_MAX)
    spec = oiio.ImageSpec(w, h, len(names), oiio.HALF if half else oiio.FLOAT)
    spec.channelnames = tuple(names)
    spec.attribute("compression", "zip")
    # An empty DateTime stops OpenImageIO from stamping the write time: equal inputs give equal bytes.
    spec.attribute("DateTime", "")
    ensure_space(path, pixels.nbytes + 65536)  # compressed, it is never much larger than raw
    with atomic_target(path) as tmp:
        out = oiio.ImageOutput.create(str(path))  # the plugin from the final name, not the .tmp
        if out is None or not out.open(str(tmp), spec):
            raise OSError(f"{path}: cannot write EXR: {oiio.geterror()}")
        ok = out.write_image(pixels)
        ok = out.close() and ok
        err = out.geterror()  # a failed write(2) may show only here
        if not ok or err:
            raise OSError(f"{path}: EXR write failed: {(err or oiio.geterror()).strip().splitlines()[0]}")


def read_exr(path: Path, names: list[str] | None = None) -> dict[str, np.ndarray]:
    """Read an EXR into named (H, W) float32 planes.

    Raises InputError naming the file when it is missing, truncated or corrupt,
    and naming the channel when a requested one is absent.
    """
    if names is None:
        return read_exr_groups(path, {}, all_channels=True)
    return read_exr_groups(path, {n: (n,) for n in names})


def _open(path: Path):
    """An EXR opened for reading; InputError if it is missing, empty or not an EXR."""
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"{path}: cannot open EXR ({oiio.geterror().strip() or 'corrupt file'})")
    return inp


def exr_size(path: Path) -> tuple[int, int]:
    """(width, height) from an EXR's header, without reading its pixels (a file cut short after its
    header shows only when read)."""
    inp = _open(Path(path))
    try:
        spec = inp.spec()
        return int(spec.width), int(spec.height)
    finally:
        inp.close()


def read_exr_groups(path: Path, groups: dict, optional: dict | None = None,
                    all_channels: bool = False) -> dict[str, np.ndarray]:
    """Named groups of an EXR's channels from one read: (H, W) for a group of one channel, else
    (H, W, k) in the group's order, float32, contiguous. A channel missing from `groups` raises
    InputError naming it; an `optional` group is returned only when all its channels are there.
    all_channels: also every channel by its own name, as (H, W) planes."""
    path = Path(path)
    inp = _open(path)
    try:
        spec = inp.spec()
        have = list(spec.channelnames)
        missing = [n for names in groups.values() for n in names if n not in have]
        if missing:
            raise InputError(f"{path}: missing channel {missing[0]!r} (file has {', '.join(have)})")
        pixels = inp.read_image(oiio.FLOAT)
        if pixels is None:
            raise InputError(f"{path}: truncated or corrupt EXR ({oiio.geterror().strip()})")
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, len(have))
    want = dict(groups)
    if all_channels:
        want.update({n: (n,) for n in have})
    for k, names in (optional or {}).items():
        if all(n in have for n in names):
            want[k] = names
    out = {}
    for k, names in want.items():
        idx = [have.index(n) for n in names]
        # One copy per group (fancy indexing), not a plane per channel stacked again.
        out[k] = np.ascontiguousarray(pixels[:, :, idx[0]]) if len(idx) == 1 else pixels[:, :, idx]
    return out


def read_rgb(path: Path, prefix: str = "") -> np.ndarray:
    """Read the `prefix`R/G/B channels of an EXR as an (H, W, 3) float32 array."""
    return read_exr_groups(path, {"rgb": tuple(f"{prefix}{c}" for c in "RGB")})["rgb"]


def write_rgb(path: Path, rgb: np.ndarray, half: bool = False) -> None:
    rgb = np.asarray(rgb, dtype=np.float32)
    write_exr(path, {c: rgb[:, :, i] for i, c in enumerate("RGB")}, half=half)
