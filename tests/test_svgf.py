"""SVGF (denoisers/svgf.py, kernels/svgf.cl) against a NumPy reference of the same algorithm.

The reference below is written from the paper (Schied et al. 2017) and the choices
documented in docs/SVGF.md; each OpenCL stage is fed the same inputs as the reference
(the shared reprojection taps are taken from the device) and compared within float
tolerance.
"""
from __future__ import annotations

import numpy as np
import pytest

from denoisebench.denoisers.svgf import SVGF, SVGFFalcor
from denoisebench.harness.synthetic import SyntheticSequence
from test_stages import ref_depth_fwidth

# float16 helpers make PoCL's clang print ABI notes; the build itself succeeds.
pytestmark = pytest.mark.filterwarnings("ignore:Non-empty compiler output")

LUMA = np.array([0.2126, 0.7152, 0.0722])
H_LOG = {0: 1.0, 1: 2.0 / 3.0, 2: 1.0 / 6.0}  # B3 spline (1/16, 1/4, 3/8) scaled to 1 at the centre
EPS_Z_REL, EPS_VAR = 1e-4, 1e-10


# ---- NumPy reference ---------------------------------------------------------------
def shift(a, dx, dy):
    """b[y, x] = a[y + dy, x + dx], zero outside (leading axes kept)."""
    H, W = a.shape[-2:]
    b = np.zeros_like(a)
    ys, yd = slice(max(dy, 0), H + min(dy, 0)), slice(max(-dy, 0), H + min(-dy, 0))
    xs, xd = slice(max(dx, 0), W + min(dx, 0)), slice(max(-dx, 0), W + min(-dx, 0))
    b[..., yd, xd] = a[..., ys, xs]
    return b


def npow(d, sigma_n):
    return np.where(d > 0, np.maximum(d, 0.0) ** sigma_n, 0.0)


def ref_guides(depth, normal, fwidth):
    """(6, H, W): z, unit normal, depth term (gx, gy) or (fwidth, 0)."""
    z = depth.astype(np.float64)
    hit = z > 0
    n = np.moveaxis(normal.astype(np.float64), -1, 0)
    ln = np.sqrt((n ** 2).sum(0))
    n = np.where(hit & (ln > 0), n / np.where(ln > 0, ln, 1), 0.0)
    H, W = z.shape
    inside = np.ones_like(z)
    g = []
    for dx, dy in ((1, 0), (0, 1)):
        zm, zp = shift(z, -dx, -dy), shift(z, dx, dy)
        okm, okp = (shift(inside, -dx, -dy) > 0) & (zm > 0), (shift(inside, dx, dy) > 0) & (zp > 0)
        dm, dp = np.where(okm, z - zm, 0.0), np.where(okp, zp - z, 0.0)
        gg = np.where(okm & okp, np.where(np.abs(dm) < np.abs(dp), dm, dp), np.where(okm, dm, dp))
        g.append(np.where(hit, gg, 0.0))
    if fwidth:
        g = [np.maximum(np.maximum(np.abs(g[0]), np.abs(g[1])), 1e-8), np.zeros_like(z)]
    return np.stack([np.maximum(z, 0), *n, *g])


def depth_exponent(gd, i, j, step, sigma_z, fwidth):
    """|z_p - z_q| / denominator for the tap at offset (i, j) * step."""
    zp, zq = gd[0], shift(gd[0], i * step, j * step)
    if fwidth:
        return np.abs(zp - zq) / (np.maximum(gd[4], 1e-8) * step * np.hypot(i, j))
    den = np.abs(sigma_z * (gd[4] * i * step + gd[5] * j * step)) + np.maximum(EPS_Z_REL * zp, 1e-20)
    return np.abs(zp - zq) / den


