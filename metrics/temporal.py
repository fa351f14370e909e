"""Temporal metrics on display-encoded frames, streamed. Definitions: docs/METRICS.md."""
from __future__ import annotations

import numpy as np

from .image import psnr_from_mse
from .warp import Taps

# Peak of tPSNR: 1, as for frames (noisebase's tPSNR uses the frame PSNR on the differences),
# although a difference lies in [-1, 1].
TPSNR_PEAK = 1.0

# noisebase's RMAE: mean(|x - y| / (|y| + 0.01)) / 3 (scripts/nb_compute_metrics.py, `rmae`).
TRMAE_EPS = 0.01
TRMAE_DIVISOR = 3.0


def temporal_errors(out_enc, prev_out, ref_enc, prev_ref) -> tuple[float, float, float]:
    """(tPSNR, tMAE, tRMAE) of Δout = out_t - out_{t-1} against Δref = ref_t - ref_{t-1}, unwarped."""
    # Δout - Δref, formed in float64 so that equal differences cancel exactly.
    dref = ref_enc.astype(np.float64) - prev_ref
    e = (out_enc.astype(np.float64) - prev_out) - dref
    m = float(np.mean(e * e))
    trmae = float(np.mean(np.abs(e) / (np.abs(dref) + TRMAE_EPS))) / TRMAE_DIVISOR
    return psnr_from_mse(m, TPSNR_PEAK), float(np.mean(np.abs(e))), trmae


def warped_errors(out_enc, prev_out, ref_enc, prev_ref, taps: Taps, ref_noise=None, prev_ref_noise=None) -> dict:
    """Motion-compensated temporal metrics of one frame (docs/METRICS.md, "Motion-compensated").

    Δout = out_t - warp(out_{t-1}) and Δref = ref_t - warp(ref_{t-1}) on the pixels the warp
    keeps. ref_noise / prev_ref_noise: per-pixel variance of the reference's own noise in frames
    t and t-1 (`metrics.noise.noise_values`, as float32); without them `flicker_ref` is None. Every value is None
    when the warp keeps no pixel.
    """
    return warped_output(out_enc, prev_out, taps, warped_reference(ref_enc, prev_ref, taps, ref_noise, prev_ref_noise))


def warped_reference(ref_enc, prev_ref, taps: Taps, ref_noise=None, prev_ref_noise=None) -> dict:
    """The reference side of `warped_errors`, the same for every method: {"dref", "flicker_ref",
    "warp_valid"}, dref being Δref on the kept pixels (None when none is kept)."""
    ok = taps.valid
    r = {"dref": None, "flicker_ref": None, "warp_valid": float(np.mean(ok))}
    if not ok.any():
        return r
    dref = ref_enc.astype(np.float64)[ok] - taps.warp(prev_ref)[ok]
    r["dref"] = dref
    if ref_noise is not None and prev_ref_noise is not None:
        # E[Δref²] = (true change)² + var(ref_t) + var(warp(ref_{t-1})): the noise part is removed.
        noise = np.asarray(ref_noise, dtype=np.float64)[ok] + taps.warp_variance(prev_ref_noise)[ok]
        r["flicker_ref"] = float(np.sqrt(max(float(np.mean(dref * dref)) - float(np.mean(noise)), 0.0)))
    return r


def warped_output(out_enc, prev_out, taps: Taps, ref_side: dict) -> dict:
    """The output side of `warped_errors`, given the frame's `warped_reference`."""
    v = {"flicker": None, "flicker_ref": ref_side["flicker_ref"], "tpsnr_warped": None,
         "warp_valid": ref_side["warp_valid"]}
    dref = ref_side["dref"]
    if dref is None:
        return v
    ok = taps.valid
    dout = out_enc.astype(np.float64)[ok] - taps.warp(prev_out)[ok]
    v["flicker"] = float(np.sqrt(np.mean(dout * dout)))
    e = dout - dref
    v["tpsnr_warped"] = psnr_from_mse(float(np.mean(e * e)), TPSNR_PEAK)
    return v


def blockiness(out_enc, ref_enc, origin, block_size: int) -> float | None:
    """Gradient energy of the error image across a block grid's lines over that across the lines
    half a block away; 1 means no seams (docs/METRICS.md, "Block artifacts").

    origin: (x, y) of the grid's block corner (any one: lines repeat every block_size pixels).
    None when either set of lines misses the image or the half-offset lines carry no energy.
    """
    e = out_enc.astype(np.float64) - ref_enc.astype(np.float64)
    bs = int(block_size)
    h, w = e.shape[:2]
    ox, oy = int(origin[0]), int(origin[1])
    # Boundary x sits between columns x-1 and x (1 <= x <= w-1); energy per boundary.
    ex = ((e[:, 1:] - e[:, :-1]) ** 2).sum(axis=(0, 2)) if w > 1 else np.zeros(0)
    ey = ((e[1:] - e[:-1]) ** 2).sum(axis=(1, 2)) if h > 1 else np.zeros(0)
    bx, by = np.arange(1, w), np.arange(1, h)
    sums = []
    for shift in (0, bs // 2):
        gx = (bx - ox - shift) % bs == 0
        gy = (by - oy - shift) % bs == 0
        samples = int(gx.sum()) * h * e.shape[2] + int(gy.sum()) * w * e.shape[2]
        sums.append((float(ex[gx].sum() + ey[gy].sum()), samples))
    (on, n_on), (off, n_off) = sums
    if n_on == 0 or n_off == 0 or off <= 0.0:
        return None
    return (on / n_on) / (off / n_off)
