"""Shared temporal stages (denoisers/stages.py, kernels/stages.cl) against NumPy references.

Every variant of the two fused passes (ingest, resolve) and of taa is checked at 97x61 against a
NumPy reference of what it computes; the remaining tests check properties of the pipeline."""
from __future__ import annotations

import numpy as np
import pytest

from denoisebench.core.conventions import RADIANCE_MAX
from denoisebench.denoisers.stages import DEMOD_EPS, History, Temporal, default_pos_limit, scene_extent
from denoisebench.harness.synthetic import SyntheticSequence

W, H = 97, 61  # not a multiple of any work-group size
N = W * H


def planar(img):
    """(H, W, C) -> (C*H*W,) planar."""
    img = np.asarray(img, dtype=np.float32)
    return np.ascontiguousarray(img.reshape(H, W, -1).transpose(2, 0, 1)).reshape(-1)


def hwc(planes, c=3):
    return np.asarray(planes).reshape(c, H, W).transpose(1, 2, 0)


def put(rt, buf, arr):
    rt.upload(buf, np.ascontiguousarray(arr))
    rt.queue.finish()


def get(t, buf, c=1, dtype=np.float32):
    return t.download_planes(buf, c, dtype)


def albedo_term(a, eps=DEMOD_EPS):
    term = np.maximum(a, eps)
    miss = np.all(a == 0, axis=-1, keepdims=True)
    return np.where(miss, 1.0, term).astype(np.float32)


def sanitise(x):
    return np.where(np.isfinite(x), x, 0).astype(np.float32)


def sane(x):
    """Sanitised radiance: non-finite -> 0, clamped to [0, RADIANCE_MAX]."""
    return np.clip(sanitise(x), 0, RADIANCE_MAX).astype(np.float32)


def sanitised_gbuffer(f):
    """(normal, position, depth) with every sample that has a non-finite component, or depth <= 0, a miss."""
    bad = (~np.isfinite(f.normal).all(-1)) | (~np.isfinite(f.position).all(-1)) | ~np.isfinite(f.depth) | \
        ~(f.depth > 0)
    return (np.where(bad[..., None], 0, f.normal), np.where(bad[..., None], 0, f.position), np.where(bad, 0, f.depth),
            bad)


def ref_chains(f, light, term):
    """Each chain's demodulated input (3, H, W) for Temporal.load(light=...)."""
    if light == "split":
        parts = [sane(f.direct), sane(f.indirect)]
    elif light == "split_filtered":
        parts = [np.maximum(sane(f.color) - sane(f.indirect), 0), sane(f.indirect)]
    elif light == "emission":
        parts = [np.maximum(sane(f.color) - sane(f.emission), 0)]
    else:
        parts = [sane(f.color)]
    return [planar(x / term).reshape(3, H, W) for x in parts]


def ref_depth_fwidth(z):
    """SVGF's fwidth(z): per axis the smaller one-sided |difference| to a hit neighbour (0 without
    one), the larger of the two axes."""
    H, W = z.shape
    none = np.inf
    zp = np.pad(z, 1, mode="constant")  # outside the image: no neighbour
    g = []
    for a, b in ((zp[1:-1, :-2], zp[1:-1, 2:]), (zp[:-2, 1:-1], zp[2:, 1:-1])):
        e = np.minimum(np.where(a > 0, np.abs(z - a), none), np.where(b > 0, np.abs(z - b), none))
        g.append(np.where(np.isfinite(e), e, 0.0))
    return np.maximum(g[0], g[1])


def ref_reproject(cur, prev, prev_w2c, jit_grid, pos_limit, normal_limit, depth_tol=None, min_weight=0.0):
    """Per pixel: x0, y0, four renormalised weights, accepted, prev_x, prev_y, decision margin.

    depth_tol: (depth_limit, depth_eps) to add SVGF's depth test; min_weight: smallest accepted
    bilinear weight of the passing taps."""
    p = cur.position.astype(np.float64)
    hit = cur.depth > 0
    hp = np.concatenate([p, np.ones((H, W, 1))], axis=-1)
    # Misses: the sample ray's direction as a point at infinity.
    ys, xs = np.mgrid[0:H, 0:W]
    sx = (xs + 0.5 + cur.jitter[0]) / W * 2 - 1
    sy = 1 - (ys + 0.5 + cur.jitter[1]) / H * 2
    ndc = np.stack([sx, sy, np.full_like(sx, 0.5), np.ones_like(sx)], -1)
    wp = ndc @ np.linalg.inv(cur.world_to_clip).T
    d = wp[..., :3] / wp[..., 3:] - cur.camera_position
    hp = np.where(hit[..., None], hp, np.concatenate([d, np.zeros((H, W, 1))], -1))
    clip = hp @ np.asarray(prev_w2c, dtype=np.float64).T
    px = (clip[..., 0] / clip[..., 3] * 0.5 + 0.5) * W
    py = (0.5 - clip[..., 1] / clip[..., 3] * 0.5) * H
    u = np.clip(px - 0.5 - jit_grid[0], -4, W + 4)
    v = np.clip(py - 0.5 - jit_grid[1], -4, H + 4)
    x0, y0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fx, fy = u - x0, v - y0
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=0)
    margin = np.ones((H, W), dtype=bool)  # pixels far enough from every decision boundary
    if depth_tol is not None:
        dz = ref_depth_fwidth(cur.depth.astype(np.float64))
        tol = depth_tol[0] * (dz + depth_tol[1])
    for k in range(4):
        sx, sy = x0 + (k & 1), y0 + (k >> 1)
        inside = (sx >= 0) & (sy >= 0) & (sx < W) & (sy < H)
        cx, cy = np.clip(sx, 0, W - 1), np.clip(sy, 0, H - 1)
        dp = ((prev.position[cy, cx] - p) ** 2).sum(-1)
        dn = ((prev.normal[cy, cx].astype(np.float64) - cur.normal) ** 2).sum(-1)
        ok = inside & hit & (clip[..., 3] > 0) & (prev.depth[cy, cx] > 0) & (dp < pos_limit) & (dn < normal_limit)
        margin &= (np.abs(dp - pos_limit) > 1e-3 * pos_limit) & (np.abs(dn - normal_limit) > 1e-4)
        if depth_tol is not None:
            dd = np.abs(prev.depth[cy, cx] - cur.depth)
            ok &= dd <= tol
            margin &= np.abs(dd - tol) > 1e-4 * (tol + 1e-6)
        w[k] = np.where(ok, w[k], 0)
    tot = w.sum(0)
    margin &= (np.abs(fx - np.round(fx)) > 1e-3) & (np.abs(fy - np.round(fy)) > 1e-3)
    acc = (tot > 0) & (tot >= min_weight)
    if min_weight > 0:
        margin &= np.abs(tot - min_weight) > 1e-4
    wn = np.where(acc, w / np.where(tot > 0, tot, 1), 0)
    return x0, y0, wn, acc.astype(np.float32), u + 0.5, v + 0.5, margin


