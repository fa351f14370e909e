"""Light-path inputs shared by the temporal denoisers (kernels in kernels/light.cl).

Three ways to feed a filter from a frame (docs/SVGF.md, "Light paths"):

* one chain on colour / A (no optional channels: the shared `Temporal.illum`);
* one chain on (colour - emission) / A, emission added back after remodulation
  (Falcor's SVGFReproject / SVGFFinalModulate);
* two chains, direct / A and indirect / A, remodulated separately and summed
  with the emission (Schied et al. 2017, Sec. 3).

A is the shared albedo term (common.h DB_DEMOD_TERMS), so with one chain and no
emission the output is exactly `Temporal.remodulate`'s.
"""
from __future__ import annotations

import numpy as np

from .errors import InputError


def light_needs(split: bool, emission: bool) -> tuple[str, ...]:
    """The optional frame channels a filter with these switches reads."""
    if split:
        return ("emission", "direct", "indirect")
    return ("emission",) if emission else ()


class LightInputs:
    """The demodulated input of each chain (`chains`), and `combine` for the output.

    Call `load(frame)` after `Temporal.load(frame)` (it reads the sanitised albedo);
    `chains[c]` is then chain c's 3-plane demodulated input.
    """

    def __init__(self, rt, temporal, *, split: bool, emission: bool):
        self.rt, self.t = rt, temporal
        self.split, self.emission = bool(split), bool(emission) or bool(split)
        self.count = 2 if self.split else 1
        n = temporal.n
        self._k = {k: rt.kernel("light", k) for k in ("light_demodulate", "light_combine")}
        self._raw = {}
        if self.emission:
            self._raw["emission"] = rt.floats(3 * n)
        if self.split:
            self._raw["direct"] = rt.floats(3 * n)
            self._raw["indirect"] = rt.floats(3 * n)
            self.chains = [rt.zeros(3 * n), rt.zeros(3 * n)]
        elif self.emission:
            self.chains = [rt.zeros(3 * n)]
        else:
            self.chains = [temporal.illum]

    @property
    def needs(self) -> tuple[str, ...]:
        return light_needs(self.split, self.emission)

    def _launch(self, stage, kernel, *args):
        t = self.t
        return self.rt.run(stage, self._k[kernel], t._sgsize, t._slsize, np.int32(t.width), np.int32(t.height),
                           np.int32(t._seg), np.float32(t.demod_eps), *args)

    def load(self, frame, stage: str = "light") -> None:
        t = self.t
        shape = (t.height, t.width, 3)
        for key, buf in self._raw.items():
            a = getattr(frame, key, None)
            if a is None:
                raise InputError(f"frame {frame.index}: no {key} channel (the sequence lacks it)")
            a = np.asarray(a, dtype=np.float32)
            if a.shape != shape:
                raise InputError(f"frame {frame.index}: {key} has shape {a.shape}, expected {shape}")
            self.rt.upload(buf, a)
        if self.split:
            for key, dst in zip(("direct", "indirect"), self.chains):
                self._launch(stage, "light_demodulate", np.int32(0), self._raw[key], self._raw[key], t.albedo, dst)
        elif self.emission:
            color = t._in["color"]  # the raw colour Temporal.load uploaded
            self._launch(stage, "light_demodulate", np.int32(1), color, self._raw["emission"], t.albedo,
                         self.chains[0])

    def combine(self, results: list, dst, stage: str = "remodulate") -> None:
        """dst = emission + sum of the remodulated chain results (3-plane demodulated buffers each)."""
        if len(results) != self.count:
            raise ValueError(f"{len(results)} chain results for {self.count} chains")
        if not self.emission:
            self.t.remodulate(results[0], dst, stage)
            return
        c1 = results[1] if self.count == 2 else results[0]
        self._launch(stage, "light_combine", np.int32(self.count), np.int32(1), results[0], c1,
                     self._raw["emission"], self.t.albedo, dst)
