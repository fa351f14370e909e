"""LDR- and HDR-FLIP (Andersson et al. 2020, 2021) as compiled loops with a shareable reference side.

The NVIDIA tool (flip_evaluator) filters the reference and the test image together, so every method
pays for the reference again, and on every exposure of HDR-FLIP. Here each image's side (its
spatially filtered Hunt-adjusted L*a*b* and its edge and point magnitudes) is computed on its own,
and the error combines two sides; a scene's reference sides are computed once for all its methods.
The arithmetic follows the tool's (float32, the same filters, the same order of summation, clamped
borders), so the maps agree with it to float32 rounding and the means to 1e-6
(tests/test_flip.py). docs/METRICS.md says what differs: nothing but rounding.
"""
from __future__ import annotations

import math

import numba
import numpy as np

f4 = np.float32

# The tool's constants (FLIP paper, Table 1; HDR-FLIP paper, section 4).
GQC, GPC, GPT, GW, GQF = f4(0.7), f4(0.4), f4(0.95), f4(0.082), f4(0.5)
PI = f4(3.14159265358979)
# CSF Gaussians of the achromatic, red-green and blue-yellow channels: a1, b1, a2, b2.
A1 = (f4(1.0), f4(1.0), f4(34.1))
B1 = (f4(0.0047), f4(0.0053), f4(0.04))
A2 = (f4(0.0), f4(0.0), f4(13.5))
B2 = (f4(1.0e-5), f4(1.0e-5), f4(0.025))
_S = f4(0.6)
ACES = (_S * _S * f4(2.51), _S * f4(0.03), f4(0.0), _S * _S * f4(2.43), _S * f4(0.59), f4(0.14))  # float32 products, as the tool's
_ACES = np.array(ACES, np.float32)

_RGB2XYZ = np.array([[10135552.0 / 24577794.0, 8788810.0 / 24577794.0, 4435075.0 / 24577794.0],
                     [2613072.0 / 12288897.0, 8788810.0 / 12288897.0, 887015.0 / 12288897.0],
                     [1425312.0 / 73733382.0, 8788810.0 / 73733382.0, 70074185.0 / 73733382.0]], np.float64)
RGB2XYZ = np.array([[f4(f4(n) / f4(d)) for n, d in row] for row in (
    ((10135552.0, 24577794.0), (8788810.0, 24577794.0), (4435075.0, 24577794.0)),
    ((2613072.0, 12288897.0), (8788810.0, 12288897.0), (887015.0, 12288897.0)),
    ((1425312.0, 73733382.0), (8788810.0, 73733382.0), (70074185.0, 73733382.0)))], np.float32)
XYZ2RGB = np.array([[3.241003275, -1.537398934, -0.498615861],
                    [-0.969224334, 1.875930071, 0.041554224],
                    [0.055639423, -0.204011202, 1.057148933]], np.float32)
ILLUM = np.array([0.950428545, 1.0, 1.088900371], np.float32)  # D65 white
INV_ILLUM = np.array([1.052156925, 1.0, 0.918357670], np.float32)


def spatial_filters(ppd: float) -> tuple[np.ndarray, np.ndarray]:
    """The separated CSF filters: (YCx (2, n): achromatic and red-green; Cz (2, n): the two
    Gaussians of blue-yellow), normalised as the tool does (see its separatedConvolutions.pdf)."""
    ppd = f4(ppd)
    bmax = max(B1 + B2)
    radius = int(math.ceil(f4(f4(3.0) * f4(math.sqrt(f4(bmax / f4(f4(2.0) * f4(PI * PI))))) * ppd)))
    dx = f4(f4(1.0) / ppd)
    pi_sq = f4(PI * PI)

    def gauss(x2, a, b):
        return f4(a * f4(math.sqrt(f4(PI / b))) * f4(math.exp(f4(-pi_sq * x2 / b))))

    def gauss_sqrt(x2, a, b):
        return f4(f4(math.sqrt(f4(a * f4(math.sqrt(f4(PI / b)))))) * f4(math.exp(f4(-pi_sq * x2 / b))))

    ycx = np.zeros((2, 2 * radius + 1), np.float32)
    cz = np.zeros((2, 2 * radius + 1), np.float32)
    for i in range(2 * radius + 1):
        x = f4(f4(i - radius) * dx)
        x2 = f4(x * x)
        ycx[:, i] = gauss(x2, A1[0], B1[0]), gauss(x2, A1[1], B1[1])
        cz[:, i] = gauss_sqrt(x2, A1[2], B1[2]), gauss_sqrt(x2, A2[2], B2[2])
    s = [f4(0.0)] * 4
    for i in range(2 * radius + 1):  # sequential float sums, as the tool's
        s = [f4(s[0] + ycx[0, i]), f4(s[1] + ycx[1, i]), f4(s[2] + cz[0, i]), f4(s[3] + cz[1, i])]
    ycx[0] *= f4(f4(1.0) / s[0])
    ycx[1] *= f4(f4(1.0) / s[1])
    cz *= f4(f4(1.0) / f4(math.sqrt(f4(f4(s[2] * s[2]) + f4(s[3] * s[3])))))
    return ycx, cz


