"""PNG previews and heat maps for the reports (8-bit sRGB, written atomically)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio
from denoisebench.core.atomic import atomic_target, ensure_space

# Matplotlib's "magma" (van der Walt & Smith, CC0), sampled at entries 0, 32, ..., 224, 255
# of its 256-entry table; the same ramp FLIP's own tools use for error maps.
MAGMA = np.array([
    [0.001462, 0.000466, 0.013866],
    [0.113094, 0.065492, 0.276784],
    [0.316654, 0.071690, 0.485380],
    [0.512831, 0.148179, 0.507648],
    [0.716387, 0.214982, 0.475290],
    [0.904281, 0.319610, 0.388137],
    [0.986700, 0.535582, 0.382210],
    [0.996898, 0.769591, 0.534892],
    [0.987053, 0.991438, 0.749504],
], dtype=np.float64)
_MAGMA_T = np.array([0, 32, 64, 96, 128, 160, 192, 224, 255], dtype=np.float64) / 255.0

# Scales of the two error maps; the report draws their legends from these.
FLIP_SCALE = {"metric": "flip", "colormap": "magma", "scale": "linear", "min": 0.0, "max": 1.0}
RELMSE_SCALE = {"metric": "relmse", "colormap": "magma", "scale": "log10", "min": 1e-4, "max": 1.0}


def colormap(t: np.ndarray) -> np.ndarray:
    """Map values in [0, 1] (clipped) to magma RGB in [0, 1], shape (..., 3)."""
    t = np.clip(np.nan_to_num(np.asarray(t, dtype=np.float64), nan=1.0), 0.0, 1.0)
    return np.stack([np.interp(t, _MAGMA_T, MAGMA[:, c]) for c in range(3)], axis=-1)


def css_gradient(direction: str = "to right") -> str:
    """The colormap as a CSS linear-gradient, for legends."""
    stops = ", ".join(f"rgb({r * 255:.0f},{g * 255:.0f},{b * 255:.0f}) {t * 100:.1f}%"
                      for t, (r, g, b) in zip(_MAGMA_T, MAGMA))
    return f"linear-gradient({direction}, {stops})"


def flip_heatmap(flip_map: np.ndarray) -> np.ndarray:
    """FLIP's per-pixel error (already in [0, 1]) as magma RGB."""
    return colormap(np.asarray(flip_map, dtype=np.float64))


def relmse_heatmap(relmse_map: np.ndarray, lo: float = RELMSE_SCALE["min"], hi: float = RELMSE_SCALE["max"]) -> np.ndarray:
    """Per-pixel relMSE on a log10 scale from `lo` to `hi` as magma RGB.

    A fixed scale (not per image) so colours compare across methods and frames.
    """
    return colormap(relmse_levels(relmse_map, lo, hi))


def flip_levels(flip_map: np.ndarray) -> np.ndarray:
    """FLIP's per-pixel error as the heat map's stored levels in [0, 1] (a grey PNG; report.html colours
    it with `colormap` through an SVG filter: the same colours, at an eighth of the file size)."""
    return np.clip(np.nan_to_num(np.asarray(flip_map, dtype=np.float64), nan=1.0), 0.0, 1.0)


def relmse_levels(relmse_map: np.ndarray, lo: float = RELMSE_SCALE["min"], hi: float = RELMSE_SCALE["max"]) -> np.ndarray:
    """Per-pixel relMSE on the fixed log10 scale from `lo` to `hi`, as stored levels in [0, 1]."""
    m = np.asarray(relmse_map, dtype=np.float64)
    if m.ndim == 3:
        m = m.mean(axis=-1)
    t = (np.log10(np.maximum(m, lo)) - np.log10(lo)) / (np.log10(hi) - np.log10(lo))
    return np.clip(np.nan_to_num(t, nan=1.0), 0.0, 1.0)


def svg_colormap_filter(fid: str) -> str:
    """An SVG filter that maps a grey level t to colormap(t) (feComponentTransfer tables are linear
    between their values, as colormap is between its stops; the stops are evenly spaced but the last)."""
    grid = np.linspace(0.0, 1.0, 33)
    rgb = colormap(grid)
    funcs = "".join(f'<feFunc{c} type="table" tableValues="{" ".join(f"{v:.4f}" for v in rgb[:, k])}"/>'
                    for k, c in enumerate("RGB"))
    return (f'<svg width="0" height="0" style="position:absolute" aria-hidden="true"><filter id="{fid}" '
            f'color-interpolation-filters="sRGB"><feComponentTransfer>{funcs}</feComponentTransfer></filter></svg>')


def to_u8(img01: np.ndarray) -> np.ndarray:
    a = np.nan_to_num(np.asarray(img01, dtype=np.float64), nan=0.0)
    return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_png(path: Path, img01: np.ndarray) -> None:
    """Write an (H, W, 3) or (H, W) image with values in [0, 1] as 8-bit PNG, atomically.

    Values are stored as given: pass display-encoded (sRGB) colour.
    """
    path = Path(path)
    px = np.ascontiguousarray(to_u8(img01))
    if px.ndim == 2:
        px = px[:, :, None]
    h, w, c = px.shape
    ensure_space(path, px.nbytes + 65536)  # compressed, it is never much larger than raw
    with atomic_target(path) as tmp:
        out = oiio.ImageOutput.create(str(path))  # the PNG writer from the final name, not the .tmp
        spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
        spec.attribute("png:compressionLevel", 3)
        spec.attribute("png:filter", 16)  # Sub only: 40 % faster than trying every filter per row, 1-3 % larger
        spec.attribute("DateTime", "")  # no write time: equal images give equal bytes
        if out is None or not out.open(str(tmp), spec):
            raise OSError(f"{path}: cannot write PNG: {oiio.geterror()}")
        ok = out.write_image(px)
        ok = out.close() and ok
        err = out.geterror()  # OpenImageIO's PNG writer reports a failed write(2) only here
        if not ok or err:
            raise OSError(f"{path}: PNG write failed: {(err or oiio.geterror()).strip().splitlines()[0]}")


def read_png(path: Path) -> np.ndarray:
    """Read a PNG back as uint8 (H, W, C) (tests and the report's checks)."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"{path}: cannot open PNG: {oiio.geterror()}")
    try:
        px = inp.read_image(oiio.UINT8)
    finally:
        inp.close()
    return np.asarray(px)
