"""Streaming metrics of one method on one scene: one frame in, one record out.

State kept between frames: the previous display-encoded output and reference (temporal
differences) and four running images of the flicker window. Whole sequences are never held.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import image as im
from .display import DisplayTransform
from .errors import InputError
from .noise import corrected_psnr, half_weight
from .stats import summarize
from .temporal import FlickerWindow, temporal_errors
from .timing import check_timing, summarize_timings

IMAGE_METRICS = ("psnr", "psnr_corrected", "ssim", "ssim_luma", "flip_ldr", "flip_hdr", "relmse", "smape")
TEMPORAL_METRICS = ("tpsnr", "tmae", "flicker")


@dataclass
class FrameRecord:
    index: int
    values: dict  # metric -> float, or None where undefined for this frame
    flip_map: np.ndarray | None = None  # HxW LDR-FLIP error
    flip_hdr_map: np.ndarray | None = None  # HxW HDR-FLIP error
    relmse_map: np.ndarray | None = None  # HxW relative squared error, mean over RGB
    out_display: np.ndarray | None = None  # HxWx3 display-encoded output, read-only
    ref_display: np.ndarray | None = None  # HxWx3 display-encoded reference, read-only


class SequenceMetrics:
    """Feed frames in increasing index order with add(); result() gives summaries and series.

    warmup: frames with index < warmup are kept in the series but left out of the summary.
    flicker_window: frames per (non-overlapping) flicker window.
    reference_noise_psnr: the reference's own noise ceiling, passed through to the result.
    ciede2000: also compute mean CIEDE2000 ΔE ("deltae2000"), ~1 s per 720p frame.
    flip: compute LDR- and HDR-FLIP (the slowest metrics).
    half_spp: sample counts of the reference's two halves (None: equal), for psnr_corrected.
    """

    def __init__(self, transform: DisplayTransform | None = None, warmup: int = 5, flicker_window: int = 8,
                 reference_noise_psnr: float | None = None, ciede2000: bool = False, flip: bool = True,
                 half_spp: tuple[int, int] | None = None):
        self.transform = transform if transform is not None else DisplayTransform()
        if not isinstance(self.transform, DisplayTransform):
            raise InputError("SequenceMetrics needs a metrics.display.DisplayTransform")
        try:
            self.warmup = int(warmup)
            self.flicker_window = int(flicker_window)
        except (TypeError, ValueError):
            raise InputError(f"warm-up and flicker window must be integers, got {warmup!r}, {flicker_window!r}") from None
        if self.warmup < 0:
            raise InputError(f"warm-up must be >= 0 frames, got {self.warmup}")
        if self.flicker_window < 2:
            raise InputError(f"flicker window must be >= 2 frames, got {self.flicker_window}")
        if reference_noise_psnr is not None:
            try:
                reference_noise_psnr = float(reference_noise_psnr)
            except (TypeError, ValueError):
                raise InputError(f"reference noise PSNR must be a number, got {reference_noise_psnr!r}") from None
        self.reference_noise_psnr = reference_noise_psnr
        self.ciede2000 = bool(ciede2000)
        self.flip = bool(flip)
        half_weight(half_spp)  # validates
        self.half_spp = None if half_spp is None else tuple(int(v) for v in half_spp)
        self.metrics = [m for m in IMAGE_METRICS if self.flip or not m.startswith("flip")]
        if self.ciede2000:
            self.metrics.append("deltae2000")
        self.metrics += list(TEMPORAL_METRICS)
        self._index: list[int] = []
        self._series: dict[str, list] = {}
        self._timings: list[dict] = []
        self._first_timed = None  # frame of the first timing (program build): summarised apart
        self._prev = None  # (index, out_enc, ref_enc)
        self._shape = None
        self._flicker = FlickerWindow(self.flicker_window)

    # ------------------------------------------------------------------
    def add(self, index: int, out_linear: np.ndarray, ref_linear: np.ndarray, timing: dict | None = None,
            static: bool | None = None, ref_halves=None) -> FrameRecord:
        """Metrics of one frame. `static` False (camera moved since the previous frame) restarts
        the flicker window; None counts the frame as part of a static segment. `ref_halves`:
        the reference's two independent half-means (linear), for psnr_corrected."""
        index = int(index)
        what = f"frame {index}"
        if self._index and index <= self._index[-1]:
            raise InputError(f"{what}: frames must come in increasing order (last was {self._index[-1]})")
        out, ref = im.check_pair(out_linear, ref_linear, what)
        if self._shape is not None and out.shape != self._shape:
            raise InputError(f"{what}: shape {out.shape} differs from earlier frames {self._shape}")
        t = check_timing(timing) if timing is not None else None
        self._shape = out.shape

        out_enc = self.transform.encode(out, check=False)
        ref_enc = self.transform.encode(ref, check=False)
        v: dict = {}
        v["psnr"] = im.psnr(out_enc, ref_enc)
        if ref_halves is not None:
            ha, hb = (self.transform.encode(h, f"{what}: reference half") for h in ref_halves)
            if ha.shape != ref_enc.shape or hb.shape != ref_enc.shape:
                raise InputError(f"{what}: reference halves {ha.shape}, {hb.shape} differ from the reference {ref_enc.shape}")
            c = corrected_psnr(out_enc, ref_enc, ha, hb, self.half_spp)
            v["psnr_corrected"], v["psnr_corrected_bound"] = c["value"], c["bound"]
        v["ssim"] = im.ssim(out_enc, ref_enc)
        v["ssim_luma"] = im.ssim_luma(out_enc, ref_enc)
        flip_map = flip_hdr_map = None
        if self.flip:
            v["flip_ldr"], flip_map = im.flip_ldr(out_enc, ref_enc)
            v["flip_hdr"], flip_hdr_map = im.flip_hdr(out, ref)
        rmap = im.relmse_map(out, ref)
        v["relmse"] = float(np.mean(rmap, dtype=np.float64))
        v["smape"] = im.smape(out, ref)
        if self.ciede2000:
            v["deltae2000"] = im.ciede2000(out_enc, ref_enc)

        # Temporal differences need the immediately preceding frame.
        consecutive = self._prev is not None and self._prev[0] == index - 1
        if consecutive:
            v["tpsnr"], v["tmae"] = temporal_errors(out_enc, self._prev[1], ref_enc, self._prev[2])
        else:
            v["tpsnr"] = v["tmae"] = None
        # Windows never straddle a gap, a camera move or the end of the warm-up.
        if not consecutive or static is False or index == self.warmup:
            self._flicker.reset()
        v["flicker"] = None if static is False else self._flicker.add(out_enc, ref_enc)

        if t is not None:
            v["time_ms"] = t["device_ms"]
            for name, ms in t["stages"].items():
                v[f"time_ms_{name}"] = ms
            v["time_ms_upload"] = t["upload_ms"]
            v["time_ms_download"] = t["download_ms"]
            v["time_ms_host"] = t["host_ms"]
            if not self._timings:
                self._first_timed = index
            self._timings.append(t)

        out_enc.flags.writeable = False
        ref_enc.flags.writeable = False
        self._prev = (index, out_enc, ref_enc)
        self._record(index, v)
        return FrameRecord(index, v, flip_map, flip_hdr_map, rmap, out_enc, ref_enc)

    def _record(self, index: int, values: dict) -> None:
        n = len(self._index)
        self._index.append(index)
        for k, x in values.items():
            s = self._series.setdefault(k, [None] * n)
            s.append(None if x is None else float(x))
        for s in self._series.values():
            if len(s) < n + 1:
                s.append(None)

    # ------------------------------------------------------------------
    def result(self) -> dict:
        keep = [i >= self.warmup for i in self._index]
        names = [m for m in self.metrics if m in self._series] + sorted(k for k in self._series if k not in self.metrics)
        frames = {k: list(self._series[k]) for k in names}
        keep_t = [ok and i != self._first_timed for i, ok in zip(self._index, keep)]
        summary = {k: summarize([x for x, ok in zip(frames[k], keep_t if k.startswith("time_ms") else keep) if ok])
                   for k in names}
        if "psnr_corrected" in frames:
            summary["psnr_corrected"] = _corrected_summary(
                [(x, lb) for x, lb, ok in zip(frames["psnr_corrected"], frames["psnr_corrected_bound"], keep) if ok])
        return {
            "index": list(self._index),
            "summary": summary,
            "frames": frames,
            "timing": summarize_timings(self._timings),
            "warmup": self.warmup,
            "flicker_window": self.flicker_window,
            "display": self.transform.describe(),
            "reference_noise_psnr": self.reference_noise_psnr,
        }


def _corrected_summary(pairs: list) -> dict:
    """psnr_corrected over frames: a mean with its CI when every frame has a value; when any frame
    is reference-limited, only a bound (the mean of per-frame values and lower bounds) and no mean."""
    limited = sum(1 for x, _ in pairs if x is None)
    if not limited:
        return {**summarize([x for x, _ in pairs]), "limited": 0, "bound": None}
    lows = [x if x is not None else lb for x, lb in pairs]
    return {"mean": None, "ci_low": None, "ci_high": None, "n": len(pairs) - limited, "limited": limited,
            "bound": float(np.mean(lows))}
