"""Per-frame image metrics. Formulas and citations: docs/METRICS.md."""
from __future__ import annotations

import math

import numpy as np

from .display import _colour, check_image
from .flip import Flip
from denoisebench.core.errors import InputError

# PSNR of identical images is infinite; an MSE floor of 1e-10 caps it at 100 dB, far above
# any real difference (float32 rounding of [0, 1] values alone is ~1e-15 MSE, 8-bit quantisation ~59 dB).
PSNR_CAP_DB = 100.0
_MSE_FLOOR = 10.0 ** (-PSNR_CAP_DB / 10.0)

# Stabilisers of the relative errors on linear radiance.
RELMSE_EPS = 0.01
SMAPE_EPS = 0.01

# Rec. 709 / sRGB primaries' luminance weights, applied here to the encoded values (luma Y').
LUMA_WEIGHTS = (0.2126, 0.7152, 0.0722)

# Wang et al. 2004: 11x11 Gaussian window, sigma 1.5, population covariances, K1 = 0.01, K2 = 0.03.
SSIM_KW = dict(gaussian_weights=True, sigma=1.5, use_sample_covariance=False, K1=0.01, K2=0.03)

# FLIP viewing condition: the tool's default, 0.7 m from a 0.7 m wide 3840-pixel display (~67 ppd).
FLIP_PPD = 0.7 * 3840 / 0.7 * math.pi / 180


OUTLIER_FACTOR = 10.0
"""A value above OUTLIER_FACTOR times the reference frame's maximum counts as an outlier."""
OUTLIER_KINDS = ("nonfinite", "negative", "over")


def outliers(out: np.ndarray, ref: np.ndarray) -> dict:
    """Pixels of a method's raw output (before sanitising) that are non-finite, negative, or above
    OUTLIER_FACTOR times the reference frame's largest value, per kind and in all ("outliers"); a
    pixel counts once per kind and once in all, whichever of its channels is off."""
    out = np.asarray(out)
    finite = np.isfinite(out)
    with np.errstate(invalid="ignore"):
        kinds = {"nonfinite": ~finite.all(axis=-1), "negative": (finite & (out < 0)).any(axis=-1),
                 "over": (finite & (out > OUTLIER_FACTOR * float(np.max(ref)))).any(axis=-1)}
    v = {f"outliers_{k}": int(m.sum()) for k, m in kinds.items()}
    v["outliers"] = int((kinds["nonfinite"] | kinds["negative"] | kinds["over"]).sum())
    return v


def finite_or_zero(img: np.ndarray) -> tuple[np.ndarray, bool]:
    """(img as float32 with non-finite values set to 0, whether any were); no copy when none were."""
    img = np.asarray(img, dtype=np.float32)
    finite = np.isfinite(img)
    if finite.all():
        return img, False
    return np.where(finite, img, np.float32(0)), True


def check_pair(out: np.ndarray, ref: np.ndarray, what: str = "frame") -> tuple[np.ndarray, np.ndarray]:
    out = check_image(f"{what}: output", out)
    ref = check_image(f"{what}: reference", ref)
    if out.shape != ref.shape:
        raise InputError(f"{what}: output shape {out.shape} differs from reference shape {ref.shape}")
    return out, ref


def mse(a: np.ndarray, b: np.ndarray) -> float:
    d = a.astype(np.float64) - b
    return float(np.mean(d * d))


def psnr_from_mse(m: float, peak: float = 1.0) -> float:
    return float(10.0 * math.log10(peak * peak / max(m, _MSE_FLOOR * peak * peak)))


def psnr(out_enc: np.ndarray, ref_enc: np.ndarray) -> float:
    """PSNR in dB of display-encoded images in [0, 1] (peak 1), capped at PSNR_CAP_DB."""
    return psnr_from_mse(mse(out_enc, ref_enc))


def luma(enc: np.ndarray) -> np.ndarray:
    r, g, b = LUMA_WEIGHTS
    return (np.float32(r) * enc[..., 0] + np.float32(g) * enc[..., 1] + np.float32(b) * enc[..., 2]).astype(np.float32)


SSIM_MIN_SIDE = 11  # the 11x11 Gaussian window (truncate 3.5 sigma) needs this many pixels per side


def size_limit(metric: str, shape) -> str | None:
    """Why `metric` cannot be computed on images of `shape` (H, W, ...), or None when it can."""
    if metric in ("ssim", "ssim_luma") and min(shape[0], shape[1]) < SSIM_MIN_SIDE:
        return (f"SSIM's {SSIM_MIN_SIDE}x{SSIM_MIN_SIDE} Gaussian window needs images of at least "
                f"{SSIM_MIN_SIDE}x{SSIM_MIN_SIDE} pixels; these are {shape[1]}x{shape[0]}")
    return None


