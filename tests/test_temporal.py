"""Motion-compensated temporal metrics (metrics/warp.py, metrics/temporal.py) and blockiness."""
from __future__ import annotations

import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from denoisebench.metrics import image as im
from denoisebench.metrics.display import DisplayTransform
from denoisebench.metrics.sequence import SequenceMetrics
from denoisebench.metrics.noise import reference_noise_variance
from denoisebench.metrics.temporal import blockiness
from denoisebench.metrics.warp import NO_GEOMETRY, Geometry, Warper, reprojection_taps
from denoisebench.renderer.camera import Pose, world_to_clip
from denoisebench.core.conventions import NORMAL_LIMIT

W, H = 97, 61  # not a multiple of any block or work-group size
FG_Z, BG_Z = -2.0, -6.0  # a foreground card before a backdrop, both facing the camera


def _srgb_decode(enc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    return np.asarray(colour.cctf_decoding(np.clip(enc, 0, 1), function="sRGB"), dtype=np.float32)


def _texture(x, y, fg):
    """A smooth diffuse texture (a few cycles per metre), in [0.1, 0.9]."""
    base = 0.5 + 0.25 * np.sin(2.1 * x + 0.3) * np.cos(1.7 * y) + 0.1 * np.sin(0.9 * x - 1.3 * y)
    tint = np.where(fg[..., None], [1.0, 0.8, 0.6], [0.6, 0.8, 1.0])
    return np.clip(base[..., None] * tint, 0.1, 0.9)


def render(cam_x: float, index: int, card: bool = True, jitter: bool = True):
    """(geometry frame, reference) of a fronto-parallel card and backdrop seen from (cam_x, 0, 0).

    The G-buffer is sampled at the jittered pixel position, the reference at the pixel centre
    (the radiance is the texture: diffuse, static lighting)."""
    pose = Pose(np.array([cam_x, 0.0, 0.0]), np.array([cam_x, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]), 60.0)
    m = world_to_clip(pose, W, H)
    inv = np.linalg.inv(m)
    jit = np.array([((index * 0.618) % 1) - 0.5, ((index * 0.382) % 1) - 0.5]) if jitter else np.zeros(2)

    def cast(j):
        xs = (np.arange(W) + 0.5 + j[0]) / W * 2 - 1
        ys = 1 - (np.arange(H) + 0.5 + j[1]) / H * 2
        ndc = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None], 0.5, 1.0), -1)
        wp = ndc @ inv.T
        d = wp[..., :3] / wp[..., 3:] - pose.position
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        t_fg = (FG_Z - 0) / d[..., 2]
        p_fg = pose.position + t_fg[..., None] * d
        on_fg = card & (np.abs(p_fg[..., 0]) < 0.35) & (np.abs(p_fg[..., 1]) < 0.5)
        t = np.where(on_fg, t_fg, BG_Z / d[..., 2])
        p = pose.position + t[..., None] * d
        return p, on_fg

    p, fg = cast(jit)
    pc, fgc = cast(np.zeros(2))
    frame = SimpleNamespace(position=p.astype(np.float32), normal=np.broadcast_to([0.0, 0.0, 1.0], p.shape).astype(np.float32),
                            depth=(-p[..., 2]).astype(np.float32), world_to_clip=m, jitter=jit)
    return frame, _texture(pc[..., 0], pc[..., 1], fgc).astype(np.float32)


def _pan(n=6, step=0.02, **kw):
    return [render(step * i, i, **kw) for i in range(n)]


def _score(frames, outs, refs=None, halves=None):
    sm = SequenceMetrics(DisplayTransform(), warmup=0, flip=False)
    for i, ((fr, ref), out) in enumerate(zip(frames, outs)):
        r = ref if refs is None else refs[i]
        sm.add(i, out, r, frame=fr, ref_halves=None if halves is None else halves[i])
    return sm.result()


def test_pan_of_static_diffuse_scene_has_flicker_near_zero_and_perfect_output_caps_tpsnr_warped():
    frames = _pan(card=False)
    refs = [r for _, r in frames]
    f = _score(frames, refs)["frames"]
    assert f["flicker"][0] is None and f["tpsnr_warped"][0] is None
    # The backdrop moves 0.3 px per frame: the unwarped change is 16 times the warped one, which
    # is the bilinear resampling error of a smooth texture alone.
    enc = [DisplayTransform().encode(r).astype(np.float64) for r in refs]
    unwarped = [math.sqrt(np.mean((a - b) ** 2)) for a, b in zip(enc[1:], enc)]
    assert all(fl < 1e-3 and fl < 0.1 * un for fl, un in zip(f["flicker"][1:], unwarped))
    assert f["flicker_ref"][1:] == [None] * 5  # no reference halves given
    # Output = reference: Δout − Δref = 0 exactly, with and without occluders.
    with_card = _pan()
    g = _score(with_card, [r for _, r in with_card])["frames"]
    assert all(x == im.PSNR_CAP_DB for x in f["tpsnr_warped"][1:] + g["tpsnr_warped"][1:])
    # At the card's silhouettes the jittered G-buffer sample and the pixel-centred reference can
    # see different surfaces: what is left of the flicker sits there.
    assert min(g["flicker"][1:]) > max(f["flicker"][1:])
    assert all(0.7 < x <= 1.0 for x in g["warp_valid"][1:]) and min(g["warp_valid"][1:]) < 0.995  # masked beside the card