@pytest.fixture()
def rng():
    return np.random.default_rng(7)


def random_frame(rng, nan=True):
    seq = SyntheticSequence(W, H, frames=2, seed=3)
    f = seq[1]
    if nan:
        for buf in (f.color, f.albedo, f.normal, f.position):
            bad = rng.random(buf.shape) < 0.03
            buf[bad] = rng.choice(np.array([np.nan, np.inf, -np.inf], np.float32), size=int(bad.sum()))
        f.depth[rng.random(f.depth.shape) < 0.03] = np.nan
        f.color[rng.random(f.color.shape) < 0.05] *= -1
    return f


def poison_light(rng, f):
    """NaN/Inf and negative values in the optional light channels too."""
    for buf in (f.emission, f.direct, f.indirect):
        bad = rng.random(buf.shape) < 0.03
        buf[bad] = rng.choice(np.array([np.nan, np.inf, -np.inf], np.float32), size=int(bad.sum()))
        buf[rng.random(buf.shape) < 0.03] *= -1
    return f


@pytest.mark.parametrize("light", ["colour", "emission", "split", "split_filtered"])
def test_ingest_matches_numpy(runtime, rng, light):
    """Sanitising and the chains' demodulation (denoisers/light.py's four modes)."""
    f = poison_light(rng, random_frame(rng))
    t = Temporal(runtime, W, H)
    t.load(f, light=light, color=True)
    c = sane(f.color)
    a = np.maximum(sanitise(f.albedo), 0)
    nr, pos, dep, bad = sanitised_gbuffer(f)
    np.testing.assert_array_equal(hwc(get(t, t.color, 3)), c)
    np.testing.assert_array_equal(hwc(get(t, t.albedo, 3)), a)
    np.testing.assert_array_equal(hwc(get(t, t.normal, 3)), nr)
    np.testing.assert_array_equal(hwc(get(t, t.position, 3)), pos)
    np.testing.assert_array_equal(get(t, t.depth)[0], dep)
    refs = ref_chains(f, light, albedo_term(a))
    assert len(t.chains) == len(refs) == (2 if light.startswith("split") else 1)
    for buf, ref in zip(t.chains, refs):
        np.testing.assert_allclose(get(t, buf, 3), ref, rtol=2e-6, atol=0)
        assert np.isfinite(ref).all() and ref.max() > 0
    assert bad.any() and (f.albedo == 0).all(-1).any()
    if light == "emission":  # the subtraction clamps at 0 somewhere
        assert (sane(f.color) < sane(f.emission)).any()
    if light == "split_filtered":
        assert (sane(f.color) < sane(f.indirect)).any()


def test_ingest_without_reprojection_leaves_the_taps(runtime, rng):
    """noisy's variant: no reprojection, no chain, only the sanitised planes."""
    f = random_frame(rng)
    t = Temporal(runtime, W, H)
    put(runtime, t.accepted, np.full((H, W), 7, np.float32))
    put(runtime, t.illum, np.full((3, H, W), 7, np.float32))
    t.load(f, reproject=False, color=True, demodulate=False)
    np.testing.assert_array_equal(hwc(get(t, t.color, 3)), sane(f.color))
    assert (get(t, t.accepted) == 7).all() and (get(t, t.illum, 3) == 7).all()


def test_demodulation_is_invertible(runtime, rng):
    f = random_frame(rng, nan=False)
    f.albedo[rng.random((H, W)) < 0.1] = 0.0
    f.albedo[rng.random(f.albedo.shape) < 0.1] = 1e-5  # below the epsilon
    t = Temporal(runtime, W, H)
    t.load(f)
    np.testing.assert_allclose(t.resolve(t.illum), np.maximum(f.color, 0), rtol=3e-6, atol=1e-30)
    x = rng.random((H, W, 3), dtype=np.float32) * 10
    src = runtime.floats(3 * N)
    put(runtime, src, planar(x))
    term = albedo_term(np.maximum(f.albedo, 0))
    np.testing.assert_allclose(t.resolve(src), x * term, rtol=2e-6)