def _ssim_ok(shape) -> None:
    why = size_limit("ssim", shape)
    if why:
        raise InputError(why)


def _gauss(img: np.ndarray) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    # skimage's structural_similarity filters with exactly this (float32 in, float32 out).
    return gaussian_filter(img, SSIM_KW["sigma"], mode="reflect", truncate=3.5)


def _ssim_ref_planes(ref: np.ndarray) -> dict:
    ref = np.asarray(ref, np.float32)
    return {"u": _gauss(ref), "uu": _gauss(ref * ref)}


def ssim_reference(ref_enc: np.ndarray) -> dict:
    """SSIM's reference side (its window means of y and y^2, per RGB channel and of the luma):
    the same for every method, so shared between them."""
    _ssim_ok(ref_enc.shape)
    ref_enc = np.asarray(ref_enc, np.float32)
    planes = [_ssim_ref_planes(ref_enc[..., c]) for c in range(3)]
    lum = _ssim_ref_planes(luma(ref_enc))
    return {"u": np.stack([p["u"] for p in planes]), "uu": np.stack([p["uu"] for p in planes]),
            "luma_u": lum["u"], "luma_uu": lum["uu"]}


def _ssim_plane(x: np.ndarray, y: np.ndarray, uy: np.ndarray, uyy: np.ndarray) -> float:
    """skimage's structural_similarity of one plane (gaussian weights, population covariance, data
    range 1), step for step in its float32 arithmetic, with the reference's window means given."""
    x = np.asarray(x, np.float32)
    ux = _gauss(x)
    uxx = _gauss(x * x)
    uxy = _gauss(x * y)
    cov_norm = 1.0
    vx = cov_norm * (uxx - ux * ux)
    vy = cov_norm * (uyy - uy * uy)
    vxy = cov_norm * (uxy - ux * uy)
    c1 = (SSIM_KW["K1"] * 1.0) ** 2
    c2 = (SSIM_KW["K2"] * 1.0) ** 2
    a1, a2, b1, b2 = 2 * ux * uy + c1, 2 * vxy + c2, ux ** 2 + uy ** 2 + c1, vx + vy + c2
    s = (a1 * a2) / (b1 * b2)
    pad = (SSIM_MIN_SIDE - 1) // 2
    return s[pad:s.shape[0] - pad, pad:s.shape[1] - pad].mean(dtype=np.float64)


def ssim(out_enc: np.ndarray, ref_enc: np.ndarray, ref_side: dict | None = None) -> float:
    """Mean SSIM over pixels and RGB channels of display-encoded images (data range 1), as
    skimage.metrics.structural_similarity computes it (tests/test_metrics.py checks equality);
    ref_side: ssim_reference(ref_enc), when it is already computed."""
    _ssim_ok(out_enc.shape)
    r = ref_side if ref_side is not None else ssim_reference(ref_enc)
    y = np.asarray(ref_enc, np.float32)
    per = np.empty(3, np.float32)  # skimage keeps the per-channel means in the image's float type
    for c in range(3):
        per[c] = _ssim_plane(out_enc[..., c], y[..., c], r["u"][c], r["uu"][c])
    return float(per.mean())


def ssim_luma(out_enc: np.ndarray, ref_enc: np.ndarray, ref_side: dict | None = None) -> float:
    """Mean SSIM of the luma Y' (Rec. 709 weights on the encoded values), data range 1."""
    _ssim_ok(out_enc.shape)
    r = ref_side if ref_side is not None else ssim_reference(ref_enc)
    return float(_ssim_plane(luma(out_enc), luma(ref_enc), r["luma_u"], r["luma_uu"]))


def _flip_inputs(out: np.ndarray, ref: np.ndarray | None, hdr: bool):
    if ref is not None and out.shape != ref.shape or out.ndim != 3 or out.shape[2] != 3:
        raise InputError(f"FLIP needs two (H, W, 3) images of one shape, got {out.shape} and "
                         f"{None if ref is None else ref.shape}")
    if not (np.isfinite(out).all() and (ref is None or np.isfinite(ref).all())):
        raise InputError("FLIP input has NaN or infinite pixels")

    def prep(x):
        if x is None:
            return None
        # HDR-FLIP takes nonnegative linear radiance; LDR-FLIP values in [0, 1].
        x = np.maximum(x, 0.0) if hdr else np.clip(x, 0.0, 1.0)
        return np.ascontiguousarray(x, dtype=np.float32)
    return prep(out), prep(ref)


