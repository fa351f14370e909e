"""GF: the guided filter (He et al. 2010) on path-traced illumination with G-buffer guides
(Bauszat et al. 2011), kernels in kernels/gf.cl; docs/GF.md.

Per frame: take out the emission, demodulate and temporally accumulate the 1-spp
illumination (alpha_min 0.2, the shared stage, as BMFR's input), build the guide planes from the noise-free feature
buffers, fit per (2r+1)^2 window the local linear model p ~ a.I + b, average the models
of the windows covering each pixel (q = mean(a).I + mean(b)), remodulate by albedo, add the
emission back and apply the shared TAA.
"""
from __future__ import annotations

import numpy as np

from .base import Denoiser, Param
from .cl import round_up
from denoisebench.core.errors import InputError
from .light import LightInputs, emission_param, light_needs
from .stages import TEMPORAL_PARAMS, History, launch_shape, temporal_for

GUIDE_GROUPS = (("normal", 3), ("depth", 1), ("position", 3), ("albedo", 3))
GUIDE_NAMES = tuple(g for g, _ in GUIDE_GROUPS)
BORDERS = ("truncate", "reflect")
SPLITS = ("none", "both", "indirect")

MAX_CHANNELS = 10  # all four guide groups

TUNING_SET = ("moving-light", "scenes/gallery.xml")
"""Scenes GF's tuned defaults were chosen on: in no default benchmark (docs/GF.md, "Defaults")."""
TUNED = ("best mean PSNR on the tuning set moving-light + scenes/gallery.xml (320x180, 16 frames, 64-spp "
         "references) over r in {1,2,3,4,6,8}, eps in {1e-4,1e-3,1e-2,1e-1}, guide in {normal+depth, "
         "normal+depth+albedo, normal+position}; docs/GF.md")
HSEG = 8           # 8-pixel chunks between restarts of the horizontal sliding sums (64 px)
VSEG = 32          # rows per work-item (and between restarts) of the vertical sliding sums
LOCAL_ROWS = 1     # work-group size of the horizontal passes (one row per work-item)
LOCAL_CHUNKS = 16  # work-group width, in 8-pixel chunks, of the vertical passes


def guide_channels(groups) -> int:
    """Number of guide planes for a set of guide groups."""
    chosen = set(groups)
    return sum(n for g, n in GUIDE_GROUPS if g in chosen)