def feature_filter(ppd: float) -> np.ndarray:
    """(3, n): the Gaussian and its first and second derivatives, each normalised as the tool does."""
    sd = f4(f4(0.5) * GW * f4(ppd))
    radius = int(math.ceil(f4(f4(3.0) * sd)))
    w = np.zeros((3, 2 * radius + 1), np.float32)
    gs = dgp = dgn = ddgp = ddgn = f4(0.0)
    for i in range(2 * radius + 1):
        x = f4(i - radius)
        g = f4(math.exp(f4(-f4(x * x) / f4(f4(2.0) * sd * sd))))
        gs = f4(gs + g)
        dg = f4(-x * g)
        if dg > 0:
            dgp = f4(dgp + dg)
        else:
            dgn = f4(dgn - dg)
        ddg = f4(f4(f4(x * x) / f4(sd * sd) - f4(1.0)) * g)
        if ddg > 0:
            ddgp = f4(ddgp + ddg)
        else:
            ddgn = f4(ddgn - ddg)
        w[:, i] = g, dg, ddg
    w[0] = w[0] / gs
    w[1] = np.where(w[1] > 0, w[1] / dgp, w[1] / dgn)
    w[2] = np.where(w[2] > 0, w[2] / ddgp, w[2] / ddgn)
    return w


def _cmax() -> tuple[np.float32, np.float32]:
    """The HyAB distance of green and blue (the largest), raised to qc, and pc times it."""
    def lab(rgb):
        xyz = RGB2XYZ @ np.asarray(rgb, np.float32) * INV_ILLUM
        t = [f4(v) ** f4(1.0 / 3.0) if v > f4((6 / 29) ** 3) else f4(v / (3 * (6 / 29) ** 2) + 4 / 29) for v in xyz]
        L = f4(116.0) * t[1] - f4(16.0)
        return L, f4(0.01) * L * (f4(500.0) * (t[0] - t[1])), f4(0.01) * L * (f4(200.0) * (t[1] - t[2]))
    g, b = lab((0, 1, 0)), lab((0, 0, 1))
    da, db = g[1] - b[1], g[2] - b[2]
    d = abs(g[0] - b[0]) + f4(math.sqrt(f4(da * da + db * db)))
    cmax = f4(d ** GQC)
    return cmax, f4(GPC * cmax)


_OPTS = dict(nogil=True, cache=True, fastmath=False, error_model="numpy")


@numba.njit(**_OPTS)
def _srgb_to_linear(c):
    if c <= np.float32(0.04045):
        return c / np.float32(12.92)
    return ((c + np.float32(0.055)) / np.float32(1.055)) ** np.float32(2.4)


@numba.njit(**_OPTS)
def _prepare(img, srgb, exposure_scale, tonemap, m, inv_illum, aces):
    """(H, W, 3) -> YCxCz (3, H, W): sRGB-decoded and clamped (LDR-FLIP), or exposed, ACES-tonemapped
    and clamped (an exposure of HDR-FLIP), or only clamped."""
    h, w = img.shape[0], img.shape[1]
    out = np.empty((3, h, w), np.float32)
    zero, one = np.float32(0.0), np.float32(1.0)
    c = np.empty((3, w), np.float32)
    for y in range(h):
        src = img[y]
        if srgb:
            for k in range(3):  # a powf call: this loop stays scalar
                for x in range(w):
                    c[k, x] = min(max(_srgb_to_linear(src[x, k]), zero), one)
        elif tonemap:
            for k in range(3):
                for x in range(w):
                    v = src[x, k] * exposure_scale
                    v = ((v * v) * aces[0] + v * aces[1] + aces[2]) / (v * v * aces[3] + v * aces[4] + aces[5])
                    c[k, x] = min(max(v, zero), one)
        else:
            for k in range(3):
                for x in range(w):
                    c[k, x] = min(max(src[x, k], zero), one)
        for x in range(w):
            c0, c1, c2 = c[0, x], c[1, x], c[2, x]
            X = (m[0, 0] * c0 + m[0, 1] * c1 + m[0, 2] * c2) * inv_illum[0]
            Y = (m[1, 0] * c0 + m[1, 1] * c1 + m[1, 2] * c2) * inv_illum[1]
            Z = (m[2, 0] * c0 + m[2, 1] * c1 + m[2, 2] * c2) * inv_illum[2]
            out[0, y, x] = np.float32(116.0) * Y - np.float32(16.0)
            out[1, y, x] = np.float32(500.0) * (X - Y)
            out[2, y, x] = np.float32(200.0) * (Y - Z)
    return out


