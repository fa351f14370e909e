"""Baselines every denoiser is compared with: the noisy input and temporal accumulation alone."""
from __future__ import annotations

import numpy as np

from .base import Denoiser, Param
from denoisebench.core.conventions import DEMOD_EPS

from .stages import TEMPORAL_PARAMS, History, Temporal, temporal_for


class Noisy(Denoiser):
    """The 1-spp input, sanitised (NaN/Inf and negative values -> 0) and otherwise unchanged."""

    name = "noisy"
    baseline = True
    summary = "the 1-spp input unchanged (non-finite and negative values set to 0): the floor to beat"
    params = ()

    def __init__(self, runtime, width, height, **params):
        super().__init__(runtime, width, height, **params)
        self.temporal = self.keep(Temporal(runtime, width, height))

    def _process(self, frame) -> np.ndarray:
        t = self.temporal
        t.load(frame, reproject=False, color=True, demodulate=False)
        return t.download_rgb(t.color)


class Accumulate(Denoiser):
    """Reprojected temporal accumulation of the demodulated colour, remodulated; no spatial filter.

    Shows what a spatial filter adds beyond temporal reuse. TAA is off by
    default because it is itself temporal reuse (with a neighbourhood clamp);
    `taa=true` gives the variant that matches the BMFR/SVGF output stage.
    It has no `emission` switch: with no spatial filter there is nothing to keep
    the emission out of, and its accumulation is what anti-aliases emitter edges
    (docs/ARCHITECTURE.md, "Emission").
    """

    name = "accumulate"
    baseline = True
    summary = "reprojected temporal accumulation only (alpha_min 0.2, remodulated): what temporal reuse alone gives"
    citation = "Koskela et al. 2019, Blockwise Multi-Order Feature Regression (temporal accumulation stage)"
    params = (
        *TEMPORAL_PARAMS,
        Param("demod_eps", DEMOD_EPS, "smallest albedo divided by in demodulation",
              source="Falcor SVGF", minimum=1e-8, maximum=1.0),
        Param("taa", False, "apply TAA (YCoCg 3x3 clamp, weight 0.2) after accumulation"),
    )

    def __init__(self, runtime, width, height, **params):
        super().__init__(runtime, width, height, **params)
        p = self.p
        self.temporal = self.keep(temporal_for(runtime, width, height, p, demod_eps=p.demod_eps))
        self.hist = self.keep(History(runtime, width, height))

    def _process(self, frame) -> np.ndarray:
        t = self.temporal
        t.load(frame, self.hist, self.p.alpha_min)
        return t.resolve(self.hist.out, taa=self.p.taa)
