"""Temporal metrics on display-encoded frames, streamed. Definitions: docs/METRICS.md."""
from __future__ import annotations

import numpy as np

from .image import psnr_from_mse

# Peak of tPSNR: 1, as for frames (noisebase's tPSNR uses the frame PSNR on the differences),
# although a difference lies in [-1, 1].
TPSNR_PEAK = 1.0


def temporal_errors(out_enc, prev_out, ref_enc, prev_ref) -> tuple[float, float]:
    """(tPSNR, tMAE) of Δout = out_t - out_{t-1} against Δref = ref_t - ref_{t-1}."""
    # Δout - Δref, formed in float64 so that equal differences cancel exactly.
    e = (out_enc.astype(np.float64) - prev_out) - (ref_enc.astype(np.float64) - prev_ref)
    m = float(np.mean(e * e))
    return psnr_from_mse(m, TPSNR_PEAK), float(np.mean(np.abs(e)))


class FlickerWindow:
    """Per-pixel temporal std over consecutive frames, in non-overlapping windows.

    Welford running mean/M2 per pixel, so a window costs four images of state, not
    `size` frames. Returns mean_px std(out) - mean_px std(ref) when a window completes.
    """

    def __init__(self, size: int):
        self.size = int(size)
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self._st = None  # [mean_out, m2_out, mean_ref, m2_ref], float32 (H, W, 3)

    def add(self, out_enc: np.ndarray, ref_enc: np.ndarray) -> float | None:
        if self._st is None:
            self._st = [np.zeros(out_enc.shape, np.float32) for _ in range(4)]
        self.n += 1
        for x, mean, m2 in ((out_enc, self._st[0], self._st[1]), (ref_enc, self._st[2], self._st[3])):
            d = x - mean
            mean += d / np.float32(self.n)
            m2 += d * (x - mean)
        if self.n < self.size:
            return None
        std_out = float(np.mean(np.sqrt(np.maximum(self._st[1], 0.0) / np.float32(self.n)), dtype=np.float64))
        std_ref = float(np.mean(np.sqrt(np.maximum(self._st[3], 0.0) / np.float32(self.n)), dtype=np.float64))
        self.n = 0
        for a in self._st:
            a.fill(0.0)
        return std_out - std_ref
