"""SVGF: spatiotemporal variance-guided filtering (Schied et al., HPG 2017).

Pipeline per frame (docs/SVGF.md): demodulate by albedo (shared stage), reproject with
the shared bilinear taps plus SVGF's depth test and a 3x3 fallback search, accumulate
colour and the first two luminance moments, estimate the variance (temporal, or 7x7
spatial where the history is short), run the a-trous wavelet filter with depth, normal and
variance-scaled luminance edge-stopping functions, remodulate and apply the shared TAA.
The output of one a-trous iteration (``feedback``) is the colour history of the next frame.
With ``split`` (the paper's Sec. 3) direct and indirect illumination run through two such
chains that share the reprojection and the guides, and are summed with the emission after
remodulation (denoisers/light.py).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .base import Denoiser, Param, with_defaults
from .cl import round_up
from .light import LightInputs, emission_param, light_needs
from .stages import FALCOR_MIN_TAP_WEIGHT, Temporal

PAPER = "Schied et al. 2017"
FALCOR = "NVIDIA Falcor, Source/RenderPasses/SVGFPass"
LOCAL = (64, 1)
VLOCAL = 32  # vector work-items per work-group (docs/SVGF.md, Performance)


class SVGFKernels:
    """The SVGF-specific device buffers and launches, on planar buffers owned by the caller.

    Filter images live in a padded planar layout (see kernels/svgf.cl): each plane is
    (H + 2*pad) rows of `stride` floats with zeros in the pad.
    """

    def __init__(self, rt, width: int, height: int, *, iterations: int, sigma_z: float,
                 sigma_n: float, sigma_l: float, depth_metric: str = "gradient",
                 spatial_variance: str = "paper", vector_width: int = 8, guide=None):
        self.rt = rt
        self.width, self.height = int(width), int(height)
        self.iterations = int(iterations)
        self.sigma_z, self.sigma_l = float(sigma_z), float(sigma_l)
        self.vw = int(vector_width)
        reach = 2 * (1 << max(self.iterations - 1, 0))
        self.pad = pad = round_up(max(reach, 4), 16)
        self.stride = s = round_up(self.width, 16) + 2 * pad
        self.plane = ps = s * (self.height + 2 * pad)
        self.origin = pad * s + pad
        sig_n = float(sigma_n)
        self.defines = {
            "S": s, "PS": ps, "ORIGIN": self.origin, "VW": self.vw,
            "SIGMA_N": sig_n, "SIGMA_N_INT": bool(sig_n == int(sig_n) and 0 < sig_n <= 4096),
            "DEPTH_FWIDTH": depth_metric == "fwidth", "VAR_FALCOR": spatial_variance == "falcor",
        }
        n = self.width * self.height
        # A second chain on the same frame shares the first one's guides.
        self.guide = guide if guide is not None else rt.zeros(6 * ps)
        self.ping = [rt.zeros(5 * ps), rt.zeros(5 * ps)]
        self.result = rt.zeros(3 * n)
        self.gsize = (round_up(self.width, LOCAL[0]), round_up(self.height, LOCAL[1]))
        nx = -(-self.width // self.vw)
        self.vlocal = (min(VLOCAL, nx), 1)
        self.vgsize = (round_up(nx, self.vlocal[0]), self.height)
        self._k = {name: rt.kernel("svgf", name, dict(self.defines, STEP=1))
                   for name in ("guides", "accumulate", "variance")}
        self._atrous = [rt.kernel("svgf", "atrous", dict(self.defines, STEP=1 << i))
                        for i in range(self.iterations)]

    def _run(self, stage, name, vector=False, **args):
        g, l = (self.vgsize, self.vlocal) if vector else (self.gsize, LOCAL)
        return self.rt.launch(stage, self._k[name], g, l, W=self.width, H=self.height, **args)

    def guides(self, depth, normal, stage="guides"):
        """Padded depth, unit normal and depth-gradient planes from the frame's G-buffer."""
        self._run(stage, "guides", depth=depth, normal=normal, gd=self.guide, vector=True)

    def accumulate(self, t: Temporal, hist_c, hist_acc, hist_n, out_acc, out_n, *, alpha, alpha_m,
                   fallback, stage="accumulate", src=None):
        """out_acc (padded R, G, B, m1, m2) and out_n from src (default t.illum) and the padded histories.

        The tap and depth tests of the 3x3 fallback are the shared reprojection's (common.h)."""
        self._run(stage, "accumulate", illum=t.illum if src is None else src, tap_x0=t.tap_x0, tap_y0=t.tap_y0,
                  tap_w=t.tap_w, accepted=t.accepted, prev_x=t.prev_x, prev_y=t.prev_y, hist_c=hist_c,
                  hist_m=hist_acc, hist_n=hist_n, cur_pos=t.position, cur_nrm=t.normal, cur_z=t.depth,
                  prv_pos=t.prev_position, prv_nrm=t.prev_normal, prv_z=t.prev_depth, out_c=out_acc, out_n=out_n,
                  alpha=alpha, alpha_m=alpha_m, fallback=int(bool(fallback) and t.has_previous),
                  pos_limit=t.pos_limit or 0.0, normal_limit=t.normal_limit, depth_test=int(t.depth_test),
                  depth_limit=t.depth_limit, depth_eps=t.depth_eps)

    def variance(self, acc, acc_n, stage="variance"):
        """ping[0] = padded R, G, B, Var, L (the a-trous input)."""
        self._run(stage, "variance", acc=acc, acc_n=acc_n, gd=self.guide, dst=self.ping[0], sigma_z=self.sigma_z,
                  sigma_l=self.sigma_l, vector=True)

    def atrous(self, i: int, *, hist=None, out=None, stage=None):
        """Iteration i from ping[i % 2] to ping[(i + 1) % 2]; optionally RGB to padded hist / plain out."""
        src, dst = self.ping[i % 2], self.ping[(i + 1) % 2]
        flags = 0 if (out is not None and i == self.iterations - 1) else 1
        flags |= (2 if hist is not None else 0) | (4 if out is not None else 0)
        # Unused hist/out are bound to dst, which the flags keep the kernel from writing through them.
        self.rt.launch(stage or f"atrous{i}", self._atrous[i], self.vgsize, self.vlocal, src=src, gd=self.guide,
                       dst=dst, hist=hist if hist is not None else dst, out=out if out is not None else dst,
                       W=self.width, H=self.height, flags=flags, sigma_z=self.sigma_z, sigma_l=self.sigma_l)
        return dst

    def unpad(self, buf, channels: int) -> np.ndarray:
        """A padded buffer as (channels, H, W) (tests and debugging)."""
        a = np.empty(channels * self.plane, np.float32)
        self.rt.download(buf, a)
        p, s = self.pad, self.stride
        a = a.reshape(channels, self.height + 2 * p, s)
        return np.ascontiguousarray(a[:, p:p + self.height, p:p + self.width])