class GuidedFilterCore:
    """The four guided-filter passes on planar device buffers.

    guide: `channels` planes, src: `colours` planes, dst: `colours` planes, all
    width*height. eps is in squared guide units (the regulariser added to the
    diagonal of the window covariance of the guide). border "truncate" averages
    over the part of each window inside the image (He et al.'s reference code);
    "reflect" mirrors with the edge sample repeated (OpenCV's BORDER_REFLECT,
    periodic, for any radius), which is what cv2.ximgproc.guidedFilter does.
    """

    def __init__(self, rt, width: int, height: int, *, channels: int, colours: int = 3,
                 radius: int = 8, eps: float = 1e-2, border: str = "truncate"):
        if not 1 <= channels <= MAX_CHANNELS:
            raise InputError(f"guided filter: {channels} guide channels; 1 to {MAX_CHANNELS} are supported")
        if not 1 <= colours <= 4:
            raise InputError(f"guided filter: {colours} input channels; 1 to 4 are supported")
        if radius < 0:
            raise InputError(f"guided filter: radius must be >= 0, not {radius}")
        if not eps >= 0 or not np.isfinite(eps):
            raise InputError(f"guided filter: eps must be finite and >= 0, not {eps}")
        if border not in BORDERS:
            raise InputError(f"guided filter: border must be one of {', '.join(BORDERS)}, not {border!r}")
        self.rt = rt
        self.width, self.height = int(width), int(height)
        self.channels, self.colours = int(channels), int(colours)
        self.radius, self.eps, self.border = int(radius), float(eps), border
        c, p = self.channels, self.colours
        self.n_sums = c + p + c * (c + 1) // 2 + c * p  # mean I, mean p, I_i I_j, I_i p_k
        self.n_ab = c * p + p
        n = self.width * self.height
        wc = (self.width + 7) // 8
        self.chunks = wc
        pocl = "portable computing language" in rt.device.platform.name.lower()
        defines = {"GF_C": c, "GF_P": p, "GF_HSEG": HSEG, "GF_VSEG": VSEG, "GF_VLOAD": int(not pocl)}
        self.k = {name: rt.kernel("gf", name, defines)
                  for name in ("gf_box_products", "gf_solve", "gf_box_h", "gf_output")}
        self.sums = rt.zeros(self.n_sums * self.height * wc * 8)
        self.ab = rt.zeros(self.n_ab * n)
        self.ab_sums = rt.zeros(self.n_ab * self.height * wc * 8)
        self._rows = ((round_up(self.height, LOCAL_ROWS),), (LOCAL_ROWS,))
        self._cols = ((round_up(wc, LOCAL_CHUNKS), -(-self.height // VSEG)), (LOCAL_CHUNKS, 1))

    def run(self, guide, src, dst, *, box: str = "box", solve: str = "solve", apply: str = "apply") -> None:
        """dst = guided filter of src with guide (stage names for the timings)."""
        geo = {"W": self.width, "H": self.height, "R": self.radius, "reflect": int(self.border == "reflect")}
        rows, cols, run = self._rows, self._cols, self.rt.launch
        run(box, self.k["gf_box_products"], *rows, I=guide, p=src, hs=self.sums, **geo)
        run(solve, self.k["gf_solve"], *cols, hs=self.sums, ab=self.ab, eps=self.eps, **geo)
        run(box, self.k["gf_box_h"], *rows, ab=self.ab, hab=self.ab_sums, **geo)
        run(apply, self.k["gf_output"], *cols, hab=self.ab_sums, I=guide, q=dst, **geo)


def _planar(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img, dtype=np.float32)
    if img.ndim == 2:
        img = img[:, :, None]
    return np.ascontiguousarray(np.moveaxis(img, 2, 0)).reshape(-1)


def guided_filter(rt, guide: np.ndarray, src: np.ndarray, radius: int, eps: float,
                  border: str = "reflect") -> np.ndarray:
    """Host convenience: guided filter of src ((H, W) or (H, W, P)) by guide ((H, W) or (H, W, C)).

    With border="reflect" this is cv2.ximgproc.guidedFilter(guide, src, radius, eps)
    for float32 images (same eps convention: squared guide units, images as given).
    """
    src = np.asarray(src, dtype=np.float32)
    guide = np.asarray(guide, dtype=np.float32)
    h, w = src.shape[:2]
    if guide.shape[:2] != (h, w):
        raise InputError(f"guided filter: guide is {guide.shape[1]}x{guide.shape[0]}, input {w}x{h}")
    c = 1 if guide.ndim == 2 else guide.shape[2]
    p = 1 if src.ndim == 2 else src.shape[2]
    core = GuidedFilterCore(rt, w, h, channels=c, colours=p, radius=radius, eps=eps, border=border)
    gbuf, sbuf, dbuf = rt.floats(c * w * h), rt.floats(p * w * h), rt.floats(p * w * h)
    rt.upload(gbuf, _planar(guide))
    rt.upload(sbuf, _planar(src))
    core.run(guide=gbuf, src=sbuf, dst=dbuf)
    out = np.empty((p, h, w), dtype=np.float32)
    rt.download(dbuf, out)
    out = np.moveaxis(out, 0, 2)
    return out[:, :, 0] if src.ndim == 2 else np.ascontiguousarray(out)


class GuidedFilter(Denoiser):
    name = "gf"
    summary = "Guided filter (He et al. 2010) of the accumulated illumination with G-buffer guides (Bauszat et al. 2011)"
    citation = ("K. He, J. Sun, X. Tang: Guided Image Filtering. ECCV 2010; "
                "P. Bauszat, M. Eisemann, M. Magnor: Guided Image Filtering for Interactive "
                "High-quality Global Illumination. Computer Graphics Forum 30(4) (EGSR), 2011")
    params = (
        Param("radius", 3, "window radius r in pixels (window (2r+1)^2)",
              source=TUNED, minimum=0, maximum=256, tuned_on=TUNING_SET),
        Param("eps", 1e-4, "regulariser added to the guide covariance, in squared guide units",
              source=TUNED, minimum=0.0, maximum=1e6, tuned_on=TUNING_SET),
        Param("guide", ("normal", "depth", "albedo"), "guide groups (a set; planes in canonical order "
              "normal, depth, position, albedo); depth and position are divided by the scene extent",
              source="Bauszat et al. 2011 use feature buffers as guides; the set: " + TUNED,
              choices=GUIDE_NAMES, tuned_on=TUNING_SET),
        Param("border", "truncate", "window at the image border: truncate (He et al.'s code) or "
              "reflect (OpenCV's BORDER_REFLECT)", source="He et al. 2010 reference code", choices=BORDERS),
        Param("accumulate", True, "temporally accumulate the demodulated illumination before filtering",
              source="same pre-accumulation as BMFR"),
        *TEMPORAL_PARAMS,
        Param("taa", True, "temporal anti-aliasing after remodulation", source="as BMFR and SVGF: weight 0.2"),
        Param("split", "none", "light paths: 'none' filters the whole illumination; 'both' filters direct and "
              "indirect separately (two accumulations and filters sharing the reprojection and guide, summed "
              "after remodulation; the filter is linear in its input, so this equals 'none' to rounding); "
              "'indirect' filters only the indirect light and passes the accumulated direct light "
              "(Bauszat et al. 2011); the split modes need the direct and indirect channels (and the "
              "emission, which emission=false instead filters with the direct light)",
              source="'indirect' is Bauszat et al. 2011's choice; 'none' had the best mean PSNR on the tuning set "
                     "moving-light + scenes/gallery.xml at the tuned r, eps, guide (tied with 'both'; docs/GF.md)",
              choices=SPLITS, tuned_on=TUNING_SET),
        emission_param(),
    )
    lacks_hint = " (split=none with emission=false filters the colour alone)"
    fallbacks = (("split", "none"), ("emission", False))

    @classmethod
    def needs(cls, values: dict) -> tuple[str, ...]:
        return light_needs(values["split"] != "none", values["emission"])

    def __init__(self, runtime, width, height, **params):
        super().__init__(runtime, width, height, **params)
        if not self.p.guide:
            raise InputError("gf.guide: at least one guide group is needed")
        self.temporal = self.keep(temporal_for(runtime, self.width, self.height, self.p))
        chosen = set(self.p.guide)
        self.channels = guide_channels(chosen)
        self.core = GuidedFilterCore(runtime, self.width, self.height, channels=self.channels, colours=3,
                                     radius=self.p.radius, eps=self.p.eps, border=self.p.border)
        defines = {f"GF_G_{g.upper()}": int(g in chosen) for g in GUIDE_NAMES}
        self.k_guide = runtime.kernel("gf", "gf_guide", {"GF_C": self.channels, **defines})
        gs, ls, _ = launch_shape(runtime, self.width, self.height)
        self._guide_shape = (gs, ls)
        n = self.width * self.height
        self.light = LightInputs(self.temporal, split=self.p.split != "none", emission=self.p.emission)
        # One accumulation and one filtered image per chain (two with split).
        self.hists = [self.keep(History(runtime, self.width, self.height)) for _ in range(self.light.count)]
        self.hist = self.hists[0]
        self.guide = runtime.zeros(self.channels * n)
        # Chains that are filtered (with split='indirect' the direct chain is only accumulated).
        self.spatial = [not (self.p.split == "indirect" and c == 0) for c in range(self.light.count)]
        self.filtered = [runtime.zeros(3 * n) if f else None for f in self.spatial]

    def _process(self, frame) -> np.ndarray:
        t = self.temporal
        # The shared ingest: sanitise, demodulate and reproject, and accumulate each chain.
        if self.p.accumulate:
            self.light.load(frame, self.hists, self.p.alpha_min)
            srcs = [h.out for h in self.hists]
        else:
            self.light.load(frame)
            srcs = list(self.light.chains)
        scale = t.extent if t.extent else 1.0
        cam = np.asarray(frame.camera_position, dtype=np.float64).reshape(3)
        if not np.isfinite(cam).all():
            cam = np.zeros(3)
        self.rt.launch("guide", self.k_guide, *self._guide_shape, normal=t.normal, position=t.position,
                       depth=t.depth, albedo=t.albedo, guide=self.guide, W=self.width, H=self.height,
                       inv_scale=1.0 / scale, cx=cam[0], cy=cam[1], cz=cam[2])
        results = []
        for src, dst in zip(srcs, self.filtered):
            if dst is not None:
                self.core.run(self.guide, src, dst)
            results.append(dst if dst is not None else src)
        return self.light.resolve(results, taa=self.p.taa)  # unused histories are swapped unread
