"""Light-path inputs shared by the temporal denoisers (kernels: stages.cl's ingest and resolve).

Four ways to feed a filter from a frame (docs/SVGF.md, "Light paths"):

* one chain on colour / A (no optional channels);
* one chain on (colour - emission) / A, emission added back after remodulation
  (Falcor's SVGFReproject / SVGFFinalModulate);
* two chains, direct / A and indirect / A, remodulated separately and summed
  with the emission (Schied et al. 2017, Sec. 3);
* two chains, (colour - indirect) / A and indirect / A: the split with the
  emission filtered in the direct chain.

A is the shared albedo term (common.h DB_DEMOD_TERMS), so with one chain and no
emission the output is exactly `Temporal.resolve`'s plain remodulation. The
chains are demodulated in the shared ingest pass and summed in the resolve pass.

Emission at the pass boundary is the harness's convention for every method
(`EMISSION`, docs/ARCHITECTURE.md "Emission"): directly visible emitters are
exact in the 1-spp input, so no filter is given them to blur.
"""
from __future__ import annotations

import numpy as np

from .base import Param
from .stages import LIGHT_CHANNELS, SPLIT_MODES

EMISSION_SOURCE = ("the harness's convention for every method (Falcor's SVGFReproject subtracts the emission, "
                   "SVGFFinalModulate adds it back); false is the published filters' own behaviour")


def emission_param(**kw) -> Param:
    """The `emission` parameter every method on the shared stages declares, with this one default."""
    return Param("emission", True, "take the emission out before demodulating and add it back after "
                 "remodulating, unfiltered (needs the emission channel); false filters it with the rest",
                 source=EMISSION_SOURCE, **kw)


def light_mode(split: bool, emission: bool) -> str:
    """The `Temporal.load(light=...)` mode of a filter with these switches."""
    if split:
        return "split" if emission else "split_filtered"
    return "emission" if emission else "colour"


def light_needs(split: bool, emission: bool) -> tuple[str, ...]:
    """The optional frame channels a filter with these switches reads."""
    return LIGHT_CHANNELS[light_mode(split, emission)]


class LightInputs:
    """A filter's light paths on the shared stages: `load` demodulates (and accumulates) the
    chains, `chains` are their inputs, `resolve` sums the filtered chains for the output."""

    def __init__(self, temporal, *, split: bool, emission: bool):
        self.t = temporal
        self.mode = light_mode(split, emission)
        self.split = self.mode in SPLIT_MODES
        self.emission = "emission" in LIGHT_CHANNELS[self.mode]
        self.count = 2 if self.split else 1

    @property
    def needs(self) -> tuple[str, ...]:
        return LIGHT_CHANNELS[self.mode]

    @property
    def chains(self) -> list:
        """Each chain's demodulated input (3 planes), valid after a load without histories."""
        return self.t.chains

    def load(self, frame, hists=None, alpha_min: float = 0.0) -> None:
        """`Temporal.load` with these light paths; hists: one History per chain to accumulate into."""
        self.t.load(frame, hists, alpha_min, light=self.mode)

    def resolve(self, results: list, hist=None, alpha_min: float = 0.0, *, taa: bool) -> np.ndarray:
        """The output: emission + the sum of the remodulated chain results, then TAA and the download.
        hist: a History the (single) chain result is first accumulated into, as `Temporal.resolve`."""
        if len(results) != self.count:
            raise ValueError(f"{len(results)} chain results for {self.count} chains")
        return self.t.resolve(results[0], hist, alpha_min, src1=results[1] if self.count == 2 else None,
                              emission=self.emission, taa=taa)
