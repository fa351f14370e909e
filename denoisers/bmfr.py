"""BMFR: blockwise multi-order feature regression (Koskela et al., ACM TOG 2019).

Pipeline per frame (docs/BMFR.md): take out the emission, demodulate and temporally accumulate
the 1-spp illumination (alpha_min 0.2), per block of BS x BS pixels fit the accumulated colour as a
linear combination of feature buffers by an augmented Householder QR, evaluate the fit,
accumulate the fitted result a second time (alpha_min 0.1, same reprojection), remodulate
by albedo, add the emission back and apply TAA. With emission=false the emission is fitted
with the rest, as in the authors' code.
"""
from __future__ import annotations

import numpy as np

from .base import Denoiser, Param
from .cl import round_up
from denoisebench.core.errors import InputError
from .light import LightInputs, emission_param, light_needs
from .stages import TAA_SPACES, TEMPORAL_PARAMS, History, temporal_for

# The authors' table of block-grid offsets (maZZZu/bmfr, opencl/bmfr.cl BLOCK_OFFSETS),
# indexed by frame mod 16, for 32-pixel blocks; scaled by block_size / 32 for other sizes.
BLOCK_OFFSETS = (
    (-14, -14), (4, -6), (-8, 14), (8, 0), (-10, -8), (2, 12), (12, -12), (-10, 0),
    (12, 14), (-8, -16), (6, 6), (-2, -2), (6, -14), (-16, 12), (14, -4), (-6, 4),
)

# Feature groups in their canonical column order: (name, columns, scaled per block, noised).
FEATURE_GROUPS = (
    ("constant", 1, False, False),
    ("normal", 3, False, True),
    ("position", 3, True, True),
    ("position2", 3, True, True),
    ("depth", 1, True, True),
    ("albedo", 3, False, True),
)
FEATURE_NAMES = tuple(g[0] for g in FEATURE_GROUPS)
PAPER_FEATURES = ("constant", "normal", "position", "position2")


def feature_columns(features) -> list[tuple[str, bool, bool]]:
    """(column label, scaled, noised) for each feature column, in canonical order."""
    chosen = set(features)
    cols = []
    for name, n, scaled, noised in FEATURE_GROUPS:
        if name in chosen:
            for i in range(n):
                cols.append((f"{name}{'xyz'[i] if n == 3 else ''}", scaled, noised))
    return cols


