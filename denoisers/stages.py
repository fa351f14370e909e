"""Shared temporal stages used by every temporal denoiser (kernels in kernels/stages.cl).

One frame through them, in two fused passes (plus TAA's)::

    t.load(frame, hist, alpha_min)   # sanitise NaN/Inf, demodulate, reproject,
                                     # accumulate into hist                    stage 'ingest'
    ...method-specific kernels on hist.out...
    img = t.resolve(result, taa=True)  # (accumulate,) remodulate, TAA,
                                     # interleave          stages 'resolve', 'taa', 'output', 'download'
    # the Denoiser base then ends the frame: hist.swap(), t.end_frame()

The passes are declared as `Ingest`, `Resolve` and `TAA` (their ports, as
Falcor's reflect()); `Temporal` wires them and owns the buffers between them.
Each pass reads its inputs once and writes only what later stages read: on
CPUs the shared stages are bound by memory traffic (docs/PERFORMANCE.md).
`download_rgb` is the resolve kernel as a single step.

Conventions (docs/ARCHITECTURE.md has the full derivations):

* Device buffers are planar float32, plane c of an N-pixel image at offset c*N.
* Demodulation divides by A = max(albedo, DEMOD_EPS) per channel, with A = 1
  where the albedo is all zero (misses); remodulation multiplies by the same A,
  so remodulate(demodulate(c)) == c.
* Reprojection treats a history pixel as an estimate of its pixel's area,
  centred at (x + 0.5, y + 0.5): the accumulated history mixes many jitter
  offsets. The current pixel's world point (sampled at x + 0.5 + jitter) is
  projected with the previous world_to_clip to px_prev; the current pixel
  centre therefore maps to px_prev - jitter, and the bilinear footprint's
  top-left tap is floor(px_prev - jitter - 0.5). A static camera with any
  jitter reprojects every pixel onto itself with weight 1.
* Limits are on squared distances. pos_limit None derives one from the scene
  extent (`default_pos_limit`), so the same scene in millimetres and in metres
  accepts the same taps.

Buffer attributes (color, normal, ...) are swapped between frames: read them
from this object every frame rather than keeping the handles.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np

from denoisebench.core.conventions import DEMOD_EPS, NORMAL_LIMIT, default_pos_limit, scene_extent

from .base import Param
from .cl import Runtime, round_up
from denoisebench.core.errors import InputError

ALPHA_MIN = 0.2
"""Smallest new-frame weight of the temporal accumulation (BMFR authors' code, maZZZu/bmfr: BLEND_ALPHA)."""

TEMPORAL_PARAMS = (
    Param("alpha_min", ALPHA_MIN, "smallest new-frame weight of the temporal accumulation of the demodulated "
          "colour: a = max(1/(n+1), alpha_min)", source="BMFR authors' code (maZZZu/bmfr): BLEND_ALPHA 0.2",
          minimum=0.0, maximum=1.0),
    Param("pos_limit", 0.0, "squared world-position distance limit for history taps; 0 derives it from the "
          "scene extent (docs/ARCHITECTURE.md)",
          source="BMFR authors' code: POSITION_LIMIT_SQUARED, set per scene (0.0016 for ~10 m scenes)", minimum=0.0,
          maximum=1e30),
    Param("normal_limit", NORMAL_LIMIT, "squared normal-vector distance limit for history taps (4 accepts any: "
          "unit normals are at most 2 apart)",
          source="BMFR authors' code: NORMAL_LIMIT_SQUARED (0.25 for Sponza)", minimum=0.0, maximum=4.0),
)
"""The reprojection and accumulation parameters of every method built on the shared accumulation."""


def temporal_for(rt: Runtime, width: int, height: int, p, **kw) -> Temporal:
    """A Temporal with the TEMPORAL_PARAMS values of a denoiser's resolved parameters `p`."""
    return Temporal(rt, width, height, pos_limit=p.pos_limit or None, normal_limit=p.normal_limit, **kw)


LIGHT_CHANNELS = {"colour": (), "emission": ("emission",), "split": ("emission", "direct", "indirect"),
                  "split_filtered": ("indirect",)}
"""What `Temporal.load(light=...)` feeds the filter (denoisers/light.py) and the optional frame channels it
reads: the colour; colour - emission; direct and indirect as two chains (the emission added back by resolve);
colour - indirect and indirect as two chains (the emission filtered with the direct light)."""

LIGHT_MODES = {"colour": 0, "emission": 1, "split": 2, "split_filtered": 3}
"""The ingest kernel's LIGHT define of each mode."""

SPLIT_MODES = ("split", "split_filtered")

DEPTH_LIMIT = 10.0
"""SVGF's depth test: |z_prev - z| <= DEPTH_LIMIT * (fwidth(z) + depth_eps) (Schied et al. 2017)."""

DEPTH_EPS_FRACTION = 1e-3
"""depth_eps = DEPTH_EPS_FRACTION * extent: SVGF's 1e-2 scene units for a 10 m scene."""

TAA_ALPHA = 0.2
"""New-frame weight of TAA (BMFR and SVGF both use 0.2)."""

TAA_SPACES = ("tonemapped", "authors")
"""TAA's domain: x/(1+x) with a 3x3 box clamp, or the BMFR authors' LDR clamp(x^(1/2.2), 0, 1) with
the mean of the box and cross bounds (docs/BMFR.md, TAA)."""

FALCOR_MIN_TAP_WEIGHT = 0.01
"""Falcor's SVGFReproject: the bilinear weight of the passing taps must reach 0.01, else the 3x3 fallback."""

GUARDED_LOCAL = (64, 1)
"""Work-group shape when a row is wider than the device's largest work-group."""


SEGMENT_LOCAL = 64
"""Work-group width of the per-pixel (seg = 1) form of the shared kernels on GPUs."""


def segment_shape(rt: Runtime, width: int, height: int) -> tuple[tuple, tuple, int]:
    """(global, local, seg) for the shared kernels: work-item (gx, y) handles pixels
    [gx*seg, gx*seg + seg) of row y.

    On a CPU device one work-item per row (seg = width): the row loop is what
    LLVM vectorises, with the bilinear taps as scalar loads into vector lanes
    (2-4x faster on PoCL than one work-item per pixel, whose taps stay scalar).
    Elsewhere one work-item per pixel in guarded groups of SEGMENT_LOCAL.
    """
    if rt.is_cpu:
        return (1, height), (1, 1), width
    lw = max(1, min(SEGMENT_LOCAL, int(rt.device.max_work_group_size)))
    return (round_up(width, lw), height), (lw, 1), 1


def launch_shape(rt: Runtime, width: int, height: int) -> tuple[tuple, tuple, bool]:
    """(global, local, exact) for the per-pixel kernels.

    One work-group per image row with the global size equal to the image size
    measured fastest on PoCL (no bounds test, whole rows vectorised); rows wider
    than the device's work-group limit fall back to guarded 64x1 groups.
    """
    if width <= int(rt.device.max_work_group_size):
        return (width, height), (width, 1), True
    return (round_up(width, GUARDED_LOCAL[0]), height), GUARDED_LOCAL, False


class History:
    """A persistent accumulated RGB image (3 planes) with its per-pixel history length."""

    channels = 3

    def __init__(self, rt: Runtime, width: int, height: int):
        self.rt = rt
        self.width, self.height = int(width), int(height)
        n = self.width * self.height
        self.prev = rt.zeros(self.channels * n)
        self.out = rt.zeros(self.channels * n)
        self.prev_len = rt.zeros(n)
        self.out_len = rt.zeros(n)

    def swap(self) -> None:
        """This frame's result becomes the history read by the next accumulate()."""
        self.prev, self.out = self.out, self.prev
        self.prev_len, self.out_len = self.out_len, self.prev_len

    def end_frame(self) -> None:
        self.swap()

    def reset(self) -> None:
        """Forget the history: zero lengths make the next accumulate() take the new sample alone."""
        n = self.width * self.height
        for buf, size in ((self.prev, self.channels * n), (self.out, self.channels * n),
                          (self.prev_len, n), (self.out_len, n)):
            self.rt.fill(buf, 0.0, 4 * size)


# The camera block `ingest` reads (`mats`): name -> (offset, floats). The kernel gets the offsets
# as MATS_<name> defines, so the layout is written here only.
MATS_LAYOUT = {"PREV": (0, 16),  # last frame's world-to-clip, row-major
               "INV": (16, 16),  # this frame's clip-to-world
               "CAM": (32, 3),  # camera position
               "JIT": (35, 2)}  # this frame's subpixel jitter
MATS_SIZE = 37
MATS_DEFINES = {f"MATS_{k}": v[0] for k, v in MATS_LAYOUT.items()}


def stages_kernel(rt: Runtime, name: str, defines: dict | None = None):
    """A kernel of stages.cl, built with the camera-block layout."""
    return rt.kernel("stages", name, {**MATS_DEFINES, **(defines or {})})


@dataclass(frozen=True)
class Port:
    """A named buffer a pass reads or writes: the kernel argument it binds, planes of W*H values
    (plus `pad` values on each side), the element type."""

    name: str
    planes: int
    dtype: str = "float32"
    doc: str = ""
    pad: bool = False


class Pass:
    """A shared pass: one kernel of stages.cl with its declared ports (as Falcor's reflect()).

    test_stages checks the declaration against the kernel's own argument info, so it cannot drift
    from the .cl signature; Temporal wires the passes and owns the buffers between them."""

    kernel: ClassVar[str] = ""
    inputs: ClassVar[tuple[Port, ...]] = ()
    outputs: ClassVar[tuple[Port, ...]] = ()

    @classmethod
    def reflect(cls) -> dict:
        return {"kernel": cls.kernel, "inputs": [asdict(p) for p in cls.inputs],
                "outputs": [asdict(p) for p in cls.outputs]}


def _hist_ports(prefix: str) -> tuple[tuple[Port, ...], tuple[Port, ...]]:
    return ((Port(prefix + "prev", 3, doc="last frame's accumulation"),
             Port(prefix + "prev_len", 1, doc="its history length")),
            (Port(prefix + "out", 3, doc="this frame's accumulation"),
             Port(prefix + "out_len", 1, doc="its history length")))


_TAPS = (Port("tap_x0", 1, "int32", "top-left tap of the 2x2 footprint in the previous frame"),
         Port("tap_y0", 1, "int32"), Port("tap_w", 4, doc="renormalised weights of the accepted taps"),
         Port("accepted", 1, doc="1.0 where any tap was accepted"))


class Ingest(Pass):
    """Sanitise the frame, demodulate the light-path chains, reproject, accumulate (load())."""

    kernel = "ingest"
    inputs = (Port("in_color", 3, "float32 host", "the frame's colour"), Port("in_albedo", 3, "float32 host"),
              Port("in_normal", 3, "float32 host"), Port("in_position", 3, "float32 host"),
              Port("in_depth", 1, "float32 host"),
              Port("in_a", 3, "float32 host", "emission (light='emission') or direct (light='split')"),
              Port("in_b", 3, "float32 host", "indirect (the split modes)"),
              Port("mats", MATS_SIZE, "float32 block", "the camera block (MATS_LAYOUT)"),
              Port("prev_position", 3), Port("prev_normal", 3), Port("prev_depth", 1),
              *_hist_ports("hist0_")[0], *_hist_ports("hist1_")[0])
    outputs = (Port("color", 3, doc="sanitised colour (color=True)"), Port("albedo", 3), Port("normal", 3),
               Port("position", 3), Port("depth", 1), Port("chain0", 3, doc="first demodulated chain"),
               Port("chain1", 3, doc="second chain (split modes)"), *_TAPS,
               Port("prev_x", 1, doc="continuous position in the previous frame; < 0 when not reprojectable"),
               Port("prev_y", 1), *_hist_ports("hist0_")[1], *_hist_ports("hist1_")[1])


class Resolve(Pass):
    """Accumulate, remodulate, add the second chain and the emission, write TAA's input or interleave."""

    kernel = "resolve"
    inputs = (Port("src", 3, doc="the method's result (demodulated unless modulate=False)"),
              Port("src1", 3, doc="a second chain"), Port("emission", 3, "float32 host"), Port("albedo", 3),
              *_TAPS, *_hist_ports("hist_")[0])
    outputs = (*_hist_ports("hist_")[1], Port("rgb", 3, doc="linear RGB (TAA's input)"),
               Port("ycc", 3, doc="TAA's tonemapped YCoCg input", pad=True),
               Port("out", 3, doc="interleaved RGB for the download"))


class TAA(Pass):
    """The TAA pass and its state: the history it blends into and whether that history is valid.

    YCoCg 3x3 neighbourhood clamp, new-frame weight alpha, bilinear history at (prev_x, prev_y),
    on tonemapped values (`space`) decoded afterwards."""

    kernel = "taa"
    inputs = (Port("src", 3, doc="linear RGB from resolve"), Port("ycc", 3, pad=True),
              Port("hist_prev", 3, doc="last frame's TAA output, tonemapped"),
              Port("prev_x", 1), Port("prev_y", 1))
    outputs = (Port("out", 3, doc="this frame's output, linear"), Port("hist_next", 3, doc="the next history"))

    def __init__(self, rt: Runtime, width: int, height: int, *, alpha: float = TAA_ALPHA,
                 space: str = "tonemapped"):
        n = int(width) * int(height)
        self.alpha = float(alpha)
        self.space = space
        self.pad = int(width) + 1
        self.src = rt.zeros(3 * n)
        self.ycc = rt.zeros(3 * n + 2 * self.pad)
        self.out = rt.zeros(3 * n)
        self.history = rt.zeros(3 * n)  # read this frame
        self.next = rt.zeros(3 * n)  # written this frame, the history after end_frame()
        self.k = stages_kernel(rt, "taa", {"TAA_AUTHORS": space == "authors"})
        self.reset()

    def reset(self) -> None:
        self.valid = False  # `history` holds the last frame's output, aligned by this frame's prev_x/prev_y
        self.ran = False

    def end_frame(self) -> None:
        if self.ran:
            self.history, self.next = self.next, self.history
        self.valid, self.ran = self.ran, False


class Temporal:
    """Per-denoiser shared state: the current frame's inputs on the device, the previous
    frame's G-buffer and camera, the reprojection taps, and the TAA history.

    Buffers valid after load(): albedo, normal, position (3 planes each, sanitised:
    non-finite -> 0, colour and albedo clamped at 0; a G-buffer sample with any
    non-finite component becomes a miss), depth (1 plane); `chains` (illum, and
    illum1 with light="split"): each chain's demodulated input, stored when load()
    does not accumulate it; color (the sanitised colour) only with load(color=True).
    After load(reproject=True): tap_x0, tap_y0 (int32 planes, top-left tap of the 2x2
    footprint in the previous frame), tap_w (4 planes of renormalised weights of
    the accepted taps, k = 0:(x0,y0) 1:(x0+1,y0) 2:(x0,y0+1) 3:(x0+1,y0+1), all 0
    when nothing was accepted), accepted (1.0 / 0.0), prev_x, prev_y (the
    current pixel's continuous position in the previous frame, pixel x covering
    [x, x+1): bilinear taps at floor(prev_x - 0.5); < 0 when not reprojectable).
    Previous frame (after one end_frame()): prev_normal, prev_position, prev_depth.
    gsize, lsize: a launch shape for a method's own per-pixel kernels (`launch_shape`);
    exact is True when gsize equals the image size (no bounds test needed then).
    The shared kernels themselves run in row segments (`segment_shape`).
    """

    def __init__(self, rt: Runtime, width: int, height: int, *, pos_limit: float | None = None,
                 normal_limit: float = NORMAL_LIMIT, depth_test: bool = False, demod_eps: float = DEMOD_EPS,
                 depth_limit: float = DEPTH_LIMIT,
                 taa_alpha: float = TAA_ALPHA, min_tap_weight: float = 0.0, taa_space: str = "tonemapped"):
        if taa_space not in TAA_SPACES:
            raise InputError(f"taa_space must be one of {', '.join(TAA_SPACES)}, not {taa_space!r}")
        if pos_limit is not None and not pos_limit > 0:
            raise InputError(f"pos_limit must be positive, not {pos_limit!r}")
        self.rt = rt
        self.width, self.height = int(width), int(height)
        self.n = n = self.width * self.height
        self.pos_limit_param = pos_limit
        self.normal_limit = float(normal_limit)
        self.depth_test = bool(depth_test)
        self.depth_limit = float(depth_limit)
        self.min_tap_weight = float(min_tap_weight)
        self.demod_eps = float(demod_eps)
        self.taa_space = taa_space
        self.gsize, self.lsize, self.exact = launch_shape(rt, self.width, self.height)
        self._sgsize, self._slsize, self._seg = segment_shape(rt, self.width, self.height)

        self._in: dict = {}  # the frame's arrays on the device: copies, or on CPUs the arrays themselves
        self.color = rt.zeros(3 * n)
        self.albedo = rt.zeros(3 * n)
        self.illum = rt.zeros(3 * n)
        self.illum1 = None  # the second chain, allocated by the first load(light="split")
        self.normal, self.prev_normal = rt.zeros(3 * n), rt.zeros(3 * n)
        self.position, self.prev_position = rt.zeros(3 * n), rt.zeros(3 * n)
        self.depth, self.prev_depth = rt.zeros(n), rt.zeros(n)
        self.tap_x0 = rt.zeros(n, np.int32)
        self.tap_y0 = rt.zeros(n, np.int32)
        self.tap_w = rt.zeros(4 * n)
        self.accepted = rt.zeros(n)
        self.prev_x = rt.zeros(n)
        self.prev_y = rt.zeros(n)
        self.taa = TAA(rt, self.width, self.height, alpha=taa_alpha, space=taa_space)
        self._interleaved = rt.floats(3 * n)
        self._mats = rt.zeros(MATS_SIZE)
        self._light = "colour"
        self._loaded: set = set()
        self.reset()

    # ---- state -------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous frame and the TAA history (next frame is a first frame)."""
        self._has_prev = False
        self.taa.reset()
        self._frame = None
        self._prev_w2c = None
        self.extent: float | None = None
        self.pos_limit: float | None = self.pos_limit_param
        self.depth_eps: float = 0.0

    @property
    def has_previous(self) -> bool:
        return self._has_prev

    @property
    def chains(self) -> list:
        """Each chain's demodulated input as load() stored it (one, or two with light="split")."""
        return [self.illum, self.illum1] if self._light in SPLIT_MODES else [self.illum]

    def _launch(self, stage: str, kernel, **args):
        """A row-loop launch over the frame: W, H and the rows per work-item are added to the
        arguments, which are bound by their .cl names (buffers left out get the dummy)."""
        return self.rt.launch(stage, kernel, self._sgsize, self._slsize,
                              W=self.width, H=self.height, seg=self._seg, **args)

    # ---- stages ------------------------------------------------------------------
    def load(self, frame, hist=None, alpha_min: float = 0.0, *, reproject: bool = True, light: str = "colour",
             color: bool = False, demodulate: bool = True, stage: str = "ingest") -> None:
        """One pass over the frame: sanitise, demodulate, reproject, accumulate.

        light: what the chains are (LIGHT_CHANNELS): the colour, colour - emission,
        direct and indirect (two chains), or colour - indirect and indirect (two
        chains); each divided by the albedo term.
        reproject: this frame's taps into the previous frame (all rejected on a first
        frame). hist: a History, or one per chain, to blend the chains into:
        hist.out = (1-a) * bilinear(hist.prev) + a * chain with a = max(1/(n+1),
        alpha_min), n the rounded, renormalised bilinear history length (0 where
        nothing was accepted, so a = 1), hist.out_len = n + 1; the chains are then not
        stored. demodulate=False stores no chain; color=True stores the sanitised
        colour. Does not swap hist.
        """
        if light not in LIGHT_CHANNELS:
            raise ValueError(f"light must be one of {', '.join(LIGHT_CHANNELS)}, not {light!r}")
        count = 2 if light in SPLIT_MODES else 1
        hists = [] if hist is None else [hist] if isinstance(hist, History) else list(hist)
        if hists and len(hists) != count:
            raise ValueError(f"{len(hists)} histories for {count} chains")
        if hists and not reproject:
            raise ValueError("accumulating needs the reprojection")
        for h in hists:
            self._check_hist(h)
        shapes = {"color": (self.height, self.width, 3), "albedo": (self.height, self.width, 3),
                  "normal": (self.height, self.width, 3), "position": (self.height, self.width, 3),
                  "depth": (self.height, self.width)}
        shapes.update({key: (self.height, self.width, 3) for key in LIGHT_CHANNELS[light]})
        arrays = {}
        for key, shape in shapes.items():
            a = getattr(frame, key, None)
            if a is None:
                raise InputError(f"frame {frame.index}: no {key} channel (the sequence lacks it)")
            a = np.asarray(a, dtype=np.float32)
            if a.shape != shape:
                raise InputError(f"frame {frame.index}: {key} has shape {a.shape}, the denoiser was built for "
                                 f"{self.width}x{self.height} and expects {shape}")
            arrays[key] = a
        i = self._inputs(arrays)
        self._loaded = set(arrays)
        if self.extent is None:
            self.extent = scene_extent(frame.position, frame.depth)
            if self.extent is not None:
                if self.pos_limit_param is None:
                    self.pos_limit = default_pos_limit(self.extent, self.width, self.height)
                self.depth_eps = DEPTH_EPS_FRACTION * self.extent
        self._frame = frame
        self.taa.ran = False
        self._light = light
        if count == 2 and self.illum1 is None:
            self.illum1 = self.rt.zeros(3 * self.n)
        has_prev, sky = self._upload_cameras(frame) if reproject else (0, 0)
        store = demodulate and not hists
        defines = {"REPROJECT": reproject, "DEPTH_TEST": self.depth_test and reproject, "LIGHT": LIGHT_MODES[light],
                   "ACCUMULATE": bool(hists), "STORE_COLOR": color, "STORE_CHAINS": store}
        args = dict(eps=self.demod_eps, in_color=i["color"], in_albedo=i["albedo"], in_normal=i["normal"],
                    in_position=i["position"], in_depth=i["depth"], albedo=self.albedo, normal=self.normal,
                    position=self.position, depth=self.depth, has_prev=has_prev, sky=sky, mats=self._mats,
                    pos_limit=self.pos_limit or 0.0, normal_limit=self.normal_limit,
                    depth_limit=self.depth_limit, depth_eps=self.depth_eps, min_weight=self.min_tap_weight,
                    alpha_min=alpha_min)
        if light in ("split", "emission"):
            args["in_a"] = i["direct" if light == "split" else "emission"]
        if count == 2:
            args["in_b"] = i["indirect"]
        if color:
            args["color"] = self.color
        if store:
            args["chain0"] = self.illum
            if count == 2:
                args["chain1"] = self.illum1
        if reproject:
            args.update(prev_position=self.prev_position, prev_normal=self.prev_normal, prev_depth=self.prev_depth,
                        tap_x0=self.tap_x0, tap_y0=self.tap_y0, tap_w=self.tap_w, accepted=self.accepted,
                        prev_x=self.prev_x, prev_y=self.prev_y)
        for k, h in enumerate(hists):
            args.update(self._hist_args(h, f"hist{k}_"))
        self._launch(stage, stages_kernel(self.rt, "ingest", defines), **args)

    @staticmethod
    def _hist_args(h: History, prefix: str) -> dict:
        return {prefix + "prev": h.prev, prefix + "prev_len": h.prev_len, prefix + "out": h.out,
                prefix + "out_len": h.out_len}

    def _inputs(self, arrays: dict) -> dict:
        """The frame's arrays as device buffers, kept until the next load.

        On a CPU device the kernels read the host arrays in place (CL_MEM_USE_HOST_PTR):
        measured faster than the upload copy and than mapping (docs/PERFORMANCE.md).
        Elsewhere a copy (stage 'upload').
        """
        if self.rt.is_cpu:
            if self._in:
                self.rt.queue.finish()  # the last frame's kernels may still read the arrays released here
            self._in = {key: self.rt.host_buffer(a) for key, a in arrays.items()}
            return self._in
        for key, a in arrays.items():
            buf = self._in.get(key)
            if buf is None or buf.size != a.nbytes:
                buf = self._in[key] = self.rt.buffer(a.nbytes)
            self.rt.upload(buf, a)
        return self._in

    def _upload_cameras(self, f) -> tuple[int, int]:
        """The reprojection's matrices; returns (has_prev, sky) for the kernel."""
        w2c = np.asarray(f.world_to_clip, dtype=np.float64).reshape(4, 4)
        jit = np.asarray(f.jitter, dtype=np.float64).reshape(2)
        has_prev = self._has_prev and self.pos_limit is not None
        prev = self._prev_w2c if self._prev_w2c is not None else np.eye(4)
        try:
            inv = np.linalg.inv(w2c)
            sky = bool(np.isfinite(inv).all())
        except np.linalg.LinAlgError:
            inv, sky = np.eye(4), False
        cam = np.asarray(f.camera_position, dtype=np.float64).reshape(3)
        mats = np.zeros(MATS_SIZE, dtype=np.float32)
        for key, v in (("PREV", prev), ("INV", inv), ("CAM", cam), ("JIT", jit)):
            at = MATS_LAYOUT[key]
            mats[at[0]:at[0] + at[1]] = np.asarray(v).reshape(-1)
        self.rt.upload(self._mats, mats)
        return int(has_prev), int(sky)

    def _check_hist(self, hist: History | None) -> None:
        if hist is not None and (hist.width != self.width or hist.height != self.height):
            raise ValueError("History and Temporal sizes differ")

    def _resolve(self, stage: str, src, *, hist: History | None = None, alpha_min: float = 0.0,
                 modulate: bool = False, src1=None, emission: bool = False, taa: bool = False,
                 interleave: bool = False) -> None:
        self._check_hist(hist)
        if (src1 is not None or emission) and not modulate:
            raise ValueError("a second chain and the emission are added to remodulated values")
        if emission and "emission" not in self._loaded:
            raise ValueError("resolve(emission=True) needs a frame loaded with the emission (light='emission' "
                             "or 'split')")
        channels = hist.channels if hist is not None else 3
        defines = {"CHANNELS": channels, "ACCUMULATE": hist is not None, "MODULATE": modulate,
                   "CHAINS": 2 if src1 is not None else 1, "EMISSION": emission, "TAA": taa,
                   "TAA_AUTHORS": taa and self.taa_space == "authors", "INTERLEAVE": interleave}
        # buffers a variant does not touch are left out (the dummy): the traffic counts what is passed
        args = dict(eps=self.demod_eps, alpha_min=alpha_min, pad=self.taa.pad, src=src)
        if src1 is not None:
            args["src1"] = src1
        if emission:
            args["emission"] = self._in["emission"]
        if modulate:
            args["albedo"] = self.albedo
        if hist is not None:
            args.update(tap_x0=self.tap_x0, tap_y0=self.tap_y0, tap_w=self.tap_w, accepted=self.accepted,
                        **self._hist_args(hist, "hist_"))
        if taa:
            args.update(rgb=self.taa.src, ycc=self.taa.ycc)
        if interleave:
            args["out"] = self._interleaved
        self._launch(stage, stages_kernel(self.rt, "resolve", defines), **args)

    def resolve(self, src, hist: History | None = None, alpha_min: float = 0.0, *, src1=None,
                emission: bool = False, modulate: bool = True, taa: bool = False,
                stage: str = "resolve") -> np.ndarray:
        """The output side in one pass (plus TAA's): (H, W, 3) float32 linear RGB.

        hist: first blend src into it as load() does (hist.out, hist.out_len, on this
        frame's taps); modulate: multiply by the albedo term, the exact inverse of
        load()'s demodulation; src1: a second chain, remodulated on its own and added;
        emission: add the frame's sanitised emission (loaded with light 'emission' or
        'split'); taa: YCoCg 3x3 neighbourhood clamp, new-frame weight taa_alpha
        (0.2), bilinear history at (prev_x, prev_y), on tonemapped values
        (`taa_space`) decoded afterwards; it passes the input through on a first frame
        and where prev_x/prev_y are off-screen, and needs this frame's reprojection.
        Stages: `stage`, with taa also 'taa' and 'output' (the interleave), and
        'download'. Does not swap hist.
        """
        self._resolve(stage, src, hist=hist, alpha_min=alpha_min, modulate=modulate, src1=src1,
                      emission=emission, taa=taa, interleave=not taa)
        if taa:
            a = self.taa  # its valid history implies a previous frame (both follow end_frame())
            self._launch("taa", a.k, pad=a.pad, has_hist=int(a.valid), alpha=a.alpha, src=a.src, ycc=a.ycc,
                         hist_prev=a.history, prev_x=self.prev_x, prev_y=self.prev_y, out=a.out,
                         hist_next=a.next)
            a.ran = True
            self._resolve("output", a.out, interleave=True)
        out = np.empty((self.height, self.width, 3), dtype=np.float32)
        self.rt.download(self._interleaved, out)
        return out

    def download_rgb(self, buf) -> np.ndarray:
        """A 3-plane buffer as (H, W, 3) float32 (interleaved on the device: stage 'output')."""
        return self.resolve(buf, modulate=False, stage="output")

    def download_planes(self, buf, channels: int = 1, dtype=np.float32) -> np.ndarray:
        """Any planar buffer as (channels, H, W) (for tests and debugging)."""
        out = np.empty((channels, self.height, self.width), dtype=dtype)
        self.rt.download(buf, out)
        return out

    def end_frame(self) -> None:
        """The current G-buffer and camera become the previous frame's."""
        f = self._frame
        if f is None:
            return
        self.normal, self.prev_normal = self.prev_normal, self.normal
        self.position, self.prev_position = self.prev_position, self.position
        self.depth, self.prev_depth = self.prev_depth, self.depth
        self._prev_w2c = np.asarray(f.world_to_clip, dtype=np.float64).reshape(4, 4)
        self._has_prev = True
        self.taa.end_frame()
        self._frame = None
