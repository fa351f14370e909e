"""metrics/flip.py against NVIDIA's own FLIP (flip_evaluator), the reference implementation.

Measured when written: every mean below agreed with the tool to the last bit (relative 0) and every
map to within 6e-8 (float32 rounding of a different exp/pow call order). The thresholds leave a
small margin over that: means 1e-6 relative, maps 1e-6 absolute.
"""
from __future__ import annotations

import flip_evaluator
import numpy as np
import pytest

from denoisebench.metrics import image as im

MEAN_REL = 1e-6
MAP_ABS = 1e-6


def tool(out, ref, hdr: bool, **params):
    p = {"ppd": im.FLIP_PPD, **params}
    if hdr:
        e, m, _ = flip_evaluator.evaluate(np.maximum(ref, 0), np.maximum(out, 0), "HDR", inputsRGB=False,
                                          applyMagma=False, computeMeanError=True, parameters={**p, "tonemapper": "aces"})
    else:
        e, m, _ = flip_evaluator.evaluate(np.clip(ref, 0, 1), np.clip(out, 0, 1), "LDR", inputsRGB=True,
                                          applyMagma=False, computeMeanError=True, parameters=p)
    return float(m), np.asarray(e, np.float32).reshape(out.shape[:2])


def scene(h: int, w: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A reference with smooth shading, hard edges and a few bright emitters, and a noisy estimate."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    ref = np.stack([0.3 + 0.2 * np.sin(xx / 7), 0.2 + 0.1 * np.cos(yy / 5), 0.1 + 0.05 * (xx > w / 2)], -1)
    ref = ref.astype(np.float32)
    ref[h // 4:h // 3, w // 5:w // 4] = 40.0  # an emitter well above 1
    ref[(xx.astype(int) % 13 == 0)] *= 0.1   # thin dark lines: edges for the feature filters
    out = ref * rng.lognormal(0.0, 0.6, ref.shape).astype(np.float32)
    return out, ref


@pytest.mark.parametrize("h,w,seed", [(61, 97, 0), (45, 130, 1), (3, 5, 2)])
def test_ldr_flip_agrees_with_the_tool(h, w, seed):
    out, ref = scene(h, w, seed)
    out_enc, ref_enc = (np.clip(x / (1 + x), 0, 1) ** (1 / 2.2) for x in (out, ref))
    m0, e0 = tool(out_enc, ref_enc, hdr=False)
    m1, e1 = im.flip_ldr(out_enc, ref_enc)
    assert abs(m1 - m0) <= MEAN_REL * m0
    assert np.abs(e1 - e0).max() <= MAP_ABS
    # The shared reference side gives the same answer as computing it in place.
    m2, e2 = im.flip_ldr(out_enc, ref_enc, im.flip_ldr_reference(ref_enc))
    assert m2 == m1 and np.array_equal(e2, e1)


@pytest.mark.parametrize("h,w,seed", [(61, 97, 3), (40, 71, 4)])
def test_hdr_flip_agrees_with_the_tool(h, w, seed):
    out, ref = scene(h, w, seed)
    m0, e0 = tool(out, ref, hdr=True)
    side = im.flip_hdr_reference(ref)
    assert len(side["exposures"]) > 2  # the emitter stretches the automatic range
    m1, e1 = im.flip_hdr(out, ref, side)
    assert abs(m1 - m0) <= MEAN_REL * m0
    assert np.abs(e1 - e0).max() <= MAP_ABS


def test_hdr_flip_edge_ranges_agree_with_the_tool():
    # More than half the reference black: the tool floors the median luminance at float32 epsilon.
    ref = np.zeros((40, 40, 3), np.float32)
    ref[:10] = 1.0
    out = ref.copy()
    out[5:15] += 0.3
    m0, e0 = tool(out, ref, hdr=True)
    m1, e1 = im.flip_hdr(out, ref)
    assert abs(m1 - m0) <= MEAN_REL * m0 and np.abs(e1 - e0).max() <= MAP_ABS
    # An all-black reference: the fixed single exposure the harness passes the tool too.
    black = np.zeros_like(ref)
    m0, e0 = tool(out, black, hdr=True, **im.hdr_flip_exposures(black))
    m1, e1 = im.flip_hdr(out, black)
    assert abs(m1 - m0) <= MEAN_REL * max(m0, 1e-12) and np.abs(e1 - e0).max() <= MAP_ABS


def test_the_mean_is_pooled_as_the_tool_pools_it():
    # A float32 running sum: over many pixels it differs from a float64 mean, and the tool's is kept.
    emap = np.full((700, 1300), 0.1, np.float32)
    from denoisebench.metrics.flip import tool_mean
    assert tool_mean(emap) != pytest.approx(0.1, rel=1e-7, abs=0)
    ref = np.random.default_rng(5).random((30, 30, 3), dtype=np.float32)
    out = np.clip(ref + 0.1, 0, 1)
    assert im.flip_ldr(out, ref)[0] == tool(out, ref, hdr=False)[0]