def test_injected_noise_raises_flicker_in_proportion():
    frames = _pan(card=False)
    rng = np.random.default_rng(4)
    enc = [DisplayTransform().encode(r) for _, r in frames]
    got = []
    for sigma in (0.01, 0.02, 0.04):
        outs = [_srgb_decode(e + sigma * rng.standard_normal(e.shape).astype(np.float32)) for e in enc]
        got.append(np.mean(_score(frames, outs, [r for _, r in frames])["frames"]["flicker"][1:]))
    # Independent noise of std σ per frame: Δout = n_t − warp(n_{t−1}) has variance σ²(1 + Σ w_k²),
    # between 1.5σ² and 2σ² (bilinear taps average the previous frame's noise).
    assert got[1] / got[0] == pytest.approx(2.0, rel=0.05) and got[2] / got[1] == pytest.approx(2.0, rel=0.05)
    assert 1.2 * 0.04 < got[2] < 1.45 * 0.04


def test_disoccluded_region_is_masked():
    frames = _pan(n=2, step=0.06)
    (f0, r0), (f1, r1) = frames
    warper = Warper()
    warper.step(Geometry.of(f0, (H, W), "f0"))
    taps = warper.step(Geometry.of(f1, (H, W), "f1"))
    # Backdrop pixels of frame 1 that the card hid in frame 0: their taps land on the card.
    fg0 = np.abs(f0.depth + FG_Z) < 1e-3
    bg1 = np.abs(f1.depth + BG_Z) < 1e-3
    # Backdrop now, and the card two pixels either side before: what it shows was behind the card.
    hidden = bg1 & fg0 & np.roll(fg0, 2, axis=1) & np.roll(fg0, -2, axis=1)
    assert hidden.sum() > 20 and not taps.valid[hidden].any()
    assert taps.valid[bg1 & ~fg0 & ~np.roll(fg0, -3, axis=1) & ~np.roll(fg0, 3, axis=1)].mean() > 0.98
    # Garbage in the disoccluded pixels does not change the metrics; elsewhere it would.
    bad = r1.copy()
    bad[~taps.valid] = 1.0
    clean = _score(frames, [r0, r1], [r0, r1])["frames"]
    dirty = _score(frames, [r0, bad], [r0, r1])["frames"]
    assert dirty["flicker"][1] == clean["flicker"][1] and dirty["tpsnr_warped"][1] == clean["tpsnr_warped"][1]
    assert dirty["tpsnr"][1] < clean["tpsnr"][1]  # the unwarped one sees it


def test_static_camera_gives_the_unwarped_difference():
    frames = [render(0.1, i) for i in range(4)]  # same camera, different jitter
    rng = np.random.default_rng(7)
    refs = [r for _, r in frames]
    outs = [np.clip(r + 0.05 * rng.standard_normal(r.shape), 0, 1).astype(np.float32) for r in refs]
    res = _score(frames, outs, refs)
    enc = [DisplayTransform().encode(o).astype(np.float64) for o in outs]
    for t in range(1, 4):
        assert res["frames"]["flicker"][t] == pytest.approx(math.sqrt(np.mean((enc[t] - enc[t - 1]) ** 2)), rel=1e-12)
        assert res["frames"]["tpsnr_warped"][t] == pytest.approx(res["frames"]["tpsnr"][t], rel=1e-12)
        assert res["frames"]["warp_valid"][t] == 1.0
    assert res["static"] == [None, True, True, True]


def test_reference_target_removes_the_references_own_noise():
    # A static camera on a static scene: the true change is 0, and the reference's noisy
    # change is all noise. With the halves' estimate removed, its flicker is about 0.
    frames = [render(0.0, i) for i in range(5)]
    rng = np.random.default_rng(2)
    clean = frames[0][1]
    enc = DisplayTransform().encode(clean)
    halves, refs = [], []
    for _ in frames:
        a = enc + 0.02 * rng.standard_normal(enc.shape)
        b = enc + 0.02 * rng.standard_normal(enc.shape)
        halves.append((_srgb_decode(a), _srgb_decode(b)))
        refs.append(_srgb_decode((a + b) / 2))
    res = _score(frames, [clean] * 5, refs, halves)
    f = res["frames"]
    raw = [math.sqrt(np.mean((DisplayTransform().encode(refs[t]).astype(np.float64) -
                              DisplayTransform().encode(refs[t - 1])) ** 2)) for t in range(1, 5)]
    assert all(r_ > 0.015 for r_ in raw)  # 2 σ_ref² = 2 (0.02² / 2): about 0.02
    assert all(x < 0.2 * r_ for x, r_ in zip(f["flicker_ref"][1:], raw))
    assert all(x == 0.0 for x in f["flicker"][1:])  # the output does not change at all
    a, b = (DisplayTransform().encode(h) for h in halves[0])
    assert reference_noise_variance(a, b) == pytest.approx(0.02**2 / 2, rel=0.1)