SVGF_PARAMS = (
    Param("iterations", 5, "a-trous wavelet iterations (step 2^i)",
          f"{PAPER}, Sec. 4.3 (five iterations)", minimum=1, maximum=8),
    Param("sigma_z", 1.0, "depth edge-stopping scale sigma_z", f"{PAPER}, Sec. 4.4", minimum=0.0, maximum=1e6),
    Param("sigma_n", 128.0, "normal edge-stopping exponent sigma_n (a build define)", f"{PAPER}, Sec. 4.4",
          minimum=0.0, maximum=1e6),
    Param("sigma_l", 4.0, "luminance edge-stopping scale sigma_l (Falcor: phiColor)",
          f"{PAPER}, Sec. 4.4", minimum=1e-6, maximum=1e6),
    Param("alpha", 0.2, "colour temporal blend: a = max(alpha, 1/n)", f"{PAPER}, Sec. 4.1",
          minimum=0.0, maximum=1.0),
    Param("alpha_moments", 0.2, "moment temporal blend: a = max(alpha_moments, 1/n)",
          f"{FALCOR}/SVGFPass.h mMomentsAlpha = 0.2 (the paper gives no value)", minimum=0.0, maximum=1.0),
    Param("feedback", 0, "a-trous iteration (0-based) whose output is the next frame's colour history; "
          "-1: the unfiltered accumulation", f"{PAPER}, Sec. 4.3 (first iteration)", minimum=-1, maximum=7),
    Param("fallback", True, "3x3 search of the previous frame where the passing bilinear taps weigh < 0.01",
          f"{PAPER}, Sec. 4.1; {FALCOR}/SVGFReproject.ps.slang"),
    Param("taa", True, "shared temporal anti-aliasing after remodulation", f"{PAPER}, Sec. 4 (TAA on the output)"),
    Param("split", True, "filter direct and indirect illumination in two chains sharing the reprojection, "
          "summed after remodulation (needs the direct and indirect channels); false: one chain",
          f"{PAPER}, Sec. 3 (direct and indirect filtered separately)"),
    emission_param(),
    Param("depth_metric", "gradient", "depth term denominator: 'gradient' sigma_z*|grad z . (p-q)| "
          "(paper), 'fwidth' max|dz|*step*|p-q| (Falcor)", f"{PAPER}, Sec. 4.4 (w_z)",
          choices=("gradient", "fwidth")),
    Param("spatial_variance", "paper", "short-history variance: 'paper' 7x7 depth+normal bilateral of "
          "the moments; 'falcor' adds the luminance term, filters colour and scales by 4/h",
          f"{PAPER}, Sec. 4.2", choices=("paper", "falcor")),
    Param("vector_width", 8, "pixels per a-trous work-item (one SIMD vector; a speed knob only)",
          "measured on PoCL (docs/SVGF.md, Performance)", choices=(4, 8, 16)),
)


