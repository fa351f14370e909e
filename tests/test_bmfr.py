"""BMFR: every kernel against a NumPy reference, the fit against numpy.linalg.lstsq, and the
robustness properties of docs/BMFR.md (rank deficiency, millimetre scenes, NaN/Inf, odd sizes)."""
from __future__ import annotations

import numpy as np
import pytest

from denoisebench.denoisers.bmfr import BLOCK_OFFSETS, PAPER_FEATURES, BlockGrid, BMFRKernels, feature_columns

# ---------------------------------------------------------------------------------------------
# NumPy references
# ---------------------------------------------------------------------------------------------


def np_mirror(i, n):
    p = 2 * n
    i = np.mod(i, p)
    return np.where(i < n, i, p - 1 - i)


def np_hash32(x):
    x = np.asarray(x, dtype=np.uint64) & 0xFFFFFFFF
    m = 0xFFFFFFFF
    x ^= x >> 16
    x = (x * 0x7FEB352D) & m
    x ^= x >> 15
    x = (x * 0x846CA68B) & m
    x ^= x >> 16
    return x


def np_noise(pixel, column, frame):
    fh = np_hash32(np.uint64(frame + 0x632BE5AB) & 0xFFFFFFFF)
    ch = np_hash32((np.uint64(column) * 0x9E3779B9 + fh) & 0xFFFFFFFF)
    h = np_hash32(np.asarray(pixel, np.uint64) ^ ch)
    return (h >> 8).astype(np.float64) * (2.0 / 16777216.0) - 1.0


def np_pixel_features(features, normal, position, depth, albedo):
    """(H, W, NF) noise-free, unscaled features in canonical order."""
    cols = []
    f = set(features)
    h, w = depth.shape
    if "constant" in f:
        cols.append(np.ones((h, w), np.float32))
    if "normal" in f:
        cols += [normal[..., i] for i in range(3)]
    if "position" in f:
        cols += [position[..., i] for i in range(3)]
    if "position2" in f:
        cols += [position[..., i] * position[..., i] for i in range(3)]
    if "depth" in f:
        cols.append(depth)
    if "albedo" in f:
        cols += [albedo[..., i] for i in range(3)]
    return np.stack(cols, -1).astype(np.float32)