@numba.njit(**_OPTS)
def _lab_f(v, dcube, factor, term):
    if v > dcube:
        return v ** (np.float32(1.0) / np.float32(3.0))
    return factor * v + term


@numba.njit(**_OPTS)
def _row_taps(dst, src, wts, off):
    """dst[x] = sum over taps i, in order, of wts[i] * src[x + off + i]: the first tap sets, the
    others add (the tool adds the first to 0, which gives the same float)."""
    n = dst.shape[0]
    w0 = wts[0]
    s0 = src[off:off + n]  # slices: indices from range() need no negative-index check, so the loops vectorise
    for x in range(n):
        dst[x] = w0 * s0[x]
    for i in range(1, wts.shape[0]):
        wi = wts[i]
        si = src[off + i:off + i + n]
        for x in range(n):
            dst[x] += wi * si[x]


@numba.njit(**_OPTS)
def _col_taps(dst, src, wts, y):
    """dst[x] = sum over taps i, in order, of wts[i] * src[clamp(y - r + i), x]."""
    h = src.shape[0]
    r = wts.shape[0] // 2
    s0 = src[min(max(0, y - r), h - 1)]
    w0 = wts[0]
    for x in range(dst.shape[0]):
        dst[x] = w0 * s0[x]
    for i in range(1, wts.shape[0]):
        si = src[min(max(0, y - r + i), h - 1)]
        wi = wts[i]
        for x in range(dst.shape[0]):
            dst[x] += wi * si[x]


