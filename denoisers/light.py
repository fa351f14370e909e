"""Light-path inputs shared by the temporal denoisers (kernels: stages.cl's ingest and resolve).

Three ways to feed a filter from a frame (docs/SVGF.md, "Light paths"):

* one chain on colour / A (no optional channels);
* one chain on (colour - emission) / A, emission added back after remodulation
  (Falcor's SVGFReproject / SVGFFinalModulate);
* two chains, direct / A and indirect / A, remodulated separately and summed
  with the emission (Schied et al. 2017, Sec. 3).

A is the shared albedo term (common.h DB_DEMOD_TERMS), so with one chain and no
emission the output is exactly `Temporal.resolve`'s plain remodulation. The
chains are demodulated in the shared ingest pass and summed in the resolve pass.
"""
from __future__ import annotations

import numpy as np

from .stages import LIGHT_CHANNELS


def light_mode(split: bool, emission: bool) -> str:
    """The `Temporal.load(light=...)` mode of a filter with these switches."""
    return "split" if split else "emission" if emission else "colour"


def light_needs(split: bool, emission: bool) -> tuple[str, ...]:
    """The optional frame channels a filter with these switches reads."""
    return LIGHT_CHANNELS[light_mode(split, emission)]


class LightInputs:
    """A filter's light paths on the shared stages: `load` demodulates (and accumulates) the
    chains, `chains` are their inputs, `resolve` sums the filtered chains for the output."""

    def __init__(self, temporal, *, split: bool, emission: bool):
        self.t = temporal
        self.mode = light_mode(split, emission)
        self.split, self.emission = self.mode == "split", self.mode != "colour"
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

    def resolve(self, results: list, *, taa: bool) -> np.ndarray:
        """The output: emission + the sum of the remodulated chain results, then TAA and the download."""
        if len(results) != self.count:
            raise ValueError(f"{len(results)} chain results for {self.count} chains")
        return self.t.resolve(results[0], src1=results[1] if self.count == 2 else None, emission=self.emission,
                              taa=taa)