@pytest.mark.parametrize("depth_test, min_weight", [(False, 0.0), (True, 0.0), (True, 0.3)])
def test_reproject_matches_numpy(runtime, rng, depth_test, min_weight):
    seq = SyntheticSequence(W, H, frames=3, seed=1, orbit_deg_per_frame=2.0)
    f0, f1 = seq[0], seq[1]
    # Perturb the previous G-buffer so that every test rejects a share of taps.
    f0.position += rng.normal(0, 0.05, f0.position.shape).astype(np.float32)
    f0.normal += rng.normal(0, 0.25, f0.normal.shape).astype(np.float32)
    f0.depth[f0.depth > 0] += rng.normal(0, 1.5, int((f0.depth > 0).sum())).astype(np.float32)
    t = Temporal(runtime, W, H, pos_limit=0.01, normal_limit=0.25, depth_test=depth_test,
                 min_tap_weight=min_weight)
    t.load(f0)
    assert get(t, t.accepted).max() == 0  # first frame: nothing to reproject into
    t.end_frame()
    t.load(f1)
    x0, y0, wn, acc, qx, qy, margin = ref_reproject(
        f1, f0, f0.world_to_clip, f1.jitter, 0.01, 0.25,
        (t.depth_limit, t.depth_eps) if depth_test else None, min_weight)
    hit = f1.depth > 0
    m = margin & hit
    assert m.mean() > 0.5
    if depth_test:  # the depth test itself rejects some pixels the other tests accept
        acc_nodepth = ref_reproject(f1, f0, f0.world_to_clip, f1.jitter, 0.01, 0.25, None, min_weight)[3]
        assert (acc_nodepth - acc)[m].sum() > 10
    if min_weight > 0:  # and the weight threshold some that pass every tap test
        acc_any = ref_reproject(f1, f0, f0.world_to_clip, f1.jitter, 0.01, 0.25, (t.depth_limit, t.depth_eps))[3]
        assert (acc_any - acc)[m].sum() > 10
    got_acc = get(t, t.accepted)[0]
    np.testing.assert_array_equal(got_acc[m], acc[m])
    assert 0.2 < acc[hit].mean() < 0.95  # the test exercises both outcomes
    np.testing.assert_array_equal(get(t, t.tap_x0, 1, np.int32)[0][m], x0[m])
    np.testing.assert_array_equal(get(t, t.tap_y0, 1, np.int32)[0][m], y0[m])
    np.testing.assert_allclose(get(t, t.tap_w, 4)[:, m], wn[:, m], atol=2e-4)
    np.testing.assert_allclose(get(t, t.prev_x)[0][hit], qx[hit], atol=2e-3)
    np.testing.assert_allclose(get(t, t.prev_y)[0][hit], qy[hit], atol=2e-3)
    sky = ~hit
    assert sky.mean() > 0.1
    np.testing.assert_allclose(get(t, t.prev_x)[0][sky], qx[sky], atol=5e-3)  # misses follow the rotation
    np.testing.assert_allclose(get(t, t.prev_y)[0][sky], qy[sky], atol=5e-3)
    assert (get(t, t.accepted)[0][~hit] == 0).all()  # misses are never accepted
    sums = get(t, t.tap_w, 4).sum(0)
    np.testing.assert_allclose(sums[got_acc > 0], 1.0, atol=1e-5)
    assert (sums[got_acc == 0] == 0).all()


def random_taps(rng):
    """Random tap planes as the reprojection leaves them: off-image taps rejected, weights renormalised."""
    x0 = rng.integers(-1, W, (H, W)).astype(np.int32)
    y0 = rng.integers(-1, H, (H, W)).astype(np.int32)
    w = rng.random((4, H, W)).astype(np.float32) * (rng.random((4, H, W)) < 0.7)
    for k in range(4):  # taps off the image are never accepted
        sx, sy = x0 + (k & 1), y0 + (k >> 1)
        w[k][(sx < 0) | (sy < 0) | (sx >= W) | (sy >= H)] = 0
    tot = w.sum(0)
    w = np.where(tot > 0, w / np.where(tot > 0, tot, 1), 0).astype(np.float32)
    return x0, y0, w, (tot > 0).astype(np.float32)


def put_taps(runtime, t, taps):
    for buf, arr in zip((t.tap_x0, t.tap_y0, t.tap_w, t.accepted), taps):
        put(runtime, buf, arr)


def get_taps(t):
    return (get(t, t.tap_x0, 1, np.int32)[0], get(t, t.tap_y0, 1, np.int32)[0], get(t, t.tap_w, 4),
            get(t, t.accepted)[0])


def ref_accumulate(src, prev, plen, taps, alpha_min):
    """(C, H, W) blend of src into the bilinearly sampled history, and the new length."""
    x0, y0, w, acc = taps
    hval = np.zeros(src.shape)
    hlen = np.zeros((H, W))
    for k in range(4):
        sx = np.clip(x0 + (k & 1), 0, W - 1)
        sy = np.clip(y0 + (k >> 1), 0, H - 1)
        hval += w[k] * prev[:, sy, sx]
        hlen += w[k] * plen[sy, sx]
    n = np.where(acc > 0, np.floor(hlen + 0.5), 0)
    a = np.where(n > 0, np.maximum(1 / (n + 1), alpha_min), 1.0)
    return (1 - a) * hval + a * src, n + 1