@numba.njit(**_OPTS)
def _side(ycc, fycx, fcz, ffeat, xyz2rgb, rgb2xyz, illum, inv_illum):
    """One image's side: (lab (3, H, W): filtered, clamped, Hunt-adjusted L*a*b*; feat (2, H, W):
    edge and point magnitudes of the normalised achromatic channel).

    Each filter runs over one row and one channel at a time, taps in the outer loop and pixels in
    the inner one: every pixel's sum runs over the taps in the tool's order while the inner loop
    vectorises and its rows stay in the L1 cache. Borders repeat the edge pixel (the tool clamps)."""
    _, h, w = ycc.shape
    r = fycx.shape[1] // 2
    rf = ffeat.shape[1] // 2
    R = max(r, rf)
    tmp = np.empty((7, h, w), np.float32)  # 0-3: spatial (Y, Cx, Cz1, Cz2); 4-6: features (d, dd, g)
    pad = np.empty((4, w + 2 * R), np.float32)  # Y, Cx, Cz, normalised Y
    o116 = np.float32(1.0) / np.float32(116.0)
    s116 = np.float32(16.0) / np.float32(116.0)
    for y in range(h):
        for x in range(w + 2 * R):
            xx = min(max(0, x - R), w - 1)
            pad[0, x] = ycc[0, y, xx]
            pad[1, x] = ycc[1, y, xx]
            pad[2, x] = ycc[2, y, xx]
            pad[3, x] = ycc[0, y, xx] * o116 + s116
        _row_taps(tmp[0, y], pad[0], fycx[0], R - r)
        _row_taps(tmp[1, y], pad[1], fycx[1], R - r)
        _row_taps(tmp[2, y], pad[2], fcz[0], R - r)
        _row_taps(tmp[3, y], pad[2], fcz[1], R - r)
        _row_taps(tmp[4, y], pad[3], ffeat[1], R - rf)
        _row_taps(tmp[5, y], pad[3], ffeat[2], R - rf)
        _row_taps(tmp[6, y], pad[3], ffeat[0], R - rf)
    lab = np.empty((3, h, w), np.float32)
    feat = np.empty((2, h, w), np.float32)
    acc = np.empty((8, w), np.float32)
    xyz = np.empty((3, w), np.float32)
    delta = np.float32(6.0) / np.float32(29.0)
    dcube = delta * (delta * delta)
    factor = np.float32(1.0) / (np.float32(3.0) * (delta * delta))
    term = np.float32(4.0) / np.float32(29.0)
    zero, one = np.float32(0.0), np.float32(1.0)
    for y in range(h):
        _col_taps(acc[0], tmp[0], fycx[0], y)
        _col_taps(acc[1], tmp[1], fycx[1], y)
        _col_taps(acc[2], tmp[2], fcz[0], y)
        _col_taps(acc[3], tmp[3], fcz[1], y)
        _col_taps(acc[4], tmp[4], ffeat[0], y)  # dx: the x-derivative, smoothed in y
        _col_taps(acc[5], tmp[5], ffeat[0], y)  # ddx
        _col_taps(acc[6], tmp[6], ffeat[1], y)  # dy
        _col_taps(acc[7], tmp[6], ffeat[2], y)  # ddy
        # Three loops, so that the two without a powf call vectorise.
        for x in range(w):
            # YCxCz -> XYZ -> linear RGB, clamped, -> XYZ (white-normalised).
            Yn = (acc[0, x] + np.float32(16.0)) / np.float32(116.0)
            X = (Yn + acc[1, x] / np.float32(500.0)) * illum[0]
            Z = (Yn - (acc[2, x] + acc[3, x]) / np.float32(200.0)) * illum[2]
            Y = Yn * illum[1]
            r_ = min(max(xyz2rgb[0, 0] * X + xyz2rgb[0, 1] * Y + xyz2rgb[0, 2] * Z, zero), one)
            g_ = min(max(xyz2rgb[1, 0] * X + xyz2rgb[1, 1] * Y + xyz2rgb[1, 2] * Z, zero), one)
            b_ = min(max(xyz2rgb[2, 0] * X + xyz2rgb[2, 1] * Y + xyz2rgb[2, 2] * Z, zero), one)
            xyz[0, x] = (rgb2xyz[0, 0] * r_ + rgb2xyz[0, 1] * g_ + rgb2xyz[0, 2] * b_) * inv_illum[0]
            xyz[1, x] = (rgb2xyz[1, 0] * r_ + rgb2xyz[1, 1] * g_ + rgb2xyz[1, 2] * b_) * inv_illum[1]
            xyz[2, x] = (rgb2xyz[2, 0] * r_ + rgb2xyz[2, 1] * g_ + rgb2xyz[2, 2] * b_) * inv_illum[2]
        for k in range(3):
            row = xyz[k]
            for x in range(w):
                row[x] = _lab_f(row[x], dcube, factor, term)
        for x in range(w):
            # L*a*b*, Hunt-adjusted; the edge and point magnitudes.
            u0, u1, u2 = xyz[0, x], xyz[1, x], xyz[2, x]
            L = np.float32(116.0) * u1 - np.float32(16.0)
            lab[0, y, x] = L
            lab[1, y, x] = np.float32(0.01) * L * (np.float32(500.0) * (u0 - u1))
            lab[2, y, x] = np.float32(0.01) * L * (np.float32(200.0) * (u1 - u2))
            dx, ddx, dy, ddy = acc[4, x], acc[5, x], acc[6, x], acc[7, x]
            feat[0, y, x] = math.sqrt(dx * dx + dy * dy)
            feat[1, y, x] = math.sqrt(ddx * ddx + ddy * ddy)
    return lab, feat


@numba.njit(**_OPTS)
def _combine(rlab, rfeat, tlab, tfeat, cmax, pccmax, out, keep_max):
    """The FLIP error of a test side against a reference side, written into `out` (or, with
    keep_max, where it exceeds `out`: HDR-FLIP's maximum over exposures)."""
    _, h, w = rlab.shape
    norm = np.float32(1.0) / np.float32(math.sqrt(np.float32(2.0)))
    gqc, gpt = np.float32(0.7), np.float32(0.95)
    one = np.float32(1.0)
    for y in range(h):
        for x in range(w):
            da = rlab[1, y, x] - tlab[1, y, x]
            db = rlab[2, y, x] - tlab[2, y, x]
            cd = abs(rlab[0, y, x] - tlab[0, y, x]) + math.sqrt(da * da + db * db)
            cd = cd ** gqc
            if cd < pccmax:
                cd *= gpt / pccmax
            else:
                cd = gpt + ((cd - pccmax) / (cmax - pccmax)) * (one - gpt)
            e = abs(rfeat[0, y, x] - tfeat[0, y, x])
            p = abs(rfeat[1, y, x] - tfeat[1, y, x])
            fd = math.sqrt(norm * max(e, p))  # the tool's powf(., qf = 0.5)
            v = cd ** (one - fd)
            if not keep_max or v > out[y, x]:
                out[y, x] = v