def ref_accumulate(illum, taps, hist_c, hist_acc, hist_n, cur, prev, *, alpha, alpha_m, fallback, limits):
    """acc (5, H, W): R, G, B, m1, m2 and its length (H, W); also the fallback mask."""
    x0, y0, tw, accepted, px, py = taps
    H, W = illum.shape[1:]
    lum = (illum * LUMA[:, None, None]).sum(0)
    pc = np.zeros((3, H, W)); pm = np.zeros((2, H, W)); pl = np.zeros((H, W))
    ok = accepted > 0
    for k in range(4):
        xs = np.clip(x0 + (k & 1), 0, W - 1); ys = np.clip(y0 + (k >> 1), 0, H - 1)
        w = np.where(ok, tw[k], 0.0)
        pc += w * hist_c[:, ys, xs]; pm += w * hist_acc[3:5, ys, xs]; pl += w * hist_n[ys, xs]
    fb = np.zeros((H, W), bool)
    if fallback:
        pos, nrm, z = cur
        ppos, pnrm, pz = prev
        pos_limit, normal_limit, depth_limit, depth_eps = limits
        dz = ref_depth_fwidth(z)
        todo = ~ok & (z > 0) & (px >= 0) & (py >= 0)
        cx, cy = np.floor(px).astype(int), np.floor(py).astype(int)
        sc = np.zeros((3, H, W)); sm = np.zeros((2, H, W)); sl = np.zeros((H, W)); cnt = np.zeros((H, W))
        for yy in (-1, 0, 1):
            for xx in (-1, 0, 1):
                qx, qy = cx + xx, cy + yy
                inb = todo & (qx >= 0) & (qy >= 0) & (qx < W) & (qy < H)
                qxc, qyc = np.clip(qx, 0, W - 1), np.clip(qy, 0, H - 1)
                zq = pz[qyc, qxc]
                dp = ((ppos[:, qyc, qxc] - pos) ** 2).sum(0)
                dn = ((pnrm[:, qyc, qxc] - nrm) ** 2).sum(0)
                good = inb & (zq > 0) & (dp < pos_limit) & (dn < normal_limit)
                good &= np.abs(zq - z) <= depth_limit * (dz + depth_eps)
                sc += good * hist_c[:, qyc, qxc]; sm += good * hist_acc[3:5, qyc, qxc]
                sl += good * hist_n[qyc, qxc]; cnt += good
        fb = cnt > 0
        r = np.where(fb, 1.0 / np.maximum(cnt, 1), 0.0)
        pc = np.where(fb, sc * r, pc); pm = np.where(fb, sm * r, pm); pl = np.where(fb, sl * r, pl)
    have = ok | fb
    n = np.where(have, np.floor(pl + 0.5), 0.0)
    a = np.maximum(1.0 / (n + 1), alpha); am = np.maximum(1.0 / (n + 1), alpha_m)
    mom = np.stack([lum, lum * lum])
    c = np.where(have, pc + (illum - pc) * a, illum)
    m = np.where(have, pm + (mom - pm) * am, mom)
    return np.concatenate([c, m]), n + 1, fb


def ref_variance(acc, n, gd, *, sigma_z, sigma_n, sigma_l, fwidth, falcor):
    """(5, H, W) a-trous input: R, G, B, Var, L."""
    c, m1, m2 = acc[:3], acc[3], acc[4]
    var_t = np.maximum(m2 - m1 * m1, 0.0)
    step = 3 if falcor else 1
    lp = (c * LUMA[:, None, None]).sum(0)
    sw = np.ones_like(m1); s1 = m1.copy(); s2 = m2.copy(); sc = c.copy()
    for j in range(-3, 4):
        for i in range(-3, 4):
            if i == 0 and j == 0:
                continue
            nq = shift(gd[1:4], i, j)
            e = depth_exponent(gd, i, j, 1, sigma_z, False) if not fwidth else \
                np.abs(gd[0] - shift(gd[0], i, j)) / (np.maximum(gd[4], 1e-8) * step * np.hypot(i, j))
            cq = shift(c, i, j)
            if falcor:
                e = e + np.abs(lp - (cq * LUMA[:, None, None]).sum(0)) / sigma_l
            w = npow((gd[1:4] * nq).sum(0), sigma_n) * np.exp(-e)
            sw += w; s1 += w * shift(m1, i, j); s2 += w * shift(m2, i, j); sc += w * cq
    var_s = np.maximum(s2 / sw - (s1 / sw) ** 2, 0.0)
    short = (n < 4) & (gd[0] > 0)
    if falcor:
        var_s = var_s * 4.0 / np.maximum(n, 1)
        c = np.where(short, sc / sw, c)
    var = np.where(short, var_s, var_t)
    return np.concatenate([c, var[None], (c * LUMA[:, None, None]).sum(0)[None]])