_FALCOR_SOURCES = {
    "iterations": "SVGFPass.h mFilterIterations = 4",
    "sigma_n": "SVGFPass.h mPhiNormal = 128",
    "sigma_l": "SVGFPass.h mPhiColor = 10",
    "alpha": "SVGFPass.h mAlpha = 0.05",
    "alpha_moments": "SVGFPass.h mMomentsAlpha = 0.2",
    "feedback": "SVGFPass.h mFeedbackTap = 1",
    "fallback": "SVGFReproject.ps.slang (3x3 cross-bilateral search)",
    "depth_metric": "SVGFAtrous.ps.slang phiDepth = max(zDeriv, 1e-8) * step * length(offset); zDeriv = "
                    "max(|ddx z|, |ddy z|) (GBuffer/GBufferRaster.3d.slang)",
    "spatial_variance": "SVGFFilterMoments.ps.slang",
    "split": "SVGFPass filters the whole illumination in one chain",
    "emission": "SVGFReproject.ps.slang (colour - emission), SVGFFinalModulate.ps.slang (+ emission)",
}


def _falcor_sources(params):
    return tuple(replace(p, source=f"{FALCOR}/{_FALCOR_SOURCES[p.name]}") if p.name in _FALCOR_SOURCES else p
                 for p in params)


class SVGF(Denoiser):
    name = "svgf"
    summary = "Spatiotemporal variance-guided filtering (a-trous wavelet filter, variance-driven edges)"
    citation = ("C. Schied, A. Kaplanyan, C. Wyman, A. Patney, C. R. A. Chaitanya, J. Burgess, S. Liu, "
                "C. Dachsbacher, A. Lefohn, M. Salvi. Spatiotemporal Variance-Guided Filtering: Real-Time "
                "Reconstruction for Path-Traced Global Illumination. HPG 2017.")
    params = SVGF_PARAMS
    lacks_hint = " (split=false with emission=false filters the colour alone)"
    fallbacks = (("split", False), ("emission", False))

    @classmethod
    def needs(cls, values: dict) -> tuple[str, ...]:
        return light_needs(values["split"], values["emission"])

    def __init__(self, runtime, width, height, **params):
        super().__init__(runtime, width, height, **params)
        p = self.p
        rt, w, h = self.rt, self.width, self.height
        self.temporal = Temporal(rt, w, h, depth_test=True, min_tap_weight=FALCOR_MIN_TAP_WEIGHT)
        self.light = LightInputs(self.temporal, split=p.split, emission=p.emission)
        self.chains = []
        for _ in range(self.light.count):
            k = SVGFKernels(rt, w, h, iterations=p.iterations, sigma_z=p.sigma_z, sigma_n=p.sigma_n,
                            sigma_l=p.sigma_l, depth_metric=p.depth_metric, spatial_variance=p.spatial_variance,
                            vector_width=p.vector_width, guide=self.chains[0].k.guide if self.chains else None)
            self.chains.append(self.keep(_Chain(rt, k)))
        self.k = self.chains[0].k
        self.keep(self.temporal)

    def _process(self, frame) -> np.ndarray:
        t, p = self.temporal, self.p
        self.light.load(frame)  # the shared ingest: sanitise, demodulate the chains, reproject
        self.k.guides(t.depth, t.normal)
        fb = min(p.feedback, p.iterations - 1)
        for c, src in zip(self.chains, self.light.chains):
            k = c.k
            k.accumulate(t, c.hist_c[0], c.acc[0], c.acc_n[0], c.acc[1], c.acc_n[1],
                         alpha=p.alpha, alpha_m=p.alpha_moments, fallback=p.fallback, src=src)
            k.variance(c.acc[1], c.acc_n[1])
            for i in range(p.iterations):
                k.atrous(i, hist=c.hist_c[1] if i == fb else None,
                         out=k.result if i == p.iterations - 1 else None)
            if fb < 0:
                self.rt.copy(c.hist_c[1], c.acc[1], 4 * 3 * k.plane, "accumulate")
        return self.light.resolve([c.k.result for c in self.chains], taa=p.taa)


class _Chain:
    """One filter chain's kernels and padded histories, prev/next pairs swapped per frame: colour
    (the feedback iteration's output), the accumulation (R, G, B, m1, m2) and its length."""

    def __init__(self, rt, k: SVGFKernels):
        self.rt, self.k = rt, k
        ps = k.plane
        self.hist_c = [rt.zeros(3 * ps), rt.zeros(3 * ps)]
        self.acc = [rt.zeros(5 * ps), rt.zeros(5 * ps)]
        self.acc_n = [rt.zeros(ps), rt.zeros(ps)]

    def reset(self) -> None:
        ps = self.k.plane
        for pair, size in ((self.hist_c, 3 * ps), (self.acc, 5 * ps), (self.acc_n, ps)):
            for b in pair:
                self.rt.fill(b, 0.0, 4 * size)

    def end_frame(self) -> None:
        for pair in (self.hist_c, self.acc, self.acc_n):
            pair.reverse()


class SVGFFalcor(SVGF):
    name = "svgf-falcor"
    summary = "SVGF with the defaults NVIDIA Falcor's SVGFPass ships"
    params = _falcor_sources(with_defaults(SVGF_PARAMS, iterations=4, sigma_l=10.0, alpha=0.05,
                                           alpha_moments=0.2, feedback=1, depth_metric="fwidth",
                                           spatial_variance="falcor", split=False, emission=True))
