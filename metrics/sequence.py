"""Streaming metrics of one method on one scene: one frame in, one record out.

State kept between frames: the previous display-encoded output and reference, the previous
frame's G-buffer and camera (the temporal warp) and the previous reference noise map. Whole
sequences are never held. The per-frame image metrics (`frame_values`) need no state, so a
caller may compute them in worker processes while the next frame is denoised and pass them to
`add` (harness/methods.py).
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import partial

import numpy as np

from . import image as im
from .classes import SERIES as CLASS_SERIES
from . import table
from .classes import class_errors, class_map, summarize_classes
from .display import DisplayTransform
from denoisebench.core.errors import InputError
from .noise import corrected_psnr_noise, half_weight, noise_values
from .shared import Shared
from .stats import summarize
from .temporal import blockiness, temporal_errors, warped_output, warped_reference
from .timing import check_timing, summarize_timings
from .warp import NO_GEOMETRY, Geometry, Taps, Warper

IMAGE_METRICS = table.keys("image")
TEMPORAL_METRICS = table.keys("temporal")
BLOCK_METRICS = table.keys("block")
WARPED = ("flicker", "flicker_ref", "tpsnr_warped", "warp_valid")
NO_FRAME = "no G-buffer and camera were given with the frames, so they cannot be warped"
NO_HALVES = "the reference has no independent halves, so its own noise cannot be removed from its flicker"
NO_GRID = "no block grid was given"

FLIP_HDR_PIXELS = 640 * 360
"""HDR-FLIP (the slowest metric, several LDR-FLIPs per frame) runs on every k-th frame,
k = ceil(W*H / FLIP_HDR_PIXELS): every frame up to 640x360, every 4th at 1280x720;
its summary and CI are over those frames (docs/METRICS.md)."""


def flip_hdr_every(width: int, height: int) -> int:
    return max(1, math.ceil(int(width) * int(height) / FLIP_HDR_PIXELS))


@dataclass
class FrameValues:
    """The stateless per-frame image metrics of one output/reference pair (see frame_values)."""

    values: dict
    flip_map: np.ndarray | None
    flip_hdr_map: np.ndarray | None
    relmse_map: np.ndarray
    out_enc: np.ndarray
    ref_enc: np.ndarray
    noise: np.ndarray | None  # the reference's per-value noise variance, display-encoded (noise_values)
    sanitised: np.ndarray | None = None  # the output with its non-finite values set to 0, when it had any
    # ref_enc and noise left out (None) because they are in the shared store: add() loads them there
    # instead of receiving them from a worker process again.
    ref_shared: bool = False

    def drop_shared(self) -> "FrameValues":
        self.ref_enc = self.noise = None
        self.ref_shared = True
        return self


def frame_values(out_linear: np.ndarray, ref_linear: np.ndarray, transform: DisplayTransform, *,
                 flip: bool = True, flip_hdr: bool = True, ciede2000: bool = False, ref_halves=None,
                 half_spp: tuple[int, int] | None = None, what: str = "frame", shared: Shared | None = None,
                 index: int | None = None, scope: str = "") -> FrameValues:
    """Image metrics of one frame (IMAGE_METRICS; flip_hdr None when skipped on this frame).

    ref_halves: the reference's two independent half-means (linear), for psnr_corrected.
    shared, index, scope: where the reference side (`reference_side`) of frame `index` is shared.
    The output's outliers are counted as given; the metrics then see its non-finite values as 0."""
    ref = im.check_image(f"{what}: reference", ref_linear)
    counts = im.outliers(out_linear, ref)
    clean, changed = im.finite_or_zero(out_linear)
    out, ref = im.check_pair(clean, ref, what)
    out_enc = transform.encode(out, check=False)
    r = reference_side(ref, transform, ref_halves, half_spp, what, shared, index, scope)
    ref_enc, noise = r["ref_enc"], r["noise"]
    v: dict = {}
    v["psnr"] = im.psnr(out_enc, ref_enc)
    if noise is not None:
        c = corrected_psnr_noise(out_enc, ref_enc, noise)
        v["psnr_corrected"], v["psnr_corrected_bound"] = c["value"], c["bound"]
    if im.size_limit("ssim", out.shape):
        v["ssim"] = v["ssim_luma"] = None
    else:
        side = _shared(shared, "ssim" + scope, index, lambda: im.ssim_reference(ref_enc))
        v["ssim"], v["ssim_luma"] = im.ssim(out_enc, ref_enc, side), im.ssim_luma(out_enc, ref_enc, side)
    flip_map = flip_hdr_map = None
    if flip:
        side = _shared(shared, "flipldr" + scope, index, lambda: im.flip_ldr_reference(ref_enc))
        v["flip_ldr"], flip_map = im.flip_ldr(out_enc, ref_enc, side)
        if flip_hdr:
            side = _shared(shared, "fliphdr" + scope, index, lambda: im.flip_hdr_reference(ref))
            v["flip_hdr"], flip_hdr_map = im.flip_hdr(out, ref, side)
        else:
            v["flip_hdr"] = None
    rmap = im.relmse_map(out, ref)
    v["relmse"] = float(np.mean(rmap, dtype=np.float64))
    v["smape"] = im.smape(out, ref)
    if ciede2000:
        v["deltae2000"] = im.ciede2000(out_enc, ref_enc)
    v.update(counts)
    return FrameValues(v, flip_map, flip_hdr_map, rmap, out_enc, ref_enc, noise, out if changed else None)