def np_features(grid: BlockGrid, features, illum, normal, position, depth, albedo, frame, eps):
    """Reference of bmfr_features: (A[blocks, NC, BP], minmax[blocks, NF, 2])."""
    cols = feature_columns(features)
    nf = len(cols)
    feats = np_pixel_features(features, normal, position, depth, albedo)
    ox, oy = grid.origin(frame)
    bs = grid.bs
    A = np.zeros((grid.count, nf + 3, bs * bs), np.float64)
    mm = np.zeros((grid.count, nf, 2), np.float64)
    ry, rx = np.mgrid[0:bs, 0:bs]
    for b in range(grid.count):
        x0, y0 = ox + (b % grid.nbx) * bs, oy + (b // grid.nbx) * bs
        sy = np_mirror(y0 + ry, grid.height).ravel()
        sx = np_mirror(x0 + rx, grid.width).ravel()
        f = feats[sy, sx].astype(np.float64)
        pix = b * bs * bs + np.arange(bs * bs)
        for c, (_, scaled, noised) in enumerate(cols):
            v = f[:, c]
            if scaled:
                lo, hi = v.min(), v.max()
                mm[b, c] = lo, hi
                v = (v - lo) / (hi - lo) if hi - lo > 1 else v - lo
            if noised:
                v = v + eps * np_noise(pix, c, frame)
            A[b, c] = v
        A[b, nf:] = illum[sy, sx].T
    return A, mm


def np_householder_fit(A):
    """Reference of bmfr_fit for one block: Householder QR of A (NC, BP) column-major, weights (3, NF)."""
    a = A.astype(np.float64).T.copy()  # (BP, NC)
    nf = a.shape[1] - 3
    rd = np.zeros(nf)
    for k in range(nf):
        x = a[k:, k]
        nrm = np.linalg.norm(x)
        alpha = -nrm if x[0] > 0 else nrm
        v = x.copy()
        v[0] -= alpha
        vn2 = v @ v
        tau = 2 / vn2 if vn2 > 0 else 0.0
        a[k:, k + 1:] -= tau * np.outer(v, v @ a[k:, k + 1:])
        a[k, k] = alpha
        a[k + 1:, k] = 0
        rd[k] = alpha
    R, qz = np.triu(a[:nf, :nf]), a[:nf, nf:]
    w = np.zeros((nf, 3))
    for k in range(nf - 1, -1, -1):  # plain back substitution, as the kernel does
        w[k] = (qz[k] - R[k, k + 1:] @ w[k + 1:]) / R[k, k]
    return w.T, np.abs(rd)


def np_weighted_sum(grid, features, weights, minmax, status, illum, normal, position, depth, albedo, frame):
    cols = feature_columns(features)
    feats = np_pixel_features(features, normal, position, depth, albedo).astype(np.float64)
    ox, oy = grid.origin(frame)
    y, x = np.mgrid[0:grid.height, 0:grid.width]
    b = ((y - oy) // grid.bs) * grid.nbx + (x - ox) // grid.bs
    for c, (_, scaled, _) in enumerate(cols):
        if scaled:
            lo, hi = minmax[b, c, 0], minmax[b, c, 1]
            feats[..., c] = np.where(hi - lo > 1, (feats[..., c] - lo) / np.maximum(hi - lo, 1e-30), feats[..., c] - lo)
    out = np.einsum("hwk,hwck->hwc", feats, weights[b])
    out = np.maximum(out, 0)
    bad = status[b] != 0
    out[bad] = np.minimum(illum[bad], 1e15)  # COL_MAX
    return out


# ---------------------------------------------------------------------------------------------
# Synthetic inputs
# ---------------------------------------------------------------------------------------------


def scene_gbuffer(w, h, scale=1.0, seed=0):
    """A real-looking G-buffer: a floor, a back wall and a sphere; positions in metres * scale."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    u, v = (x + 0.5) / w * 2 - 1, 1 - (y + 0.5) / h * 2
    d = np.stack([u * 0.8, v * 0.45, -np.ones_like(u)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.array([0.3, 1.0, 4.0])
    t_floor = np.where(d[..., 1] < -1e-6, -o[1] / np.minimum(d[..., 1], -1e-6), np.inf)
    t_wall = np.where(d[..., 2] < -1e-6, (o[2] + 1.0) / -np.minimum(d[..., 2], -1e-6), np.inf)
    c, r = np.array([0.0, 0.6, 0.5]), 0.6
    oc = o - c
    bq = d @ oc
    disc = bq * bq - (oc @ oc - r * r)
    t_sph = np.where(disc > 0, -bq - np.sqrt(np.maximum(disc, 0)), np.inf)
    t = np.minimum(np.minimum(t_floor, t_wall), t_sph)
    p = o + d * t[..., None]
    n = np.where((t == t_sph)[..., None], (p - c) / r, np.where((t == t_floor)[..., None], [0, 1, 0], [0, 0, 1]))
    albedo = np.where((t == t_sph)[..., None], [0.8, 0.3, 0.2], [0.6, 0.6, 0.6]) * (1 + 0.0 * rng.random((h, w, 1)))
    light = np.array([1.0, 3.0, 2.0])
    ld = light - p
    dist2 = (ld * ld).sum(-1)
    shade = np.maximum((n * ld).sum(-1) / np.sqrt(dist2), 0) / dist2 * 8
    clean = shade[..., None] * np.array([1.0, 0.9, 0.8])
    depth = t * 1.0
    return dict(normal=n.astype(np.float32), position=(p * scale).astype(np.float32),
                depth=(depth * scale).astype(np.float32), albedo=albedo.astype(np.float32),
                clean=clean.astype(np.float32))


def noisy(clean, seed=1, spp=1):
    rng = np.random.default_rng(seed)
    return (clean * rng.exponential(1.0, clean.shape) ** 1).astype(np.float32)


class Inputs:
    """Planar device copies of host images for driving the kernels directly."""

    def __init__(self, rt, illum, normal, position, depth, albedo):
        self.rt = rt
        self.host = dict(illum=illum, normal=normal, position=position, depth=depth, albedo=albedo)
        self.buf = {}
        for k, v in self.host.items():
            planar = np.ascontiguousarray(np.moveaxis(v, -1, 0) if v.ndim == 3 else v, dtype=np.float32)
            b = rt.floats(planar.size)
            rt.upload(b, planar)
            self.buf[k] = b
        rt.queue.finish()

    def args(self):
        b = self.buf
        return b["illum"], b["normal"], b["position"], b["depth"], b["albedo"]


def run_kernels(rt, g, illum, frame=0, eps=0.01, features=PAPER_FEATURES, block_size=32, offsets=True):
    h, w = illum.shape[:2]
    k = BMFRKernels(rt, w, h, block_size=block_size, features=features, offsets=offsets)
    inp = Inputs(rt, illum, g["normal"], g["position"], g["depth"], g["albedo"])
    out = rt.floats(3 * w * h)
    k.features(*inp.args(), frame=frame, eps=eps)
    A = k.host_matrix()
    k.fit()
    k.weighted_sum(*inp.args(), out, frame=frame)
    res = np.empty(3 * w * h, np.float32)
    rt.cl.enqueue_copy(rt.queue, res, out, is_blocking=True)
    rt.queue.finish()
    return k, inp, A, np.moveaxis(res.reshape(3, h, w), 0, -1)


def wall_gbuffer(w, h, z=2.0):
    """A flat wall facing +z: constant normal and depth, x/y spanning a few metres."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    pos = np.stack([x * 0.05, 3.0 - y * 0.05, np.full_like(x, z)], -1).astype(np.float32)
    nrm = np.zeros((h, w, 3), np.float32)
    nrm[..., 2] = 1
    return dict(normal=nrm, position=pos, depth=np.full((h, w), 4.0, np.float32),
                albedo=np.full((h, w, 3), 0.5, np.float32))


def linear_frame(w, h, scale=1.0):
    """A synthetic frame whose demodulated colour is exactly sum_m c_m T_m of its features."""
    from denoisebench.harness.synthetic import SyntheticSequence

    f = SyntheticSequence(width=w, height=h, frames=1, scale=scale, noise=False)[0]
    T = np_pixel_features(PAPER_FEATURES, f.normal, f.position / scale, f.depth, f.albedo).astype(np.float64)
    c = np.array([0.5, 0.1, 0.2, 0.05, 0.03, 0.02, 0.04, 0.004, 0.003, 0.002])
    illum = (T @ c)[..., None] * np.array([1.0, 0.8, 0.6])
    from denoisebench.denoisers.stages import DEMOD_EPS

    term = np.where((f.albedo == 0).all(-1, keepdims=True), 1.0, np.maximum(f.albedo, DEMOD_EPS))
    f.color = (term * illum).astype(np.float32)
    # The light channels must still sum to the colour: all of it direct, no emission.
    f.emission, f.direct, f.indirect = np.zeros_like(f.color), f.color.copy(), np.zeros_like(f.color)
    return f


def psnr(a, ref):
    return float(-10 * np.log10(np.mean((np.clip(a, 0, None) - ref) ** 2) / ref.max() ** 2))


# ---------------------------------------------------------------------------------------------
# Kernels against their references
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("block_size,frame,features", [
    (32, 3, PAPER_FEATURES),
    (16, 6, PAPER_FEATURES),
    (64, 13, ("constant", "normal", "position", "position2", "depth", "albedo")),
])
def test_features_kernel_matches_numpy(runtime, block_size, frame, features):
    g = scene_gbuffer(97, 61)
    il = noisy(g["clean"])
    k, inp, A, _ = run_kernels(runtime, g, il, frame=frame, block_size=block_size, features=features)
    Ar, mm = np_features(k.grid, features, il, g["normal"], g["position"], g["depth"], g["albedo"], frame, 0.01)
    assert A.shape == Ar.shape
    np.testing.assert_allclose(A, Ar, rtol=0, atol=2e-6 * max(1.0, np.abs(Ar).max()))
    scaled = [c for c, col in enumerate(k.columns) if col[1]]
    np.testing.assert_allclose(k.host_minmax()[:, scaled], mm[:, scaled], rtol=1e-6, atol=1e-6)


def test_noise_is_uniform_reproducible_and_only_on_feature_columns(runtime):
    g = wall_gbuffer(64, 64)
    il = np.full((64, 64, 3), 0.5, np.float32)
    k, _, A1, _ = run_kernels(runtime, g, il, frame=5, eps=0.01)
    _, _, A2, _ = run_kernels(runtime, g, il, frame=5, eps=0.01)
    _, _, A3, _ = run_kernels(runtime, g, il, frame=6, eps=0.01)
    _, _, A0, _ = run_kernels(runtime, g, il, frame=5, eps=0.0)
    np.testing.assert_array_equal(A1, A2)  # same (pixel, feature, frame) -> same noise
    n = A1 - A0
    assert np.all(n[:, 0] == 0)  # constant column
    assert np.all(n[:, -3:] == 0)  # colour columns
    feat = n[:, 1:10].ravel()
    assert np.abs(feat).max() <= 0.01 + 1e-6
    assert abs(feat.mean()) < 5e-4 and abs(feat.std() - 0.01 / np.sqrt(3)) < 2e-4  # uniform in [-eps, eps]
    assert not np.allclose(A3, A1)  # a new frame draws new noise
    # Noise differs between blocks too (seeded by the workset pixel, not the in-block index).
    assert not np.allclose(n[0, 1], n[1, 1])


def test_fit_matches_lstsq_on_rendered_like_frame(runtime):
    g = scene_gbuffer(160, 96)
    il = noisy(g["clean"])
    k, _, A, _ = run_kernels(runtime, g, il, frame=2)
    W = k.host_weights()
    assert not k.host_status().any()
    for b in (0, 7, 12, 16, 20, k.grid.count - 1):
        X, Z = A[b, :10].T, A[b, 10:].T
        ls = np.linalg.lstsq(X, Z, rcond=None)[0].T
        np.testing.assert_allclose(W[b], ls, rtol=0, atol=1e-3 * np.abs(ls).max())
        # The fitted values agree even more tightly than the weights.
        np.testing.assert_allclose(X @ W[b].T, X @ ls.T, rtol=0, atol=1e-4 * np.abs(Z).max())
        # It is a QR: |R_kk| equals NumPy's QR of the same matrix.
        r = np.abs(np.diag(np.linalg.qr(X, mode="r")))
        np.testing.assert_allclose(k.host_diag()[b], r, rtol=2e-3)


@pytest.mark.slow
def test_fit_matches_lstsq_on_rendered_frame(runtime):
    from denoisebench.renderer.api import ensure_sequence
    from denoisebench.core.sequence import Sequence

    from denoisebench.denoisers.bmfr import BMFR

    seq = Sequence(ensure_sequence("cornell", "smoke", frames=2, progress=False))
    d = BMFR(runtime, seq.width, seq.height)
    d.process(seq.frame(0))
    t, k = d.temporal, d.kern
    t.load(seq.frame(1), d.hist_pre, 0.2)
    k.features(d.hist_pre.out, t.normal, t.position, t.depth, t.albedo, frame=1, eps=0.01)
    A = k.host_matrix()
    k.fit()
    W = k.host_weights()
    assert not k.host_status().any()
    for b in range(0, k.grid.count, 3):
        X, Z = A[b, :10].T.astype(np.float64), A[b, 10:].T.astype(np.float64)
        ls = np.linalg.lstsq(X, Z, rcond=None)[0].T
        np.testing.assert_allclose(X @ W[b].T, X @ ls.T, rtol=0, atol=1e-4 * max(np.abs(Z).max(), 1e-3))
        np.testing.assert_allclose(W[b], ls, rtol=0, atol=2e-3 * np.abs(ls).max())


def test_householder_reference_matches_lstsq():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(13, 1024))
    w, _ = np_householder_fit(A)
    ls = np.linalg.lstsq(A[:10].T, A[10:].T, rcond=None)[0].T
    np.testing.assert_allclose(w, ls, atol=1e-10)


@pytest.mark.parametrize("block_size", [16, 32, 64])
def test_weighted_sum_matches_numpy(runtime, block_size):
    g = scene_gbuffer(97, 61)
    il = noisy(g["clean"])
    k, _, _, out = run_kernels(runtime, g, il, frame=9, block_size=block_size)
    ref = np_weighted_sum(k.grid, PAPER_FEATURES, k.host_weights().astype(np.float64),
                          k.host_minmax().astype(np.float64), k.host_status(), il, g["normal"], g["position"],
                          g["depth"], g["albedo"], 9)
    np.testing.assert_allclose(out, ref, rtol=1e-4, atol=1e-5 * np.abs(ref).max())


def test_block_grid_covers_image_for_every_offset():
    assert len(BLOCK_OFFSETS) == 16
    assert all(-16 <= v <= 14 and v % 2 == 0 for o in BLOCK_OFFSETS for v in o)
    for bs in (16, 32, 64):
        for w, h in ((97, 61), (1280, 720), (20, 9)):
            g = BlockGrid(w, h, bs)
            for f in range(16):
                ox, oy = g.origin(f)
                assert ox <= 0 and oy <= 0
                assert ox + g.nbx * bs >= w and oy + g.nby * bs >= h
    g = BlockGrid(1280, 720, 32)
    assert g.count == 984
    assert len({g.origin(f) for f in range(16)}) == 16
    assert BlockGrid(97, 61, 32, offsets=False).origin(5) == (-16, -16)


# ---------------------------------------------------------------------------------------------
# Robustness
# ---------------------------------------------------------------------------------------------


def test_constant_block_breaks_down_without_noise_and_is_regularised_with_it(runtime):
    g = wall_gbuffer(64, 64)
    rng = np.random.default_rng(0)
    il = (0.5 * rng.gamma(4.0, 0.25, size=(64, 64, 3))).astype(np.float32)
    # epsilon = 0: the normal, z and z^2 columns are zero or copies of the constant column.
    k0, _, A0, out0 = run_kernels(runtime, g, il, frame=0, eps=0.0)
    d0 = k0.host_diag()
    assert (d0.min(axis=1) <= 1e-5 * d0.max(axis=1)).all()  # R is singular in every block
    assert k0.host_status().all()  # detected: such a block would give non-finite weights
    with np.errstate(all="ignore"):
        w_np, _ = np_householder_fit(A0[0])
    assert not np.isfinite(w_np).all() or np.abs(w_np).max() > 1e6  # plain back substitution breaks down
    assert np.isfinite(out0).all()
    # epsilon = 0.01 (the paper's value): well-posed, finite, close to each block's mean.
    k1, _, A1, out1 = run_kernels(runtime, g, il, frame=0, eps=0.01)
    d1 = k1.host_diag()
    assert (d1.min(axis=1) > 1e-3 * d1.max(axis=1)).all()
    assert not k1.host_status().any()
    assert np.isfinite(k1.host_weights()).all() and np.isfinite(out1).all()
    blocks = A1[:, 10:].mean(axis=2)  # per-block mean colour
    ox, oy = k1.grid.origin(0)
    y, x = np.mgrid[0:64, 0:64]
    b = ((y - oy) // 32) * k1.grid.nbx + (x - ox) // 32
    rel = np.abs(out1 - blocks[b]) / blocks[b]
    assert rel.mean() < 0.05, rel.mean()


def test_huge_finite_inputs_stay_finite(runtime):
    g = scene_gbuffer(97, 61)
    il = noisy(g["clean"])
    il[5:9, 5:40] = 3e38
    g["position"][20:30, 40:60] = 1e30
    g["position"][40:45, 10:20] = -3e38
    g["normal"][0:4] = 1e20
    _, _, _, out = run_kernels(runtime, g, il, frame=1)
    assert np.isfinite(out).all()


def test_extreme_finite_frames_give_finite_output(runtime):
    from denoisebench.harness.synthetic import SyntheticSequence

    frames = list(SyntheticSequence(width=97, height=61, frames=3))
    for f in frames:  # 3e38 / albedo 1e-4 overflows to Inf in the demodulated colour
        f.color[5:9, 5:40] = 3e38
        f.albedo[5:7, 5:20] = 1e-4
        f.color[30:33] = 1e30
        f.position[20:30, 40:60] = 1e30
    with np.errstate(over="ignore"):
        _, outs = _run(runtime, frames, 97, 61)
    assert all(np.isfinite(o).all() for o in outs)


def _run(runtime, frames, w, h, **params):
    from denoisebench.denoisers.bmfr import BMFR

    d = BMFR(runtime, w, h, **params)
    outs = [d.process(f) for f in frames]
    return d, outs


def test_exact_linear_combination_is_reproduced(runtime):
    f = linear_frame(97, 61)
    _, (out,) = _run(runtime, [f], 97, 61, taa=False)  # paper defaults (epsilon 0.01)
    rel = np.linalg.norm(out - f.color) / np.linalg.norm(f.color)
    assert rel <= 1e-3, rel
    # The residual is the regularisation noise's bias: without it the solve is exact to float precision.
    _, (out0,) = _run(runtime, [f], 97, 61, taa=False, epsilon=0.0)
    rel0 = np.linalg.norm(out0 - f.color) / np.linalg.norm(f.color)
    assert rel0 <= 1e-5, rel0


def test_millimetre_scene_same_quality_as_metres(runtime):
    from denoisebench.harness.synthetic import SyntheticSequence

    res, small = {}, {}
    for scale in (1.0, 1000.0):
        # A narrow field of view: blocks span well under a metre, so in metres the authors'
        # scaling leaves most position columns unscaled while in millimetres it divides them.
        frames = list(SyntheticSequence(width=256, height=144, frames=4, scale=scale, fov_y=15.0))
        d, outs = _run(runtime, frames, 256, 144, taa=False)
        res[scale] = np.mean([psnr(o, f.reference) for o, f in zip(outs, frames)])
        mm = d.kern.host_minmax()[:, 4:7]
        small[scale] = np.mean(mm[..., 1] - mm[..., 0] <= 1)
    assert small[1.0] > 0.5 and small[1000.0] < 0.2, small
    assert abs(res[1.0] - res[1000.0]) < 0.2, res


def test_nan_and_inf_inputs_give_finite_output(runtime):
    from denoisebench.harness.synthetic import SyntheticSequence

    frames = list(SyntheticSequence(width=97, height=61, frames=4, nan_fraction=0.05))
    _, outs = _run(runtime, frames, 97, 61)
    assert all(np.isfinite(o).all() for o in outs)


def test_bmfr_beats_accumulation_on_synthetic_sequence(runtime):
    from denoisebench.harness.synthetic import SyntheticSequence

    from denoisebench.denoisers import registry

    w, h = 128, 72
    frames = list(SyntheticSequence(width=w, height=h, frames=8))
    # TAA off: this sequence's reference is point-sampled at the jittered position, which TAA's
    # pixel-area average cannot match; the comparison is about the regression.
    _, outs = _run(runtime, frames, w, h, taa=False)
    acc = registry.get("accumulate")(runtime, w, h)
    acc_outs = [acc.process(f) for f in frames]
    p_bmfr = np.mean([psnr(o, f.reference) for o, f in zip(outs[3:], frames[3:])])
    p_acc = np.mean([psnr(o, f.reference) for o, f in zip(acc_outs[3:], frames[3:])])
    p_noisy = np.mean([psnr(np.nan_to_num(f.color), f.reference) for f in frames[3:]])
    # Measured: bmfr 28.3 dB, accumulate 13.8 dB, noisy 3.4 dB.
    assert p_bmfr > p_acc + 10, (p_bmfr, p_acc)
    assert p_bmfr > p_noisy + 20, (p_bmfr, p_noisy)


@pytest.mark.parametrize("size", [(97, 61), (1280, 720)])
def test_image_sizes_run_and_are_finite(runtime, size):
    from denoisebench.harness.synthetic import SyntheticSequence

    w, h = size
    frames = list(SyntheticSequence(width=w, height=h, frames=2 if w < 200 else 1))
    d, outs = _run(runtime, frames, w, h)
    assert all(o.shape == (h, w, 3) and np.isfinite(o).all() for o in outs)
    st = d.last_timing.stages
    for s in ("ingest", "features", "fit", "weighted_sum", "resolve", "taa", "output"):
        assert s in st


def test_params_are_described_with_sources():
    from denoisebench.denoisers.bmfr import BMFR

    desc = {p["name"]: p for p in BMFR.describe()["params"]}
    for name in ("block_size", "epsilon", "alpha_min", "alpha_min_post", "features", "pos_limit",
                 "normal_limit", "block_offsets", "taa"):
        assert name in desc and desc[name]["source"]
    assert desc["block_size"]["default"] == 32 and desc["epsilon"]["default"] == 0.01
    assert desc["alpha_min"]["default"] == 0.2 and desc["alpha_min_post"]["default"] == 0.1
    assert desc["features"]["default"] == list(PAPER_FEATURES)


def test_reset_replays_the_sequence_exactly(runtime):
    from denoisebench.harness.synthetic import SyntheticSequence

    from denoisebench.denoisers.bmfr import BMFR

    frames = list(SyntheticSequence(width=97, height=61, frames=3))
    d = BMFR(runtime, 97, 61)
    first = [d.process(f) for f in frames]
    d.reset()
    again = [d.process(f) for f in frames]
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("params", [
    dict(block_size=16), dict(block_size=64), dict(block_offsets=False, taa=False),
    dict(features=("constant", "normal", "position", "position2", "depth", "albedo")),
    dict(features=("constant", "position")),
])
def test_parameter_variants_run(runtime, params):
    from denoisebench.harness.synthetic import SyntheticSequence

    frames = list(SyntheticSequence(width=97, height=61, frames=3))
    _, outs = _run(runtime, frames, 97, 61, **params)
    assert all(np.isfinite(o).all() for o in outs)
    assert psnr(outs[-1], frames[-1].reference) > psnr(frames[-1].color, frames[-1].reference) + 10


def test_bad_parameters_are_input_errors(runtime):
    from denoisebench.denoisers.bmfr import BMFR
    from denoisebench.core.errors import InputError

    for bad in (dict(block_size=48), dict(features=("constant", "curvature")), dict(features=()),
                dict(epsilon=-1.0)):
        with pytest.raises(InputError):
            BMFR(runtime, 97, 61, **bad)