def test_accumulate_matches_numpy(runtime, rng):
    """resolve(src, hist) blends src into the history on this frame's taps (the accumulation of load())."""
    t = Temporal(runtime, W, H)
    C = 3
    for alpha_min in (0.2, 0.0):
        hist = History(runtime, W, H)
        src = rng.random((C, H, W), dtype=np.float32)
        prev = rng.random((C, H, W), dtype=np.float32) * 4
        plen = rng.integers(0, 12, (H, W)).astype(np.float32)
        taps = random_taps(rng)
        put_taps(runtime, t, taps)
        put(runtime, hist.prev, prev)
        put(runtime, hist.prev_len, plen)
        sbuf = runtime.floats(C * N)
        put(runtime, sbuf, src)
        out = t.resolve(sbuf, hist, alpha_min, modulate=False)
        ref, ref_len = ref_accumulate(src, prev, plen, taps, alpha_min)
        np.testing.assert_allclose(np.moveaxis(out, -1, 0), ref, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(get(t, hist.out, C), ref, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(get(t, hist.out_len)[0], ref_len)
        # Rejected pixels take the new sample alone.
        acc = taps[3]
        np.testing.assert_array_equal(get(t, hist.out, C)[:, acc == 0], src[:, acc == 0])


@pytest.mark.parametrize("depth_test, light", [(False, "colour"), (True, "colour"), (False, "emission"),
                                               (True, "split"), (False, "split_filtered")])
def test_fused_ingest_matches_numpy(runtime, rng, depth_test, light):
    """load(frame, hists): sanitise + demodulate + reproject + accumulate each chain in one pass."""
    from dataclasses import replace

    seq = SyntheticSequence(W, H, frames=3, seed=2, orbit_deg_per_frame=1.0, nan_fraction=0.02)
    count = 2 if light.startswith("split") else 1
    t = Temporal(runtime, W, H, depth_test=depth_test, pos_limit=0.01)
    hists = [History(runtime, W, H) for _ in range(count)]
    for h in hists:
        put(runtime, h.prev, rng.random((3, H, W), dtype=np.float32))
    prev_frame = None
    for f in seq:
        f = poison_light(rng, f)
        if depth_test:  # depth noise that only the depth test sees
            hit = f.depth > 0
            f.depth[hit] += rng.normal(0, 1.5, int(hit.sum())).astype(np.float32)
        prev = [(get(t, h.prev, 3), get(t, h.prev_len)[0]) for h in hists]
        t.load(f, hists if count == 2 else hists[0], 0.2, light=light)
        a = np.maximum(sanitise(f.albedo), 0)
        nr, pos, dep, _ = sanitised_gbuffer(f)
        np.testing.assert_array_equal(hwc(get(t, t.albedo, 3)), a)
        np.testing.assert_array_equal(hwc(get(t, t.normal, 3)), nr)
        np.testing.assert_array_equal(hwc(get(t, t.position, 3)), pos)
        np.testing.assert_array_equal(get(t, t.depth)[0], dep)
        taps = get_taps(t)
        cur = replace(f, normal=nr, position=pos, depth=dep)
        if prev_frame is None:
            assert taps[3].max() == 0
        else:  # the taps against the NumPy reprojection of the sanitised G-buffers
            x0, y0, wn, acc, qx, qy, margin = ref_reproject(
                cur, prev_frame, prev_frame.world_to_clip, f.jitter, 0.01, t.normal_limit,
                (t.depth_limit, t.depth_eps) if depth_test else None)
            m = margin & (dep > 0)
            assert m.mean() > 0.5 and 0.3 < acc[m].mean() < 0.99
            if depth_test:  # the depth test itself rejects some pixels the other tests accept
                acc_any = ref_reproject(cur, prev_frame, prev_frame.world_to_clip, f.jitter, 0.01, t.normal_limit)[3]
                assert (acc_any - acc)[m].sum() > 10
            np.testing.assert_array_equal(taps[3][m], acc[m])
            np.testing.assert_array_equal(taps[0][m], x0[m])
            np.testing.assert_allclose(taps[2][:, m], wn[:, m], atol=2e-4)
        for c, (h, ref_in, (hp, hl)) in enumerate(zip(hists, ref_chains(f, light, albedo_term(a)), prev)):
            ref, ref_len = ref_accumulate(ref_in, hp, hl, taps, 0.2)
            np.testing.assert_allclose(get(t, h.out, 3), ref, rtol=2e-5, atol=1e-6, err_msg=f"chain {c}")
            np.testing.assert_array_equal(get(t, h.out_len)[0], ref_len)
        for h in hists:
            h.swap()
        t.end_frame()
        prev_frame = cur
    assert taps[3][dep > 0].mean() > 0.5  # history was reused


def ref_taa(src, hist, qx, qy, has, alpha=0.2, space="tonemapped"):
    authors = space == "authors"

    def tm(x):
        return np.clip(np.maximum(x, 0) ** 0.454545, 0, 1) if authors else x / (1 + x)

    def ycc(c):
        r, g, b = c[..., 0], c[..., 1], c[..., 2]
        return np.stack([0.25 * r + 0.5 * g + 0.25 * b, 0.5 * r - 0.5 * b, -0.25 * r + 0.5 * g - 0.25 * b], -1)

    def rgb(c):
        y, co, cg = c[..., 0], c[..., 1], c[..., 2]
        return np.stack([y + co - cg, y + cg, y - co - cg], -1)

    c = tm(src.astype(np.float64))
    pad = np.pad(c, ((1, 1), (1, 1), (0, 0)), mode="edge")
    nb = np.stack([ycc(pad[dy:dy + H, dx:dx + W]) for dy in range(3) for dx in range(3)])
    lo, hi = nb.min(0), nb.max(0)
    if authors:  # the mean of the box's and the cross's bounds
        cross = nb[[1, 3, 4, 5, 7]]
        lo, hi = (lo + cross.min(0)) / 2, (hi + cross.max(0)) / 2
    u, v = qx - 0.5, qy - 0.5
    x0, y0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fx, fy = (u - x0)[..., None], (v - y0)[..., None]
    xa, xb = np.clip(x0, 0, W - 1), np.clip(x0 + 1, 0, W - 1)
    ya, yb = np.clip(y0, 0, H - 1), np.clip(y0 + 1, 0, H - 1)
    h = (1 - fy) * ((1 - fx) * hist[ya, xa] + fx * hist[ya, xb]) + fy * ((1 - fx) * hist[yb, xa] + fx * hist[yb, xb])
    hc = rgb(np.clip(ycc(h), lo, hi))
    r = np.clip((1 - alpha) * hc + alpha * c, 0, 1.0 if authors else 0.99999994)
    on = has & (qx >= 0) & (qy >= 0) & (qx < W) & (qy < H)
    dec = (lambda x: x ** 2.2) if authors else (lambda x: x / (1 - x))  # noqa: E731
    out = np.where(on[..., None], dec(r), dec(c) if authors else src)
    nxt = np.where(on[..., None], r, c)
    return out, nxt, on


@pytest.mark.parametrize("space", ["tonemapped", "authors"])
def test_taa_matches_numpy(runtime, rng, space):
    t = Temporal(runtime, W, H, taa_space=space)
    src = (rng.random((H, W, 3)) ** 4 * 20).astype(np.float32)
    hist = rng.random((H, W, 3)).astype(np.float32) * 0.9
    qx = rng.uniform(-2, W + 2, (H, W)).astype(np.float32)
    qy = rng.uniform(-2, H + 2, (H, W)).astype(np.float32)
    sbuf = runtime.floats(3 * N)
    put(runtime, sbuf, planar(src))
    put(runtime, t.taa.history, planar(hist))
    put(runtime, t.prev_x, qx)
    put(runtime, t.prev_y, qy)
    t.taa.valid = True
    out = t.resolve(sbuf, modulate=False, taa=True)
    ref, nxt, on = ref_taa(src, hist, qx, qy, True, space=space)
    assert 0.5 < on.mean() < 1
    np.testing.assert_allclose(out, ref, rtol=2e-4, atol=1e-5)
    np.testing.assert_allclose(hwc(get(t, t.taa.next, 3)), nxt, rtol=1e-5, atol=1e-6)
    if space == "authors":  # the box and cross bounds differ from the box alone somewhere
        assert np.abs(ref - ref_taa(src, hist, qx, qy, True)[0]).max() > 0.01
        assert out.max() <= 1.0
    # First frame: the input passes through (in the authors' domain: clamped to LDR).
    t.taa.valid = False
    out = t.resolve(sbuf, modulate=False, taa=True)
    if space == "authors":
        np.testing.assert_allclose(out, np.clip(src, 0, 1), rtol=2e-4, atol=1e-5)
    else:
        np.testing.assert_array_equal(out, src)


@pytest.mark.parametrize("taa, light", [(False, "colour"), (True, "colour"), (False, "split"), (True, "emission")])
def test_fused_resolve_matches_numpy(runtime, rng, taa, light):
    """resolve(src, hist, src1=, emission=, taa=): accumulate + remodulate (+ chains, emission)
    (+ TAA) + interleave."""
    f = poison_light(rng, random_frame(rng))
    t = Temporal(runtime, W, H)
    t.load(f, light=light)
    term = albedo_term(np.maximum(sanitise(f.albedo), 0))
    hist = History(runtime, W, H)
    src = (rng.random((3, H, W)) ** 4 * 20).astype(np.float32)
    src1 = (rng.random((3, H, W)) ** 4 * 5).astype(np.float32)
    # A filter that extrapolates below 0 (below -1 too, where x/(1+x) changes sign), or returns NaN.
    src[rng.random(src.shape) < 0.05] *= -1
    src1[rng.random(src1.shape) < 0.05] = -3.0
    src[0, 2, 3], src1[1, 4, 5] = np.nan, np.inf
    prev = rng.random((3, H, W), dtype=np.float32) * 4
    plen = rng.integers(0, 12, (H, W)).astype(np.float32)
    taps = random_taps(rng)
    put_taps(runtime, t, taps)
    put(runtime, hist.prev, prev)
    put(runtime, hist.prev_len, plen)
    taa_hist = rng.random((H, W, 3)).astype(np.float32) * 0.9
    qx = rng.uniform(-2, W + 2, (H, W)).astype(np.float32)
    qy = rng.uniform(-2, H + 2, (H, W)).astype(np.float32)
    put(runtime, t.taa.history, planar(taa_hist))
    put(runtime, t.prev_x, qx)
    put(runtime, t.prev_y, qy)
    t.taa.valid = True
    sbuf, sbuf1 = runtime.floats(3 * N), runtime.floats(3 * N)
    put(runtime, sbuf, src)
    put(runtime, sbuf1, src1)
    extra = {"src1": sbuf1, "emission": True} if light == "split" else {"emission": True} if light != "colour" else {}
    out = t.resolve(sbuf, hist, 0.1, taa=taa, **extra)
    acc, acc_len = ref_accumulate(src, prev, plen, taps, 0.1)
    np.testing.assert_allclose(get(t, hist.out, 3), acc, rtol=1e-5, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(get(t, hist.out_len)[0], acc_len)
    rgb = hwc(acc) * term
    if light == "split":
        rgb = rgb + hwc(src1) * term
    assert (rgb < -1).any() and not np.isfinite(rgb).all()
    rgb = sane(rgb)  # the remodulated radiance, sanitised as the input was
    if light != "colour":
        rgb = rgb + sane(f.emission)
    if taa:
        ref, nxt, on = ref_taa(rgb, taa_hist, qx, qy, True)
        assert 0.5 < on.mean() < 1
        np.testing.assert_allclose(out, ref, rtol=3e-4, atol=1e-5)
        np.testing.assert_allclose(hwc(get(t, t.taa.next, 3)), nxt, rtol=2e-5, atol=1e-6)
    else:
        np.testing.assert_allclose(out, rgb, rtol=2e-5, atol=1e-6)
    assert set(runtime_stages(runtime, t, sbuf, taa)) == ({"resolve", "taa", "output"} if taa else {"resolve"})


def runtime_stages(runtime, t, buf, taa):
    """The timing stages of one resolve."""
    runtime.begin_frame()
    t.resolve(buf, taa=taa)
    return runtime.end_frame().stages


def test_resolve_needs_the_emission_it_adds(runtime, rng):
    t = Temporal(runtime, W, H)
    t.load(random_frame(rng))
    with pytest.raises(ValueError, match="emission"):
        t.resolve(t.illum, emission=True)
    with pytest.raises(ValueError, match="remodulated"):
        t.resolve(t.illum, src1=t.illum, modulate=False)


def test_fused_passes_match_separate_passes(runtime):
    """The accumulate baseline's pipeline in two fused passes and as separate steps."""
    seq = SyntheticSequence(W, H, frames=4, nan_fraction=0.01, orbit_deg_per_frame=2.0)
    sep, sep_acc, _, _ = run_accumulate(runtime, seq, taa=True, depth_test=True)
    fus, fus_acc, _, _ = run_accumulate(runtime, seq, taa=True, depth_test=True, fused=True)
    for a, b in zip(sep, fus):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)
    for a, b in zip(sep_acc, fus_acc):
        np.testing.assert_array_equal(a, b)
    assert np.abs(sep[-1] - sep[0]).max() > 0.1  # the frames differ: history was used


def test_download_rgb_interleaves(runtime, rng):
    t = Temporal(runtime, W, H)
    x = rng.random((H, W, 3), dtype=np.float32)
    buf = runtime.floats(3 * N)
    put(runtime, buf, planar(x))
    np.testing.assert_array_equal(t.download_rgb(buf), x)


def run_accumulate(runtime, seq, alpha_min=0.2, taa=False, fused=False, **kw):
    """The accumulate baseline's pipeline; unfused: the chain stored by ingest, accumulated by resolve."""
    t = Temporal(runtime, seq.width, seq.height, **kw)
    hist = History(runtime, seq.width, seq.height)
    outs, accs, illums = [], [], []
    for f in seq:
        if fused:
            t.load(f, hist, alpha_min)
            img = t.resolve(hist.out, taa=taa)
        else:
            t.load(f)
            illums.append(t.download_planes(t.illum, 3))
            img = t.resolve(t.illum, hist, alpha_min, taa=taa)
        outs.append(img)
        accs.append(t.download_planes(t.accepted)[0])
        t.last_accum = t.download_planes(hist.out, 3)
        hist.swap()
        t.end_frame()
    return outs, accs, illums, t


def test_camera_cut_rejects_every_tap(runtime):
    seq = SyntheticSequence(W, H, frames=5, cut_at=3)
    outs, accs, _, _ = run_accumulate(runtime, seq)
    hit = seq[2].depth > 0
    assert accs[2][hit].mean() > 0.9  # before the cut history is reused
    assert accs[3].max() == 0  # at the cut every tap is rejected
    # ...so the output is exactly the sanitised new frame: nothing ghosts.
    np.testing.assert_allclose(outs[3], np.maximum(seq[3].color, 0), rtol=3e-6)
    assert accs[4][seq[4].depth > 0].mean() > 0.9


def test_static_camera_converges_to_mean(runtime):
    seq = SyntheticSequence(W, H, frames=12, static=True, jitter=True)
    outs, accs, illums, t = run_accumulate(runtime, seq, alpha_min=0.0)
    hit = seq[-1].depth > 0
    # Jitter moves samples across silhouettes, where the G-buffer test rightly rejects.
    always = np.all(accs[1:], axis=0) > 0
    assert always[hit].mean() > 0.9
    # Away from silhouettes (same surface in every frame) the own pixel is the only tap.
    frames = list(seq)
    stable = np.all([(np.abs(f.normal - frames[0].normal).max(-1) == 0) & (f.depth > 0) for f in frames], axis=0)
    stable &= np.all([(f.albedo == frames[0].albedo).all(-1) for f in frames], axis=0)
    stable = ndimage_erode(stable)
    assert (always[stable]).all() and stable.mean() > 0.2
    # Pixel-centred history: a static camera reprojects onto itself whatever the jitter.
    np.testing.assert_allclose(t.download_planes(t.prev_x)[0][hit], (np.arange(W) + 0.5)[None, :].repeat(H, 0)[hit],
                               atol=2e-3)
    # With alpha_min 0 the accumulation is the cumulative mean of the inputs.
    mean_illum = hwc(np.mean(illums, axis=0))
    np.testing.assert_allclose(hwc(t.last_accum)[stable], mean_illum[stable], rtol=2e-3, atol=1e-5)
    # ...and the noise goes down.
    ref = seq[-1].reference
    assert np.abs(outs[-1] - ref)[stable].mean() < 0.5 * np.abs(seq[-1].color - ref)[stable].mean()


def test_static_camera_tap_weights_stay_in_unit_interval(runtime):
    # A static camera puts every reprojected u within float rounding of an integer; a fraction
    # rounded below 0 once made a renormalised weight -2.6e5 (a blown-out block in BMFR and GF).
    seq = SyntheticSequence(W, H, frames=16, static=True, jitter=True)
    t = Temporal(runtime, W, H)
    worst = 0.0
    for f in seq:
        t.load(f)
        w = get(t, t.tap_w, 4)
        acc = get(t, t.accepted)[0] > 0
        worst = max(worst, float(np.abs(np.clip(w, 0, 1) - w).max()))
        np.testing.assert_allclose(w.sum(0)[acc], 1.0, atol=1e-5)
        t.end_frame()
    assert worst == 0.0


def ndimage_erode(m):
    """A pixel and its 4 neighbours all set."""
    out = m.copy()
    out[1:] &= m[:-1]
    out[:-1] &= m[1:]
    out[:, 1:] &= m[:, :-1]
    out[:, :-1] &= m[:, 1:]
    return out


def test_history_length_caps_alpha(runtime):
    seq = SyntheticSequence(W, H, frames=8, static=True, jitter=False, noise=False)
    t = Temporal(runtime, W, H)
    hist = History(runtime, W, H)
    for f in seq:
        t.load(f, hist, 0.2)
        hist.swap()
        t.end_frame()
    lens = t.download_planes(hist.prev_len)[0]
    hit = seq[0].depth > 0
    assert (lens[hit] == 8).all() and (lens[~hit] == 1).all()


def test_millimetre_scene_matches_metre_scene(runtime):
    ref = SyntheticSequence(W, H, frames=3, orbit_deg_per_frame=2.0)
    mm = SyntheticSequence(W, H, frames=3, orbit_deg_per_frame=2.0, scale=1000.0)
    _, acc_m, _, tm = run_accumulate(runtime, ref)
    _, acc_mm, _, tmm = run_accumulate(runtime, mm)
    assert tmm.pos_limit == pytest.approx(tm.pos_limit * 1e6, rel=1e-4)
    for a, b in zip(acc_m, acc_mm):
        assert np.mean(a != b) < 0.002
    assert acc_m[2].mean() > 0.5


def test_default_pos_limit_derivation():
    # BMFR's 0.0016 for a 10 m scene at 1280x720.
    assert default_pos_limit(10.0, 1280, 720) == pytest.approx(0.0016, rel=1e-3)
    pos = np.zeros((2, 2, 3), np.float32)
    pos[0, 0] = (1, 2, 3)
    pos[1, 1] = (4, 6, 3)
    depth = np.array([[1, 0], [0, 1]], np.float32)
    assert scene_extent(pos, depth) == pytest.approx(5.0, rel=0.02)
    assert scene_extent(pos, np.zeros((2, 2), np.float32)) is None
    # A handful of far-away hits does not change the extent.
    rng = np.random.default_rng(0)
    many = rng.uniform(0, 10, (100, 100, 3)).astype(np.float32)
    d = np.ones((100, 100), np.float32)
    base = scene_extent(many, d)
    many[0, :5] = 1e6
    assert scene_extent(many, d) == pytest.approx(base, rel=0.02)


def test_depth_test_only_removes_taps(runtime):
    seq = SyntheticSequence(W, H, frames=3, orbit_deg_per_frame=3.0)
    _, a0, _, _ = run_accumulate(runtime, seq)
    _, a1, _, _ = run_accumulate(runtime, seq, depth_test=True)
    assert (a1[2] <= a0[2]).all()
    assert a1[2].sum() > 0.5 * a0[2].sum()


def test_nan_inf_inputs_give_finite_outputs(runtime):
    seq = SyntheticSequence(W, H, frames=5, nan_fraction=0.05)
    outs, accs, illums, _ = run_accumulate(runtime, seq, taa=True)
    for o, il in zip(outs, illums):
        assert np.isfinite(o).all() and np.isfinite(il).all()
    # One bad sample stays one pixel: its neighbours are untouched on the first frame.
    f = seq[0]
    bad = ~np.isfinite(f.color).all(-1)
    assert bad.any()
    good = ~bad
    np.testing.assert_allclose(outs[0][good], np.maximum(f.color, 0)[good], rtol=3e-6)


def test_wrong_frame_shape_is_an_input_error(runtime):
    from denoisebench.core.errors import InputError

    t = Temporal(runtime, W, H)
    f = SyntheticSequence(W, H, frames=1)[0]
    f.depth = f.depth[..., None]
    with pytest.raises(InputError, match="depth has shape"):
        t.load(f)
    g = SyntheticSequence(W + 1, H, frames=1)[0]
    with pytest.raises(InputError, match="expects"):
        t.load(g)


def test_guarded_launch_matches_exact(runtime, monkeypatch):
    """Rows wider than the device's work-group limit use guarded 64x1 groups (e.g. GPUs at 1280 px)."""
    import denoisebench.denoisers.stages as st

    seq = SyntheticSequence(W, H, frames=3, nan_fraction=0.01)
    exact_out, _, exact_illum, t0 = run_accumulate(runtime, seq, taa=True, depth_test=True)
    assert t0.exact and t0.lsize == (W, 1)
    monkeypatch.setattr(st, "launch_shape", lambda rt, w, h: ((st.round_up(w, 64), h), (64, 1), False))
    guard_out, _, guard_illum, t1 = run_accumulate(runtime, seq, taa=True, depth_test=True)
    assert not t1.exact and t1.gsize == (128, H)
    # Vector and scalar paths differ in fast-math division (approximate reciprocals).
    for a, b in zip(exact_out, guard_out):
        np.testing.assert_allclose(a, b, rtol=3e-4, atol=1e-6)
    for a, b in zip(exact_illum, guard_illum):
        np.testing.assert_allclose(a, b, rtol=3e-4, atol=1e-6)


@pytest.mark.parametrize("shape", ["pixel", "segments"])
def test_segment_shapes_match_rows(runtime, monkeypatch, shape):
    """One work-item per pixel (GPU form) and several segments per row give the per-row results."""
    import denoisebench.denoisers.stages as st

    seq = SyntheticSequence(W, H, frames=3, nan_fraction=0.01, orbit_deg_per_frame=2.0)
    row_out, row_acc, row_illum, t0 = run_accumulate(runtime, seq, taa=True, depth_test=True)
    assert t0._seg == W and t0._sgsize == (1, H)
    if shape == "pixel":
        fake = lambda rt, w, h: ((st.round_up(w, 64), h), (64, 1), 1)  # noqa: E731
    else:
        fake = lambda rt, w, h: ((7, h), (1, 1), 14)  # noqa: E731  7 * 14 = 98 >= 97: last segment short
    monkeypatch.setattr(st, "segment_shape", fake)
    seg_out, seg_acc, seg_illum, t1 = run_accumulate(runtime, seq, taa=True, depth_test=True)
    fused_out = run_accumulate(runtime, seq, taa=True, depth_test=True, fused=True)[0]
    assert t1._seg == (1 if shape == "pixel" else 14)
    # Vector and scalar code differ in fast-math division (approximate reciprocals).
    for a, b, c in zip(row_out, seg_out, fused_out):
        np.testing.assert_allclose(a, b, rtol=3e-4, atol=1e-6)
        np.testing.assert_allclose(a, c, rtol=3e-4, atol=1e-6)
    for a, b in zip(row_illum, seg_illum):
        np.testing.assert_allclose(a, b, rtol=3e-4, atol=1e-6)
    for a, b in zip(row_acc, seg_acc):
        assert np.mean(a != b) < 1e-3


def test_copied_inputs_match_inputs_read_in_place(runtime, monkeypatch):
    """Off CPUs the frame is uploaded into device buffers (and the kernels run one work-item per
    pixel): the same outputs as reading the host arrays in place, light paths and TAA included."""
    seq = SyntheticSequence(W, H, frames=3, nan_fraction=0.01, orbit_deg_per_frame=2.0)

    def run():
        t = Temporal(runtime, W, H, depth_test=True)
        hists = [History(runtime, W, H), History(runtime, W, H)]
        outs, uploads = [], []
        for f in seq:
            runtime.begin_frame()
            t.load(f, hists, 0.2, light="split")
            outs.append(t.resolve(hists[0].out, src1=hists[1].out, emission=True, taa=True))
            uploads.append(runtime.end_frame().traffic["upload"][0])
            for h in hists:
                h.swap()
            t.end_frame()
        return outs, uploads

    cpu, up_cpu = run()
    monkeypatch.setattr(type(runtime), "is_cpu", property(lambda self: False))
    other, up_other = run()
    from denoisebench.denoisers.stages import MATS_SIZE

    block = 4 * MATS_SIZE
    assert up_cpu == [block] * 3  # only the camera block
    assert up_other == [block + 4 * W * H * (13 + 9)] * 3  # and the frame's five arrays and three light channels
    for a, b in zip(cpu, other):
        np.testing.assert_allclose(b, a, rtol=3e-4, atol=1e-6)


def test_huge_radiance_on_dark_albedo_stays_finite(runtime, rng):
    # A 3e38 firefly on a near-black albedo must not overflow demodulation or accumulation.
    from denoisebench.denoisers.baselines import Accumulate

    f = random_frame(rng)
    f.color[5, 7] = 3e38
    f.albedo[5, 7] = 1e-4
    t = Temporal(runtime, W, H)
    t.load(f)
    illum = hwc(get(t, t.illum, 3))
    assert np.isfinite(illum).all()
    assert illum.max() <= RADIANCE_MAX / DEMOD_EPS * (1 + 1e-6)
    acc = Accumulate(runtime, W, H)
    for _ in range(3):
        assert np.isfinite(acc.process(f)).all()


@pytest.mark.parametrize("cls", ["Ingest", "Resolve", "TAA"])
def test_declared_ports_are_the_kernels_buffers(runtime, cls):
    """Each pass's reflect() names exactly the buffer arguments of its kernel (OpenCL's argument info)."""
    from denoisebench.denoisers import stages

    p = getattr(stages, cls)
    spec = runtime.arg_spec(stages.stages_kernel(runtime, p.kernel))
    buffers = {name for name, pointer, _ in spec if pointer}
    r = p.reflect()
    declared = [port["name"] for port in r["inputs"] + r["outputs"]]
    assert len(declared) == len(set(declared)) and set(declared) == buffers
    assert all(port["planes"] >= 1 for port in r["inputs"] + r["outputs"])


def test_taa_state_follows_the_frames(runtime):
    seq = SyntheticSequence(W, H, frames=2, seed=3)
    t = Temporal(runtime, W, H)
    t.load(seq[0])
    t.resolve(t.illum, taa=True)
    assert not t.taa.valid and t.taa.ran
    first = t.taa.next
    t.end_frame()
    assert t.taa.valid and not t.taa.ran and t.taa.history is first
    t.load(seq[1])
    t.resolve(t.illum)  # no TAA this frame: the history is kept and no longer valid afterwards
    t.end_frame()
    assert not t.taa.valid and t.taa.history is first
    t.reset()
    assert not t.taa.valid