def _shared(shared: Shared | None, kind: str, index: int | None, compute) -> dict:
    return compute() if shared is None or index is None else shared.get(kind, index, compute)


def reference_side(ref: np.ndarray, transform: DisplayTransform, ref_halves, half_spp, what: str,
                   shared: Shared | None = None, index: int | None = None, scope: str = "") -> dict:
    """{"ref_enc", "noise"}: the reference's display encoding and, with halves, the per-value noise
    of the encoded halves; the same for every method, so shared when `shared` is given."""
    def compute() -> dict:
        ref_enc = transform.encode(ref, check=False)
        noise = None
        if ref_halves is not None and all(h is not None for h in ref_halves):
            ha, hb = (transform.encode(h, f"{what}: reference half") for h in ref_halves)
            if ha.shape != ref_enc.shape or hb.shape != ref_enc.shape:
                raise InputError(f"{what}: reference halves {ha.shape}, {hb.shape} differ from the reference "
                                 f"{ref_enc.shape}")
            noise = noise_values(ha, hb, half_spp)
        return {"ref_enc": ref_enc, "noise": noise}

    return _shared(shared, "ref" + scope, index, compute)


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
    pos_limit: the warp's squared position limit; None derives it as the denoisers do.
    reference_noise_psnr: the reference's own noise ceiling, passed through to the result.
    ciede2000: also compute mean CIEDE2000 ΔE ("deltae2000"), ~1 s per 720p frame.
    flip: compute LDR- and HDR-FLIP (the slowest metrics); HDR-FLIP on frames whose index is a
    multiple of flip_hdr_every (None: `flip_hdr_every(W, H)` of the first frame).
    half_spp: sample counts of the reference's two halves (None: equal), for psnr_corrected.
    shared: a metrics.shared.Shared that every method of this scene is given, so that the
    reference side of each frame (encoding, noise, FLIP and SSIM sides, warp taps, warped reference) is
    computed once.
    """

    def __init__(self, transform: DisplayTransform | None = None, warmup: int = 5,
                 reference_noise_psnr: float | None = None, ciede2000: bool = False, flip: bool = True,
                 half_spp: tuple[int, int] | None = None, pos_limit: float | None = None,
                 flip_hdr_every: int | None = None, shared: Shared | None = None):
        self.transform = transform if transform is not None else DisplayTransform()
        if not isinstance(self.transform, DisplayTransform):
            raise InputError("SequenceMetrics needs a metrics.display.DisplayTransform")
        try:
            self.warmup = int(warmup)
        except (TypeError, ValueError):
            raise InputError(f"warm-up must be an integer, got {warmup!r}") from None
        if self.warmup < 0:
            raise InputError(f"warm-up must be >= 0 frames, got {self.warmup}")
        if reference_noise_psnr is not None:
            try:
                reference_noise_psnr = float(reference_noise_psnr)
            except (TypeError, ValueError):
                raise InputError(f"reference noise PSNR must be a number, got {reference_noise_psnr!r}") from None
        self.reference_noise_psnr = reference_noise_psnr
        self.ciede2000 = bool(ciede2000)
        self.flip = bool(flip)
        if flip_hdr_every is not None and not (isinstance(flip_hdr_every, int) and flip_hdr_every >= 1):
            raise InputError(f"flip_hdr_every must be a positive integer, got {flip_hdr_every!r}")
        self.flip_hdr_every = flip_hdr_every
        half_weight(half_spp)  # validates
        self.half_spp = None if half_spp is None else tuple(int(v) for v in half_spp)
        self.metrics = [m for m in IMAGE_METRICS if self.flip or not m.startswith("flip")]
        if self.ciede2000:
            self.metrics.append("deltae2000")
        self.metrics += list(TEMPORAL_METRICS) + list(BLOCK_METRICS)
        self._index: list[int] = []
        self._series: dict[str, list] = {}
        self._static: list = []
        self._origins: list = []
        self._block_size: int | None = None
        self._undefined: dict[str, set] = {}
        self._timings: list[dict] = []
        self._first_timed = None  # frame of the first timing (program build): summarised apart
        self._prev = None  # (index, out_enc, ref_enc, ref_noise, world_to_clip)
        self._shape = None
        self._warper = Warper(pos_limit)
        self.shared = shared
        # Entries are shared only between metrics that would compute the same values.
        self._scope = "-" + hashlib.sha1(repr((self.transform.describe(), self.half_spp, pos_limit,
                                               self._warper.normal_limit)).encode()).hexdigest()[:12]

    # ------------------------------------------------------------------
    def job(self, index: int, out_linear: np.ndarray, ref_linear: np.ndarray, ref_halves=None):
        """The stateless part of add() for this frame, as a picklable call returning FrameValues."""
        shape = np.shape(out_linear)
        if self.flip_hdr_every is None and len(shape) >= 2:
            self.flip_hdr_every = flip_hdr_every(shape[1], shape[0])
        every = self.flip_hdr_every or 1
        return partial(frame_values, out_linear, ref_linear, self.transform, flip=self.flip,
                       flip_hdr=int(index) % every == 0, ciede2000=self.ciede2000, ref_halves=ref_halves,
                       half_spp=self.half_spp, what=f"frame {int(index)}", shared=self.shared, index=int(index),
                       scope=self._scope)

    def needs_halves(self, index: int) -> bool:
        """Whether job() needs the reference halves of frame `index`: not once the shared
        reference side of that frame is stored (the halves feed nothing else)."""
        return self.shared is None or not self.shared.has("ref" + self._scope, index)

    def add(self, index: int, out_linear: np.ndarray, ref_linear: np.ndarray, timing: dict | None = None,
            static: bool | None = None, frame=None, ref_halves=None, block_grid=None,
            computed: FrameValues | None = None) -> FrameRecord:
        index = int(index)
        what = f"frame {index}"
        if self._index and index <= self._index[-1]:
            raise InputError(f"{what}: frames must come in increasing order (last was {self._index[-1]})")
        out, ref = im.check_pair(im.finite_or_zero(out_linear)[0], ref_linear, what)
        if self._shape is not None and out.shape != self._shape:
            raise InputError(f"{what}: shape {out.shape} differs from earlier frames {self._shape}")
        t = check_timing(timing) if timing is not None else None
        # `computed`: this frame's job() result from elsewhere (e.g. a worker process).
        fv = computed if computed is not None else self.job(index, out_linear, ref, ref_halves)()
        self._shape = out.shape
        v = dict(fv.values)
        flip_map, flip_hdr_map, rmap, out_enc, ref_enc = fv.flip_map, fv.flip_hdr_map, fv.relmse_map, fv.out_enc, \
            fv.ref_enc
        ref_noise = fv.noise
        if fv.ref_shared:
            r = reference_side(ref, self.transform, ref_halves, self.half_spp, what, self.shared, index, self._scope)
            ref_enc, ref_noise = r["ref_enc"], r["noise"]
        for name in ("ssim", "ssim_luma"):
            why = im.size_limit(name, out.shape)
            if why:
                self._undefined.setdefault(name, set()).add(why)  # shown as "–" with the reason

        geo = None
        if frame is None:
            self._undefined.setdefault("warp", set()).add(NO_FRAME)
        else:
            geo = Geometry.of(frame, out.shape[:2], what)
            if geo is None:
                self._undefined.setdefault("warp", set()).add(NO_GEOMETRY)
        noise = None
        if ref_noise is None:
            self._undefined.setdefault("flicker_ref", set()).add(NO_HALVES)
        else:
            noise = np.asarray(ref_noise).astype(np.float32)  # the warp's input, float32 as before

        # Temporal differences need the immediately preceding frame.
        consecutive = self._prev is not None and self._prev[0] == index - 1
        prev_geo = self._warper.advance(geo) if geo is not None else None
        if geo is None:
            self._warper.reset()
        v["tpsnr"] = v["tmae"] = v["trmae"] = None
        for k in WARPED:
            v[k] = None
        history = None  # where the warp found a valid history (none: every hit is disoccluded)
        if consecutive:
            prev_out, prev_ref, prev_noise = self._prev[1], self._prev[2], self._prev[3]
            v["tpsnr"], v["tmae"], v["trmae"] = temporal_errors(out_enc, prev_out, ref_enc, prev_ref)
            if prev_geo is not None:
                def warp_side() -> dict:
                    taps = self._warper.taps(geo, prev_geo)
                    return {**taps.pack(), **warped_reference(ref_enc, prev_ref, taps, noise, prev_noise)}

                # Keyed by frame: only consecutive frames are warped, so the pair is (index - 1, index).
                w = self.shared.get("warp" + self._scope, index, warp_side) if self.shared is not None else warp_side()
                taps = Taps.unpack(w)
                history = taps.valid
                v.update(warped_output(out_enc, prev_out, taps, w))
        if geo is not None:
            v.update(class_errors(out_enc, ref_enc, self._classes(index, frame, geo, history)))
        else:
            self._undefined.setdefault("classes", set()).add(NO_FRAME if frame is None else NO_GEOMETRY)
        if static is None and geo is not None and consecutive and self._prev[4] is not None:
            static = bool(np.array_equal(self._prev[4], geo.world_to_clip))

        origin = None
        if block_grid is None:
            v["blockiness"] = None
            self._undefined.setdefault("blockiness", set()).add(NO_GRID)
        else:
            try:
                ox, oy, bs = (int(x) for x in block_grid)
            except (TypeError, ValueError):
                raise InputError(f"{what}: block_grid must be (x, y, block_size), got {block_grid!r}") from None
            if bs < 2:
                raise InputError(f"{what}: block size must be >= 2 pixels, got {bs}")
            self._block_size = bs
            origin = [ox, oy]
            v["blockiness"] = blockiness(out_enc, ref_enc, (ox, oy), bs)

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
        self._prev = (index, out_enc, ref_enc, noise, None if geo is None else geo.world_to_clip)
        self._static.append(None if static is None else bool(static))
        self._origins.append(origin)
        self._record(index, v)
        return FrameRecord(index, v, flip_map, flip_hdr_map, rmap, out_enc, ref_enc)

    def _classes(self, index: int, frame, geo: Geometry, history) -> np.ndarray:
        """The frame's pixel classes (metrics/classes.py), shared by every method of the scene."""
        def compute() -> dict:
            def buf(name):
                a = getattr(frame, name, None)
                return None if a is None else np.nan_to_num(np.asarray(a, np.float32), nan=0.0, posinf=0.0,
                                                            neginf=0.0)
            albedo = buf("albedo")
            if albedo is None:
                albedo = np.ones(geo.depth.shape + (3,), np.float32)
            return {"labels": class_map(geo.normal, geo.depth, albedo, buf("emission"), history)}

        if self.shared is None:
            return compute()["labels"]
        return self.shared.get("classes" + self._scope, index, compute)["labels"]

    def _record(self, index: int, values: dict) -> None:
        n = len(self._index)
        self._index.append(index)
        for k, x in values.items():
            s = self._series.setdefault(k, [None] * n)
            s.append(None if x is None else float(x))
        for s in self._series.values():
            if len(s) < n + 1:
                s.append(None)

    def undefined(self) -> dict:
        """metric -> why it is undefined on every frame of this sequence (only such metrics)."""
        out = {}
        for m in WARPED:
            defined = any(x is not None for x in self._series.get(m, []))
            reasons = self._undefined.get("warp", set()) | (self._undefined.get(m, set()) if m == "flicker_ref" else set())
            if not defined and reasons:
                out[m] = "; ".join(sorted(reasons))
        for m in ("blockiness", "ssim", "ssim_luma"):
            if not any(x is not None for x in self._series.get(m, [])) and m in self._undefined:
                out[m] = "; ".join(sorted(self._undefined[m]))
        if "classes" in self._undefined and CLASS_SERIES[0] not in self._series:
            out["classes"] = "; ".join(sorted(self._undefined["classes"]))
        return out

    # ------------------------------------------------------------------
    def result(self) -> dict:
        keep = [i >= self.warmup for i in self._index]
        names = [m for m in self.metrics if m in self._series] + sorted(k for k in self._series if k not in self.metrics)
        frames = {k: list(self._series[k]) for k in names}
        keep_t = [ok and i != self._first_timed for i, ok in zip(self._index, keep)]
        summary = {k: summarize([x for x, ok in zip(frames[k], keep_t if k.startswith("time_ms") else keep) if ok])
                   for k in names if k not in CLASS_SERIES}
        if "psnr_corrected" in frames:
            summary["psnr_corrected"] = _corrected_summary(
                [(x, lb) for x, lb, ok in zip(frames["psnr_corrected"], frames["psnr_corrected_bound"], keep) if ok])
        return {
            "index": list(self._index),
            "summary": summary,
            "frames": frames,
            "timing": summarize_timings(self._timings),
            "warmup": self.warmup,
            "flip_hdr_every": self.flip_hdr_every if self.flip else None,
            "static": list(self._static),
            "undefined": self.undefined(),
            "block_grid": None if self._block_size is None else
            {"block_size": self._block_size, "origins": list(self._origins)},
            "display": self.transform.describe(),
            "reference_noise_psnr": self.reference_noise_psnr,
            "classes": summarize_classes(frames, keep),
            "outlier_frames": sum(1 for x in frames.get("outliers", []) if x),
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