class BlockGrid:
    """Block geometry: (ceil(W/BS)+1) x (ceil(H/BS)+1) blocks whose origin moves per frame."""

    def __init__(self, width: int, height: int, block_size: int, offsets: bool = True):
        self.width, self.height, self.bs = int(width), int(height), int(block_size)
        self.offsets = bool(offsets)
        self.nbx = -(-self.width // self.bs) + 1
        self.nby = -(-self.height // self.bs) + 1
        self.count = self.nbx * self.nby

    def origin(self, frame: int) -> tuple[int, int]:
        """Top-left pixel of block 0 (negative: the grid starts half a block plus offset out)."""
        dx, dy = BLOCK_OFFSETS[frame % len(BLOCK_OFFSETS)] if self.offsets else (0, 0)
        half = self.bs // 2
        return -half + dx * self.bs // 32, -half + dy * self.bs // 32

    def describe(self) -> dict:
        return {"block_size": self.bs, "offsets": self.offsets,
                "source": "BMFR's grid and offset table (denoisers/bmfr.py)"}


class BMFRKernels:
    """Device buffers and launches of the three BMFR-specific kernels (features, fit, weighted sum)."""

    LOCAL = 1  # per-block kernels: one work-item (one block) per work-group, docs/PERFORMANCE.md
    ROW_LOCAL = 8  # per-image-row kernel (weighted sum): image rows per work-group

    def __init__(self, rt, width: int, height: int, *, block_size: int = 32,
                 features=PAPER_FEATURES, offsets: bool = True):
        self.rt = rt
        self.width, self.height = int(width), int(height)
        self.grid = BlockGrid(width, height, block_size, offsets)
        self.columns = feature_columns(features)
        nf = len(self.columns)
        self.nf = nf
        scaled = sum(1 << c for c, col in enumerate(self.columns) if col[1])
        noised = sum(1 << c for c, col in enumerate(self.columns) if col[2])
        chosen = set(features)
        nb, bp = self.grid.count, self.grid.bs ** 2
        self.defines = {
            "W": self.width, "H": self.height, "BS": self.grid.bs,
            "NBX": self.grid.nbx, "NBY": self.grid.nby, "NF": nf,
            "SCALED_MASK": scaled, "NOISE_MASK": noised,
            **{f"F_{g[0].upper()}": int(g[0] in chosen) for g in FEATURE_GROUPS},
        }
        self.A = rt.floats(nb * (nf + 3) * bp)
        self.minmax = rt.zeros(nb * nf * 2)
        self.weights = rt.zeros(nb * 3 * nf)
        self.diag = rt.zeros(nb * nf)
        self.status = rt.zeros(nb, np.int32)
        self.defines["CH"] = min(128, bp)  # rows per TSQR chunk of the fit
        self.k_features = rt.kernel("bmfr", "bmfr_features", self.defines)
        self.k_fit = rt.kernel("bmfr", "bmfr_fit", self.defines)
        self.k_sum = rt.kernel("bmfr", "bmfr_weighted_sum", self.defines)

    def _gsize(self):
        return (round_up(self.grid.count, self.LOCAL),), (self.LOCAL,)

    def features(self, illum, normal, position, depth, albedo, frame: int, eps: float, stage="features"):
        """Build the block matrices: gather the (mirrored) pixels, then scale and add noise."""
        ox, oy = self.grid.origin(frame)
        g, l = self._gsize()
        self.rt.launch(stage, self.k_features, g, l, illum=illum, normal=normal, position=position, depth=depth,
                       albedo=albedo, A=self.A, minmax=self.minmax, ox=ox, oy=oy, frame=frame & 0xFFFFFFFF, eps=eps)

    def fit(self, stage="fit"):
        g, l = self._gsize()
        self.rt.launch(stage, self.k_fit, g, l, A=self.A, weights=self.weights, diag=self.diag, status=self.status)

    def weighted_sum(self, illum, normal, position, depth, albedo, out, frame: int, stage="weighted_sum"):
        ox, oy = self.grid.origin(frame)
        g, l = (round_up(self.height, self.ROW_LOCAL),), (self.ROW_LOCAL,)
        self.rt.launch(stage, self.k_sum, g, l, illum=illum, normal=normal, position=position, depth=depth,
                       albedo=albedo, weights=self.weights, minmax=self.minmax, status=self.status, out=out, ox=ox,
                       oy=oy)

    # ---- host views, for tests and diagnostics ---------------------------------------
    def _get(self, buf, n, dtype=np.float32):
        a = np.empty(n, dtype)
        self.rt.cl.enqueue_copy(self.rt.queue, a, buf, is_blocking=True)
        return a

    def host_matrix(self) -> np.ndarray:
        """(blocks, NC, BP): the block matrices as they are now in A."""
        nb, bp = self.grid.count, self.grid.bs ** 2
        return self._get(self.A, nb * (self.nf + 3) * bp).reshape(nb, self.nf + 3, bp)

    def host_weights(self) -> np.ndarray:
        return self._get(self.weights, self.grid.count * 3 * self.nf).reshape(self.grid.count, 3, self.nf)

    def host_minmax(self) -> np.ndarray:
        return self._get(self.minmax, self.grid.count * self.nf * 2).reshape(self.grid.count, self.nf, 2)

    def host_diag(self) -> np.ndarray:
        return self._get(self.diag, self.grid.count * self.nf).reshape(self.grid.count, self.nf)

    def host_status(self) -> np.ndarray:
        return self._get(self.status, self.grid.count, np.int32)


class BMFR(Denoiser):
    name = "bmfr"
    summary = "Blockwise multi-order feature regression (Koskela et al. 2019), per-block Householder QR"
    citation = ("M. Koskela, K. Immonen, M. Mäkitalo, A. Foi, T. Viitanen, P. Jääskeläinen, H. Kultala, "
                "J. Takala: Blockwise Multi-Order Feature Regression for Real-Time Path-Tracing "
                "Reconstruction. ACM Transactions on Graphics 38(5), 2019")
    params = (
        Param("block_size", 32, "block edge in pixels (blocks are non-overlapping)",
              source="Koskela et al. 2019 (32x32 blocks); authors' code: BLOCK_EDGE_LENGTH 32", choices=(16, 32, 64)),
        Param("epsilon", 0.01, "amplitude of the uniform noise added to non-constant feature columns",
              source="authors' code (maZZZu/bmfr): NOISE_AMOUNT 1e-2", minimum=0.0, maximum=1.0),
        *TEMPORAL_PARAMS,  # alpha_min: the pre-accumulation's
        Param("alpha_min_post", 0.1, "minimum blend weight of the new frame in the post-accumulation",
              source="authors' code: SECOND_BLEND_ALPHA 0.1", minimum=0.0, maximum=1.0),
        Param("features", PAPER_FEATURES, "feature groups fitted (a set; columns in canonical order)",
              source="paper eq. 8: 1, normal, world position, world position squared", choices=FEATURE_NAMES),
        Param("block_offsets", True, "move the block grid every frame by the authors' 16-entry offset table",
              source="authors' code: BLOCK_OFFSETS"),
        Param("taa", True, "temporal anti-aliasing after remodulation",
              source="Koskela et al. 2019 pipeline; authors' code: taa kernel, TAA_BLEND_ALPHA 0.2"),
        Param("taa_space", "tonemapped", "TAA domain: 'tonemapped' x/(1+x), 3x3 box clamp, linear HDR out (as SVGF "
              "and GF); 'authors' the authors' LDR clamp(x^(1/2.2), 0, 1) with the mean of the box and cross "
              "bounds, decoded with ^2.2 (values above 1 are lost, as in their LDR output)",
              source="authors' code: accumulate_filtered_data tone map and taa kernel (docs/BMFR.md, TAA)",
              choices=TAA_SPACES),
        emission_param(),
    )
    lacks_hint = " (emission=false filters the colour alone, as the authors' code does)"
    fallbacks = (("emission", False),)
    published_ratios = {"svgf": (1 / 1.8, "device-dependent: the BMFR paper's 1.8× (SVGF / BMFR, i.e. BMFR / SVGF "
                                          "= 0.56) was measured on a GPU")}

    @classmethod
    def block_grid(cls, values: dict, width: int, height: int) -> BlockGrid:
        return BlockGrid(width, height, int(values["block_size"]), bool(values["block_offsets"]))

    @classmethod
    def needs(cls, values: dict) -> tuple[str, ...]:
        return light_needs(False, values["emission"])

    def __init__(self, runtime, width, height, **params):
        super().__init__(runtime, width, height, **params)
        if not self.p.features:
            raise InputError("bmfr.features: at least one feature group is needed")
        self.temporal = self.keep(temporal_for(runtime, self.width, self.height, self.p, taa_space=self.p.taa_space))
        self.light = LightInputs(self.temporal, split=False, emission=self.p.emission)
        self.kern = BMFRKernels(runtime, self.width, self.height, block_size=self.p.block_size,
                                features=self.p.features, offsets=self.p.block_offsets)
        n = self.width * self.height
        self.hist_pre = self.keep(History(runtime, self.width, self.height))
        self.hist_post = self.keep(History(runtime, self.width, self.height))
        self.fitted = runtime.zeros(3 * n)

    def _process(self, frame) -> np.ndarray:
        t, k = self.temporal, self.kern
        self.light.load(frame, self.hist_pre, self.p.alpha_min)
        gbuf = (t.normal, t.position, t.depth, t.albedo)
        k.features(self.hist_pre.out, *gbuf, frame=self.frame_index, eps=self.p.epsilon)
        k.fit()
        k.weighted_sum(self.hist_pre.out, *gbuf, self.fitted, frame=self.frame_index)
        # The post-accumulation on the same taps, remodulation, the emission and the TAA input in one pass.
        return self.light.resolve([self.fitted], self.hist_post, self.p.alpha_min_post, taa=self.p.taa)
