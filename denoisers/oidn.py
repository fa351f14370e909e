"""Intel Open Image Denoise (OIDN) as an offline-quality, single-frame anchor (optional extra [oidn]).

OIDN is a neural denoiser for path-traced images; it runs through the `pyoidn`
binding on the CPU here, not through OpenCL, so it times itself on the host
(Denoiser.timed_on = "host"). It sees one frame at a time: HDR colour with the
noise-free albedo and normal as auxiliary images (cleanAux), the "RT" filter
with OIDN's default quality. See docs/OIDN.md.
"""
from __future__ import annotations

import importlib.util

import numpy as np

from .base import Denoiser, Param
from denoisebench.core.errors import InputError
from denoisebench.core.conventions import RADIANCE_MAX  # the OpenCL methods' sanitising bound, for equal inputs

INSTALL_HINT = "pip install 'denoisebench[oidn]' (or: pip install pyoidn)"


def _missing() -> str | None:
    # Only looked up, not imported: pyoidn imports PyTorch when present, seconds that a listing should not pay.
    if importlib.util.find_spec("pyoidn") is None:
        return f"needs the pyoidn package: {INSTALL_HINT}"
    return None


class OIDN(Denoiser):
    name = "oidn"
    summary = "Intel Open Image Denoise, RT filter on HDR colour + albedo + normal (offline anchor, CPU)"
    citation = "Áfra, Intel Open Image Denoise, 2019-2025, https://www.openimagedenoise.org"
    params = (
        Param("quality", "high", "OIDN filter quality: high is OIDN's default for the RT filter",
              "OIDN API: RT filter quality (OIDN_QUALITY_DEFAULT = high)", choices=("high", "balanced", "fast")),
        Param("clean_aux", True, "the albedo and normal are noise-free (OIDN then skips prefiltering them); "
              "true for denoisebench sequences, whose features come from the primary hit",
              "OIDN API: RT filter cleanAux"),
        Param("aux", "albedo+normal", "auxiliary images passed to OIDN (OIDN accepts a normal only together with an albedo)",
              choices=("albedo+normal", "albedo", "none")),
    )
    host_stage = "oidn"
    timed_on = "host"
    traits = ("offline", "single-frame")

    @classmethod
    def unavailable(cls) -> str | None:
        return _missing()

    def __init__(self, runtime, width: int, height: int, **params):
        super().__init__(runtime, width, height, **params)
        why = _missing()
        if why is not None:
            raise InputError(f"oidn: {why}")
        try:
            import pyoidn
        except Exception as e:  # a broken native library: this run fails with the reason, the others go on
            raise InputError(f"oidn: pyoidn failed to import ({type(e).__name__}: {e}); reinstall with {INSTALL_HINT}") from None
        self._oidn = pyoidn

    def _process(self, frame) -> np.ndarray:
        # OIDN wants HDR colour finite and non-negative, albedo in [0, 1], normals in [-1, 1].
        color = np.nan_to_num(np.asarray(frame.color, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        color = np.clip(color, 0.0, RADIANCE_MAX)
        albedo = normal = None
        if self.p.aux in ("albedo+normal", "albedo"):
            albedo = np.clip(np.nan_to_num(np.asarray(frame.albedo, np.float32)), 0.0, 1.0)
        if self.p.aux == "albedo+normal":
            normal = np.clip(np.nan_to_num(np.asarray(frame.normal, np.float32)), -1.0, 1.0)
        out = self._oidn.denoise(color, albedo, normal, hdr=True, clean_aux=bool(self.p.clean_aux and albedo is not None),
                                 quality=self.p.quality)
        return np.asarray(out, dtype=np.float32)