_FLIP: list = []


def flipper():
    """The FLIP evaluator at FLIP_PPD (metrics/flip.py), built once per process."""
    if not _FLIP:
        _FLIP.append(Flip(FLIP_PPD))
    return _FLIP[0]


def flip_ldr_reference(ref_enc: np.ndarray) -> dict:
    """LDR-FLIP's reference side of an sRGB-encoded reference: shared by every method of a frame."""
    ref, _ = _flip_inputs(ref_enc, None, hdr=False)
    return flipper().ldr_side(ref)


def flip_ldr(out_enc: np.ndarray, ref_enc: np.ndarray, ref_side: dict | None = None) -> tuple[float, np.ndarray]:
    """LDR-FLIP (Andersson et al. 2020) of sRGB-encoded images: (mean, HxW float32 error map).
    ref_side: flip_ldr_reference(ref_enc), when it is already computed."""
    out, ref = _flip_inputs(out_enc, ref_enc, hdr=False)
    f = flipper()
    return f.ldr(out, ref_side if ref_side is not None else f.ldr_side(ref))


def hdr_flip_exposures(ref_lin: np.ndarray) -> dict:
    """Parameters for HDR-FLIP; empty (the tool's automatic exposure range) unless that is undefined.

    The automatic range is log2(x/Y_max) .. log2(x/Y_median) of the reference luminance; with an
    all-black reference it is undefined and the tool exits, so one exposure at 0 EV is used instead.
    """
    if float(ref_lin.max(initial=0.0)) <= 0.0:
        return {"startExposure": 0.0, "stopExposure": 0.0, "numExposures": 2}
    return {}


def flip_hdr_reference(ref_lin: np.ndarray) -> dict:
    """HDR-FLIP's reference side: its exposures and the reference's side at each, stacked."""
    ref, _ = _flip_inputs(ref_lin, None, hdr=True)
    f = flipper()
    p = hdr_flip_exposures(ref)
    ex = f.exposures(ref, p.get("startExposure"), p.get("stopExposure"), p.get("numExposures"))
    sides = f.hdr_sides(ref, ex)
    return {"exposures": np.array(ex, np.float32), "lab": np.stack([s["lab"] for s in sides]),
            "feat": np.stack([s["feat"] for s in sides])}


def flip_hdr(out_lin: np.ndarray, ref_lin: np.ndarray, ref_side: dict | None = None) -> tuple[float, np.ndarray]:
    """HDR-FLIP (Andersson et al. 2021) of linear radiance, ACES tonemapper: (mean, HxW float32 error map).
    ref_side: flip_hdr_reference(ref_lin), when it is already computed."""
    out, ref = _flip_inputs(out_lin, ref_lin, hdr=True)
    r = ref_side if ref_side is not None else flip_hdr_reference(ref)
    sides = [{"lab": lab, "feat": feat} for lab, feat in zip(r["lab"], r["feat"])]
    return flipper().hdr(out, [float(e) for e in r["exposures"]], sides)


def relmse_map(out_lin: np.ndarray, ref_lin: np.ndarray) -> np.ndarray:
    """Per-pixel relative squared error (x-y)^2 / (y^2 + eps), averaged over RGB: HxW float32."""
    d = out_lin - ref_lin
    return np.mean(d * d / (ref_lin * ref_lin + np.float32(RELMSE_EPS)), axis=-1, dtype=np.float64).astype(np.float32)


def smape(out_lin: np.ndarray, ref_lin: np.ndarray) -> float:
    """Symmetric mean absolute percentage error |x-y| / (|x| + |y| + eps) over pixels and RGB."""
    num = np.abs(out_lin - ref_lin)
    den = np.abs(out_lin) + np.abs(ref_lin) + np.float32(SMAPE_EPS)
    return float(np.mean(num / den, dtype=np.float64))


def ciede2000(out_enc: np.ndarray, ref_enc: np.ndarray) -> float:
    """Mean CIEDE2000 colour difference of the displayed sRGB colours (D65, CIE L*a*b*)."""
    colour = _colour()
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    lab = [colour.XYZ_to_Lab(colour.sRGB_to_XYZ(x), d65) for x in (out_enc, ref_enc)]
    return float(np.mean(colour.delta_E(lab[0], lab[1], method="CIE 2000")))
