"""The one display transform shared by every LDR metric and every image shown to people.

linear RGB -> exposure (2^EV) -> tonemap -> sRGB transfer function (colour-science).
Definitions and citations: docs/METRICS.md.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from denoisebench.core.errors import InputError

TONEMAPS = ("clamp", "reinhard", "aces")

# Narkowicz (2016) fit of the ACES RRT+ODT; inputs pre-scaled by 0.6 as in FLIP's ACES tonemapper.
_ACES_A, _ACES_B, _ACES_C, _ACES_D, _ACES_E = 2.51, 0.03, 2.43, 0.59, 0.14
_ACES_PRE = 0.6


def _colour():
    # colour-science warns at import when matplotlib is absent; plotting is not used here.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    return colour


def check_image(name: str, img, ndim: int = 3) -> np.ndarray:
    """Return `img` as float32 (H, W, 3), raising InputError on the wrong shape or non-finite values."""
    if not isinstance(img, np.ndarray):
        raise InputError(f"{name}: expected a numpy array, got {type(img).__name__}")
    if ndim == 3 and (img.ndim != 3 or img.shape[2] != 3):
        raise InputError(f"{name}: expected an (H, W, 3) RGB image, got shape {img.shape}")
    if img.shape[0] < 1 or img.shape[1] < 1:
        raise InputError(f"{name}: empty image, shape {img.shape}")
    if not np.issubdtype(img.dtype, np.floating) and not np.issubdtype(img.dtype, np.integer):
        raise InputError(f"{name}: expected a numeric image, got dtype {img.dtype}")
    img = np.asarray(img, dtype=np.float32)
    finite = np.isfinite(img)
    if not finite.all():
        bad = int((~finite).any(axis=-1).sum()) if img.ndim == 3 else int((~finite).sum())
        raise InputError(f"{name}: {bad} pixel(s) are NaN or infinite")
    return img


class DisplayTransform:
    """exposure (EV) -> tonemap ("clamp", "reinhard", "aces") -> sRGB encoding, output float32 in [0, 1]."""

    def __init__(self, exposure: float = 0.0, tonemap: str = "clamp"):
        try:
            exposure = float(exposure)
        except (TypeError, ValueError):
            raise InputError(f"display exposure must be a number of EV, got {exposure!r}") from None
        if not math.isfinite(exposure) or abs(exposure) > 64:
            raise InputError(f"display exposure must be a finite EV in [-64, 64], got {exposure}")
        tm = str(tonemap).lower()
        if tm not in TONEMAPS:
            raise InputError(f"unknown tonemap {tonemap!r}; choose one of {', '.join(TONEMAPS)}")
        self.exposure = exposure
        self.tonemap = tm
        self._scale = np.float32(2.0**exposure)

    def tonemapped(self, linear: np.ndarray) -> np.ndarray:
        """Exposure and tonemap, still linear (display-referred), float32 in [0, 1]."""
        x = np.maximum(linear * self._scale, np.float32(0.0), dtype=np.float32)
        if self.tonemap == "clamp":
            np.minimum(x, np.float32(1.0), out=x)
        elif self.tonemap == "reinhard":
            # Per channel x / (1 + x), the global operator of Reinhard et al. 2002 (as FLIP applies it).
            x = x / (np.float32(1.0) + x)
        else:
            x *= np.float32(_ACES_PRE)
            x = (x * (_ACES_A * x + _ACES_B)) / (x * (_ACES_C * x + _ACES_D) + _ACES_E)
            np.clip(x, 0.0, 1.0, out=x)
        return x.astype(np.float32, copy=False)

    def encode(self, linear: np.ndarray, name: str = "image", check: bool = True) -> np.ndarray:
        """Linear (H, W, 3) radiance -> sRGB-encoded float32 (H, W, 3) in [0, 1].

        check=False skips validation for arrays already passed through check_image.
        """
        if check:
            linear = check_image(name, linear)
        x = self.tonemapped(linear)
        enc = _colour().cctf_encoding(x, function="sRGB")
        enc = np.asarray(enc, dtype=np.float32)
        # The sRGB curve maps [0, 1] to [0, 1]; clip only float rounding at the ends.
        np.clip(enc, 0.0, 1.0, out=enc)
        return enc

    def describe(self) -> dict:
        tm = {
            "clamp": "clamp to [0, 1]",
            "reinhard": "Reinhard x/(1+x) per channel",
            "aces": "ACES fit (Narkowicz 2016) on 0.6x, clamped",
        }[self.tonemap]
        return {
            "exposure_ev": self.exposure,
            "tonemap": self.tonemap,
            "transfer": "sRGB (IEC 61966-2-1), colour.cctf_encoding",
            "text": f"exposure {self.exposure:+g} EV, {tm}, sRGB transfer function",
        }

    def __str__(self) -> str:
        return self.describe()["text"]

    def __repr__(self) -> str:
        return f"DisplayTransform(exposure={self.exposure!r}, tonemap={self.tonemap!r})"