def test_sequence_without_positions_reports_why():
    frames = _pan(n=3)
    sm = SequenceMetrics(DisplayTransform(), warmup=0, flip=False)
    for i, (fr, ref) in enumerate(frames):
        sm.add(i, ref, ref, frame=SimpleNamespace(position=None, normal=None, world_to_clip=fr.world_to_clip,
                                                  jitter=fr.jitter))
    r = sm.result()
    assert all(x is None for x in r["frames"]["flicker"]) and all(x is None for x in r["frames"]["tpsnr_warped"])
    assert r["undefined"]["flicker"] == NO_GEOMETRY and r["undefined"]["tpsnr_warped"] == NO_GEOMETRY
    assert r["frames"]["tpsnr"][1] == im.PSNR_CAP_DB  # the unwarped ones stay


def test_warp_taps_match_the_denoisers_reprojection(runtime):
    # The same position/normal tests and the same pixel-centred grid as denoisers/stages.py.
    from denoisebench.denoisers.stages import Temporal
    from denoisebench.harness.synthetic import SyntheticSequence

    seq = SyntheticSequence(W, H, frames=3)
    t = Temporal(runtime, W, H)
    warper = Warper()
    for f in seq:
        t.load(f)
        taps = warper.step(Geometry.of(f, (H, W), "synthetic"))
        if taps is not None:
            assert warper.pos_limit == pytest.approx(t.pos_limit, rel=1e-6)
            acc = t.download_planes(t.accepted)[0] > 0
            agree = (acc == taps.valid)
            assert agree.mean() > 0.999
            wk = t.download_planes(t.tap_w, 4)
            x0 = t.download_planes(t.tap_x0, 1, np.int32)[0]
            y0 = t.download_planes(t.tap_y0, 1, np.int32)[0]
            both = acc & taps.valid
            for k in range(4):
                j = (np.clip(y0 + (k >> 1), 0, H - 1) * W + np.clip(x0 + (k & 1), 0, W - 1))
                same = taps.index[k] == j
                w_ours = np.where(same, taps.weight[k], 0.0)
                np.testing.assert_allclose(w_ours[both & same], wk[k][both & same], atol=2e-3)
        t.end_frame()
    assert NORMAL_LIMIT == t.normal_limit


def test_identity_taps_for_identical_cameras():
    fr, _ = render(0.0, 0)
    g = Geometry.of(fr, (H, W), "f")
    taps = reprojection_taps(g, g, 1.0)
    img = np.random.default_rng(0).random((H, W, 3))
    assert taps.identity and taps.valid.all() and np.array_equal(taps.warp(img), img)


# ---------------------------------------------------------------- blockiness
def test_blockiness_of_steps_on_the_grid_and_of_smooth_errors():
    rng = np.random.default_rng(1)
    h, w, bs = 150, 211, 32
    ref = np.full((h, w, 3), 0.5, np.float32)
    origin = (-16 + 4, -16 - 6)  # BMFR's grid of its frame 1
    by = (np.arange(h) - origin[1]) // bs
    bx = (np.arange(w) - origin[0]) // bs
    offsets = rng.normal(0, 0.05, (by.max() + 1, bx.max() + 1, 3))
    noise = 0.01 * rng.standard_normal((h, w, 3))
    seams = (ref + noise + offsets[by][:, bx]).astype(np.float32)
    assert blockiness(seams, ref, origin, bs) > 5.0
    yy, xx = np.mgrid[0:h, 0:w]
    smooth = (ref + noise + 0.05 * np.sin(xx / 23.0 + yy / 31.0)[..., None]).astype(np.float32)
    assert blockiness(smooth, ref, origin, bs) == pytest.approx(1.0, abs=0.1)
    # On another grid the same seams are not seen.
    assert blockiness(seams, ref, (origin[0] + 16, origin[1] + 16), bs) < 0.5
    assert blockiness(ref, ref, origin, bs) is None  # no error: undefined, not 1


def test_blockiness_series_and_grid_are_recorded():
    frames = _pan(n=3)
    sm = SequenceMetrics(DisplayTransform(), warmup=0, flip=False)
    for i, (fr, ref) in enumerate(frames):
        out = np.clip(ref + 0.02 * np.random.default_rng(i).standard_normal(ref.shape), 0, 1).astype(np.float32)
        sm.add(i, out, ref, frame=fr, block_grid=(-16 + i, -16, 32))
    r = sm.result()
    assert all(x is not None and 0.5 < x < 2.0 for x in r["frames"]["blockiness"])
    assert r["block_grid"] == {"block_size": 32, "origins": [[-16, -16], [-15, -16], [-14, -16]]}