class Flip:
    """FLIP at one viewing condition (pixels per degree), with its filters built once."""

    def __init__(self, ppd: float):
        self.ppd = float(f4(ppd))
        self.fycx, self.fcz = spatial_filters(ppd)
        self.ffeat = feature_filter(ppd)
        self.cmax, self.pccmax = _cmax()

    def _side(self, ycc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _side(ycc, self.fycx, self.fcz, self.ffeat, XYZ2RGB, RGB2XYZ, ILLUM, INV_ILLUM)

    # --- LDR-FLIP --------------------------------------------------------
    def ldr_side(self, srgb: np.ndarray) -> dict:
        """The side of an sRGB-encoded image (values clamped to [0, 1] as the tool does)."""
        lab, feat = self._side(_prepare(_c(srgb), True, f4(1.0), False, RGB2XYZ, INV_ILLUM, _ACES))
        return {"lab": lab, "feat": feat}

    def ldr(self, test_srgb: np.ndarray, ref_side: dict) -> tuple[float, np.ndarray]:
        """(mean, HxW error map) of an sRGB-encoded test image against a reference side."""
        t = self.ldr_side(test_srgb)
        out = np.empty(t["lab"].shape[1:], np.float32)
        _combine(ref_side["lab"], ref_side["feat"], t["lab"], t["feat"], self.cmax, self.pccmax, out, False)
        return tool_mean(out), out

    # --- HDR-FLIP --------------------------------------------------------
    def exposures(self, ref_linear: np.ndarray, start=None, stop=None, count=None) -> list[float]:
        """The exposures HDR-FLIP tonemaps at: the tool's automatic range (from the reference's
        largest and median luminance) unless given."""
        if start is None or stop is None:
            a0, b0 = _auto_range(ref_linear)
            start = a0 if start is None else f4(start)
            stop = b0 if stop is None else f4(stop)
        start, stop = f4(start), f4(stop)
        if count is None:
            count = int(max(2.0, math.ceil(stop - start)))
        step = f4((stop - start) / f4(count - 1))
        return [float(f4(start + f4(i) * step)) for i in range(count)]

    def hdr_sides(self, ref_linear: np.ndarray, exposures: list[float]) -> list[dict]:
        ref = _c(ref_linear)
        return [self._hdr_side(ref, e) for e in exposures]

    def _hdr_side(self, img: np.ndarray, exposure: float) -> dict:
        scale = f4(f4(2.0) ** f4(exposure))
        lab, feat = self._side(_prepare(img, False, scale, True, RGB2XYZ, INV_ILLUM, _ACES))
        return {"lab": lab, "feat": feat}

    def hdr(self, test_linear: np.ndarray, exposures: list[float], ref_sides: list[dict]) -> tuple[float, np.ndarray]:
        """(mean, HxW error map): the largest LDR-FLIP over the exposures, against the reference's sides."""
        test = _c(test_linear)
        out = np.zeros(test.shape[:2], np.float32)
        for e, r in zip(exposures, ref_sides):
            t = self._hdr_side(test, e)
            _combine(r["lab"], r["feat"], t["lab"], t["feat"], self.cmax, self.pccmax, out, True)
        return tool_mean(out), out


def _c(img) -> np.ndarray:
    return np.ascontiguousarray(img, dtype=np.float32)


def _auto_range(ref_linear: np.ndarray) -> tuple[np.float32, np.float32]:
    """log2(x_max / Y_max) .. log2(x_max / Y_median), x_max where ACES reaches 0.85 (HDR-FLIP, eq. 5)."""
    t = f4(0.85)
    a, b, c = f4(ACES[0] - t * ACES[3]), f4(ACES[1] - t * ACES[4]), f4(ACES[2] - t * ACES[5])
    d1 = f4(f4(-0.5) * f4(b / a))
    xmax = f4(d1 + f4(math.sqrt(f4(f4(d1 * d1) - f4(c / a)))))
    rgb = _c(ref_linear)
    lum = (f4(0.2126) * rgb[..., 0] + f4(0.7152) * rgb[..., 1] + f4(0.0722) * rgb[..., 2]).ravel()
    eps = np.finfo(np.float32).eps  # the tool (1.7) keeps both luminances at least this
    ymax = max(f4(lum.max()), eps)
    k = lum.size // 2
    ymed = max(f4(np.partition(lum, k)[k]), eps)
    return f4(np.log2(f4(xmax / ymax))), f4(np.log2(f4(xmax / ymed)))


def tool_mean(emap: np.ndarray) -> float:
    """The mean as the tool pools it: a float32 running sum in row order, divided in float32."""
    s = np.cumsum(emap.ravel(), dtype=np.float32)[-1] if emap.size else f4(0.0)
    return float(f4(s / f4(emap.size)))