def ref_atrous(src, gd, step, *, sigma_z, sigma_n, sigma_l, fwidth):
    """One a-trous iteration on (5, H, W) R, G, B, Var, L."""
    v = src[3]
    g3 = sum(wt * shift(v, dx, dy) for dx, dy, wt in
             [(dx, dy, (0.5 if dx == 0 else 0.25) * (0.5 if dy == 0 else 0.25))
              for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
    invl = 1.0 / (sigma_l * np.sqrt(np.maximum(g3, 0) + EPS_VAR))
    lp = src[4]
    sw = np.ones_like(v); s = src[:3].copy(); sv = v.copy()
    for j in range(-2, 3):
        for i in range(-2, 3):
            if i == 0 and j == 0:
                continue
            q = shift(src, i * step, j * step)
            nq = shift(gd[1:4], i * step, j * step)
            e = depth_exponent(gd, i, j, step, sigma_z, fwidth) + np.abs(lp - q[4]) * invl
            w = H_LOG[abs(i)] * H_LOG[abs(j)] * npow((gd[1:4] * nq).sum(0), sigma_n) * np.exp(-e)
            sw += w; s += w * q[:3]; sv += w * w * q[3]
    out = s / sw
    return np.concatenate([out, (sv / sw ** 2)[None], (out * LUMA[:, None, None]).sum(0)[None]])


# ---- driving the device stage by stage -------------------------------------------
def params_of(d):
    p = d.p
    return dict(sigma_z=p.sigma_z, sigma_n=p.sigma_n, sigma_l=p.sigma_l, fwidth=p.depth_metric == "fwidth")


def albedo_term(albedo):
    return np.where((albedo == 0).all(-1, keepdims=True), 1.0, np.maximum(albedo, 1e-3))


def ref_light_inputs(d, frame, albedo):
    """Each chain's demodulated input (3, H, W): denoisers/light.py's three modes."""
    term = albedo_term(albedo)
    sane = lambda a: np.clip(np.nan_to_num(np.asarray(a, np.float64), nan=0, posinf=0, neginf=0), 0, 1e12)  # noqa: E731
    if d.p.split:
        parts = [sane(frame.direct), sane(frame.indirect)]
    elif d.p.emission:
        parts = [np.maximum(sane(frame.color) - sane(frame.emission), 0)]
    else:
        parts = [sane(frame.color)]
    return [np.moveaxis(x / term, -1, 0) for x in parts]


def run_frame_staged(d, frame, ref_state, check, rtol=2e-4):
    """One frame through the device stages with the reference alongside; returns the device output."""
    t, k, p = d.temporal, d.k, d.p
    pr = params_of(d)
    d.light.load(frame)  # the shared ingest, as process() runs it
    k.guides(t.depth, t.normal)
    H, W = d.height, d.width
    dl = lambda b, c=1, dt=np.float32: t.download_planes(b, c, dt).astype(np.float64)  # noqa: E731
    depth, normal = dl(t.depth)[0], np.moveaxis(dl(t.normal, 3), 0, -1)
    gd = ref_guides(depth, normal, pr["fwidth"])
    check("guides", k.unpad(k.guide, 6), gd, rtol)
    albedo = np.moveaxis(dl(t.albedo, 3), 0, -1)
    ref_in = ref_light_inputs(d, frame, albedo)
    assert len(ref_in) == len(d.chains) == (2 if p.split else 1)

    taps = (dl(t.tap_x0, 1, np.int32)[0].astype(int), dl(t.tap_y0, 1, np.int32)[0].astype(int), dl(t.tap_w, 4),
            dl(t.accepted)[0], dl(t.prev_x)[0], dl(t.prev_y)[0])
    cur = (dl(t.position, 3), dl(t.normal, 3), dl(t.depth)[0])
    prev = (dl(t.prev_position, 3), dl(t.prev_normal, 3), dl(t.prev_depth)[0])
    fb_it = min(p.feedback, p.iterations - 1)
    while len(ref_state) < len(d.chains):
        ref_state.append({})
    results = []
    for ci, (c, src_buf, st) in enumerate(zip(d.chains, d.light.chains, ref_state)):
        k = c.k
        illum = dl(src_buf, 3)
        check(f"light input {ci}", illum, ref_in[ci], rtol)
        k.accumulate(t, c.hist_c[0], c.acc[0], c.acc_n[0], c.acc[1], c.acc_n[1],
                     alpha=p.alpha, alpha_m=p.alpha_moments, fallback=p.fallback, src=src_buf)
        if st.get("hist_c") is None:
            st.update(hist_c=np.zeros((3, H, W)), hist_acc=np.zeros((5, H, W)), hist_n=np.zeros((H, W)))
        acc, n, fb = ref_accumulate(illum, taps, st["hist_c"], st["hist_acc"], st["hist_n"], cur, prev,
                                    alpha=p.alpha, alpha_m=p.alpha_moments,
                                    fallback=p.fallback and t.has_previous,
                                    limits=(t.pos_limit or 0.0, t.normal_limit, t.depth_limit, t.depth_eps))
        st.setdefault("fallback_pixels", 0)
        st["fallback_pixels"] += int(fb.sum())
        check("accumulate length", k.unpad(c.acc_n[1], 1)[0], n, 0)
        check("accumulate", k.unpad(c.acc[1], 5), acc, rtol)

        k.variance(c.acc[1], c.acc_n[1])
        # Continue the reference from the device's own inputs so that errors do not compound.
        acc_dev, n_dev = k.unpad(c.acc[1], 5).astype(np.float64), k.unpad(c.acc_n[1], 1)[0].astype(np.float64)
        vin = ref_variance(acc_dev, n_dev, gd, falcor=p.spatial_variance == "falcor",
                           **{a: pr[a] for a in ("sigma_z", "sigma_n", "sigma_l", "fwidth")})
        st.setdefault("short_pixels", 0)
        st["short_pixels"] += int((n_dev < 4).sum())
        check("variance", k.unpad(k.ping[0], 5), vin, rtol)

        src = k.unpad(k.ping[0], 5).astype(np.float64)
        for i in range(p.iterations):
            last = i == p.iterations - 1
            dst = k.atrous(i, hist=c.hist_c[1] if i == fb_it else None, out=k.result if last else None)
            ref = ref_atrous(src, gd, 1 << i, **pr)
            if last:
                dev = dl(k.result, 3)
                check(f"atrous{i}", dev, ref[:3], rtol)
            else:
                dev = k.unpad(dst, 5).astype(np.float64)
                check(f"atrous{i}", dev, ref, rtol)
                src = dev
            if i == fb_it:
                check("feedback", k.unpad(c.hist_c[1], 3), ref[:3], rtol)
        if fb_it < 0:
            d.rt.copy(c.hist_c[1], c.acc[1], 4 * 3 * k.plane, "accumulate")
        results.append(np.moveaxis(dl(k.result, 3), 0, -1))
        # the reference keeps the device's histories (stage checks above cover them)
        st.update(hist_c=k.unpad(c.hist_c[1], 3).astype(np.float64) if fb_it >= 0 else acc_dev[:3],
                  hist_acc=acc_dev, hist_n=n_dev)
    img = d.light.resolve([c.k.result for c in d.chains], taa=p.taa)
    if not p.taa:
        term = albedo_term(albedo)
        want = sum(r * term for r in results)
        if p.split or p.emission:
            want = want + np.clip(np.nan_to_num(frame.emission.astype(np.float64)), 0, 1e12)
        check("output", np.moveaxis(img, -1, 0), np.moveaxis(want, -1, 0), rtol)
    d.end_frame()
    return img


def make_check(failures):
    def check(name, dev, ref, rtol):
        dev = np.asarray(dev, np.float64)
        ref = np.asarray(ref, np.float64)
        assert dev.shape == ref.shape, (name, dev.shape, ref.shape)
        scale = max(float(np.abs(ref).max()), 1e-6)
        err = np.abs(dev - ref)
        bad = err > rtol * (np.abs(ref) + 0.01 * scale)
        if bad.any():
            failures.append(f"{name}: {int(bad.sum())} of {bad.size} off, max err {err.max():.3g} (scale {scale:.3g})")
    return check


# ---- tests ---------------------------------------------------------------------------
@pytest.mark.parametrize("cls,size,extra", [
    (SVGF, (97, 61), {}),
    (SVGF, (97, 61), {"split": False, "emission": False}),
    (SVGFFalcor, (97, 61), {}),
    # alpha_moments above 1/(n+1) from the second frame: the moments' own weight is exercised.
    (SVGF, (40, 23), {"vector_width": 16, "iterations": 3, "feedback": -1, "sigma_n": 10.5, "split": False,
                      "alpha_moments": 0.6}),
])
def test_every_stage_matches_numpy(runtime, cls, size, extra):
    W, H = size
    seq = SyntheticSequence(width=W, height=H, frames=5, orbit_deg_per_frame=3.0)
    d = cls(runtime, W, H, taa=False, **extra)
    failures: list[str] = []
    state: list = []
    check = make_check(failures)
    for f in seq:
        run_frame_staged(d, f, state, check)
    assert not failures, "\n".join(failures[:12])
    # The data exercised both the 3x3 fallback and the spatial variance estimate.
    for st in state:
        assert st["fallback_pixels"] > 0
        assert st["short_pixels"] > 0


@pytest.mark.parametrize("cls", [SVGF, SVGFFalcor])
def test_every_stage_matches_numpy_vector_width_4(runtime, cls):
    """4-pixel vectors (their own lane fold in the miss skip) against the same reference."""
    test_every_stage_matches_numpy(runtime, cls, (45, 37), {"vector_width": 4})


def test_process_equals_staged_run(runtime):
    """Denoiser.process runs exactly the stages checked above (with TAA on)."""
    W, H = 97, 61
    seq = SyntheticSequence(width=W, height=H, frames=3)
    a, b = SVGF(runtime, W, H), SVGF(runtime, W, H)
    failures: list[str] = []
    state: list = []
    for f in seq:
        out_a = a.process(f)
        out_b = run_frame_staged(b, f, state, make_check(failures))
        np.testing.assert_array_equal(out_a, out_b)
    assert set(a.last_timing.stages) == {"ingest", "guides", "accumulate", "variance", "atrous0", "atrous1",
                                         "atrous2", "atrous3", "atrous4", "resolve", "taa", "output"}
    assert a.temporal.min_tap_weight == 0.01  # Falcor's fallback threshold
    # The staged run also checked every stage (TAA included) against the NumPy reference.
    assert not failures, "\n".join(failures[:12])


def test_stage_names_follow_the_iterations(runtime):
    """The timing stages are the launches that ran: as many a-trous stages as iterations."""
    seq = SyntheticSequence(width=40, height=24, frames=1)
    d = SVGF(runtime, 40, 24, iterations=3)
    d.process(seq[0])
    atrous = sorted(s for s in d.last_timing.stages if s.startswith("atrous"))
    assert atrous == ["atrous0", "atrous1", "atrous2"]
    assert "stages" not in SVGF.describe()  # nothing declared that could drift


@pytest.mark.parametrize("extra", [{}, {"sigma_n": 0.5, "depth_metric": "fwidth"}])
def test_flat_noise_free_input_unchanged(runtime, extra):
    # Also guards the image border: taps outside it must weigh 0 for any sigma_n.
    W, H = 97, 61
    seq = SyntheticSequence(width=W, height=H, frames=3, static=True, noise=False)
    d = SVGF(runtime, W, H, split=False, emission=False, **extra)
    for f in seq:
        f.color = np.full_like(f.color, 0.6)
        f.albedo = np.full_like(f.albedo, 0.5)
        out = d.process(f)
        np.testing.assert_allclose(out, 0.6, rtol=1e-5)


def _edge_frame(W, H, kind, rng):
    """A fronto-parallel wall whose right half differs in normal or depth, with noisy colour."""
    from denoisebench.core.sequence import Frame
    z = np.full((H, W), 4.0, np.float32)
    n = np.zeros((H, W, 3), np.float32)
    n[..., 2] = 1
    right = np.zeros((H, W), bool)
    right[:, W // 2:] = True
    if kind == "normal":
        n[right] = (1, 0, 0)
    else:
        z[right] = 8.0
    color = np.where(right[..., None], 0.05, 1.0).astype(np.float32)
    color = np.repeat(color * rng.gamma(4.0, 0.25, size=(H, W, 1)), 3, axis=-1).astype(np.float32)
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    pos = np.stack([xs * 0.01, ys * 0.01, -z], -1).astype(np.float32)
    return Frame(index=0, color=color, albedo=np.ones((H, W, 3), np.float32), normal=n, position=pos, depth=z,
                 world_to_clip=np.eye(4), camera_position=np.zeros(3), jitter=np.zeros(2))


@pytest.mark.parametrize("kind", ["normal", "depth"])
def test_edge_not_blurred_across(runtime, kind):
    W, H = 97, 61
    rng = np.random.default_rng(2)
    f = _edge_frame(W, H, kind, rng)
    d = SVGF(runtime, W, H, taa=False, split=False, emission=False)
    out = d.process(f)[..., 1]
    left, right = out[:, : W // 2], out[:, W // 2:]
    # Without the guide edge the luminance term alone would blend the halves at these
    # noise levels; with it the dark half keeps its level right up to the edge.
    assert right.max() < 0.2, right.max()
    assert left.min() > 0.5, left.min()
    # and the filter did smooth within each half
    assert left.std() < f.color[:, : W // 2, 1].std()


def test_guides_do_stop_the_filter(runtime):
    """Control for the edge test: without the edge in the guide, the halves mix."""
    W, H = 97, 61
    f = _edge_frame(W, H, "normal", np.random.default_rng(2))
    f.normal[:] = (0, 0, 1)
    d = SVGF(runtime, W, H, taa=False, split=False, emission=False)
    out = d.process(f)[..., 1]
    assert out[:, W // 2: W // 2 + 3].max() > 0.2


def test_non_finite_input_gives_finite_output(runtime):
    W, H = 97, 61
    seq = SyntheticSequence(width=W, height=H, frames=4, nan_fraction=0.05)
    for cls in (SVGF, SVGFFalcor):
        d = cls(runtime, W, H)
        for f in seq:
            out = d.process(f)
            assert np.isfinite(out).all()


def test_reset_forgets_history(runtime):
    W, H = 97, 61
    seq = SyntheticSequence(width=W, height=H, frames=3)
    d = SVGF(runtime, W, H)
    first = d.process(seq[0])
    d.process(seq[1])
    d.reset()
    np.testing.assert_array_equal(d.process(seq[0]), first)


def test_presets_and_sources():
    paper = {p.name: p for p in SVGF.params}
    falcor = {p.name: p for p in SVGFFalcor.params}
    assert (paper["split"].default, paper["emission"].default) == (True, True)
    assert (falcor["split"].default, falcor["emission"].default) == (False, True)
    assert "mMomentsAlpha" in paper["alpha_moments"].source and not any(p.tuned_on for p in SVGF.params)
    assert SVGF.needs(SVGF.resolve({})) == ("emission", "direct", "indirect")
    assert SVGFFalcor.needs(SVGFFalcor.resolve({})) == ("emission",)
    assert SVGF.needs(SVGF.resolve({"split": False, "emission": False})) == ()
    assert (paper["iterations"].default, paper["sigma_z"].default, paper["sigma_n"].default,
            paper["sigma_l"].default, paper["alpha"].default, paper["alpha_moments"].default,
            paper["feedback"].default) == (5, 1.0, 128.0, 4.0, 0.2, 0.2, 0)
    assert (falcor["iterations"].default, falcor["sigma_l"].default, falcor["alpha"].default,
            falcor["alpha_moments"].default, falcor["feedback"].default) == (4, 10.0, 0.05, 0.2, 1)
    assert all(p.source for p in SVGF.params) and all(p.source for p in SVGFFalcor.params)
    assert "Falcor" in falcor["alpha"].source and "Schied" in paper["alpha"].source


def test_svgf_beats_noisy_and_accumulate(runtime):
    """Mean PSNR of frames 5-9 of the synthetic orbit: SVGF beats the noisy input and accumulation.

    Measured at 97x61: noisy 7.9 dB, accumulate 17.0 dB, svgf 21.5 dB (docs/SVGF.md).
    """
    from denoisebench.denoisers.stages import History, Temporal

    W, H = 97, 61
    seq = SyntheticSequence(width=W, height=H, frames=10)
    d = SVGF(runtime, W, H)
    t = Temporal(runtime, W, H)
    hist = History(runtime, W, H)

    def psnr(img, ref):
        mse = np.mean((np.clip(img, 0, 1) - np.clip(ref, 0, 1)) ** 2)
        return 10 * np.log10(1.0 / mse)

    res = {"noisy": [], "accumulate": [], "svgf": []}
    for i, f in enumerate(seq):
        out = d.process(f)
        runtime.begin_frame()
        t.load(f, color=True)
        acc = t.resolve(t.color, hist, 0.2, modulate=False); hist.swap(); t.end_frame()
        runtime.end_frame()
        if i >= 5:
            res["noisy"].append(psnr(np.nan_to_num(f.color), f.reference))
            res["accumulate"].append(psnr(acc, f.reference))
            res["svgf"].append(psnr(out, f.reference))
    m = {k: float(np.mean(v)) for k, v in res.items()}
    assert m["svgf"] > m["noisy"] + 6.0, m
    assert m["svgf"] > m["accumulate"] + 1.0, m
