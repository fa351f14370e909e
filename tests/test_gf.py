"""Guided filter (denoisers/gf.py, kernels/gf.cl) against OpenCV and a NumPy reference."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from denoisebench.core.errors import InputError
from denoisebench.denoisers.gf import GUIDE_NAMES, GuidedFilter, guide_channels, guided_filter
from denoisebench.harness.synthetic import SyntheticSequence

W, H = 97, 61  # not a multiple of any chunk or work-group size


# ---- NumPy reference (float64) ---------------------------------------------------------

def box_mean(x: np.ndarray, r: int, border: str) -> np.ndarray:
    """Mean over the (2r+1)^2 window of each pixel; x is (H, W, ...)."""
    h, w = x.shape[:2]
    pad = [(r, r), (r, r)] + [(0, 0)] * (x.ndim - 2)
    k = 2 * r + 1

    def window_sums(a):
        c = np.cumsum(np.cumsum(a, 0), 1)
        c = np.pad(c, [(1, 0), (1, 0)] + [(0, 0)] * (a.ndim - 2))
        return c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]

    if border == "reflect":  # OpenCV BORDER_REFLECT = NumPy "symmetric" (periodic for large r)
        return window_sums(np.pad(x.astype(np.float64), pad, mode="symmetric")) / (k * k)
    s = window_sums(np.pad(x.astype(np.float64), pad))
    n = window_sums(np.pad(np.ones((h, w)), [(r, r), (r, r)]))
    return s / n.reshape(n.shape + (1,) * (x.ndim - 2))


def gf_reference(I, p, r, eps, border):
    """He et al. 2010, Algorithm 1, with a C-channel guide and a P-channel input."""
    I = np.asarray(I, np.float64)
    p = np.asarray(p, np.float64)
    I = I[..., None] if I.ndim == 2 else I
    squeeze = p.ndim == 2
    p = p[..., None] if squeeze else p
    C = I.shape[2]
    mI, mp = box_mean(I, r, border), box_mean(p, r, border)
    cov_II = box_mean(I[..., :, None] * I[..., None, :], r, border) - mI[..., :, None] * mI[..., None, :]
    cov_Ip = box_mean(I[..., :, None] * p[..., None, :], r, border) - mI[..., :, None] * mp[..., None, :]
    a = np.linalg.solve(cov_II + eps * np.eye(C), cov_Ip)
    b = mp - np.einsum("hwcp,hwc->hwp", a, mI)
    q = np.einsum("hwcp,hwc->hwp", box_mean(a, r, border), I) + box_mean(b, r, border)
    return q[..., 0] if squeeze else q


def rand(shape, seed):
    return np.random.default_rng(seed).random(shape, dtype=np.float32)


# ---- the filter core -------------------------------------------------------------------

def _opencv():
    """cv2 with the contrib module, or None."""
    try:
        import cv2
    except ImportError:
        return None
    return cv2 if hasattr(cv2, "ximgproc") else None


@pytest.fixture
def cv2():
    """OpenCV's guided filter for the comparison tests. Missing: skipped, except under CI=true, where a
    silently skipped comparison would look like a pass."""
    mod = _opencv()
    if mod is None:
        msg = "opencv-contrib (cv2.ximgproc) is not installed: pip install opencv-contrib-python-headless"
        if os.environ.get("CI") == "true":
            pytest.fail(f"{msg} (CI=true: the OpenCV comparison must run)")
        pytest.skip(msg)
    return mod


def test_reference_matches_opencv(cv2):
    # The reference itself follows OpenCV's conventions in "reflect" mode.
    I, p = rand((H, W, 3), 1), rand((H, W, 3), 2)
    np.testing.assert_allclose(gf_reference(I, p, 4, 1e-2, "reflect"),
                               cv2.ximgproc.guidedFilter(I, p, 4, 1e-2), atol=1e-5)


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("r, eps", [(1, 1e-3), (4, 1e-2), (8, 0.1)])
def test_matches_opencv(runtime, cv2, channels, r, eps):
    I = rand((H, W) if channels == 1 else (H, W, channels), 10 + r)
    p = rand((H, W, 3), 20 + r)
    got = guided_filter(runtime, I, p, r, eps, border="reflect")
    want = cv2.ximgproc.guidedFilter(I, p, r, eps)
    assert np.abs(got - want).max() < 1e-3


def test_single_channel_input(runtime, cv2):
    I, p = rand((H, W, 3), 3), rand((H, W), 4)
    got = guided_filter(runtime, I, p, 3, 1e-2, border="reflect")
    assert got.shape == (H, W)
    assert np.abs(got - cv2.ximgproc.guidedFilter(I, p, 3, 1e-2)).max() < 1e-3


@pytest.mark.parametrize("channels", [4, 6])
@pytest.mark.parametrize("border", ["reflect", "truncate"])
def test_many_channels_match_numpy(runtime, channels, border):
    I, p = rand((H, W, channels), channels), rand((H, W, 3), 7)
    got = guided_filter(runtime, I, p, 5, 1e-2, border=border)
    assert np.abs(got - gf_reference(I, p, 5, 1e-2, border)).max() < 1e-3


def test_truncated_border_matches_numpy(runtime):
    I, p = rand((H, W, 3), 5), rand((H, W, 3), 6)
    got = guided_filter(runtime, I, p, 6, 1e-3, border="truncate")
    want = gf_reference(I, p, 6, 1e-3, "truncate")
    assert np.abs(got - want).max() < 1e-3
    # and it is not the reflect result (the border handling is really different)
    assert np.abs(got - gf_reference(I, p, 6, 1e-3, "reflect")).max() > 1e-2


@pytest.mark.parametrize("size", [(W, H), (5, 7), (1, 3)])
def test_radius_larger_than_image_matches_opencv(runtime, cv2, size):
    w, h = size
    I, p = rand((h, w, 3), 8), rand((h, w, 3), 9)
    r = 2 * max(w, h) + 3
    got = guided_filter(runtime, I, p, r, 1e-2, border="reflect")
    assert np.abs(got - cv2.ximgproc.guidedFilter(I, p, r, 1e-2)).max() < 1e-3


@pytest.mark.parametrize("size", [(W, H), (5, 7), (1, 3)])
def test_radius_larger_than_image(runtime, size):
    w, h = size
    I, p = rand((h, w, 3), 8), rand((h, w, 3), 9)
    r = 2 * max(w, h) + 3
    got = guided_filter(runtime, I, p, r, 1e-2, border="reflect")
    assert np.abs(got - gf_reference(I, p, r, 1e-2, "reflect")).max() < 1e-3
    got = guided_filter(runtime, I, p, r, 1e-2, border="truncate")
    assert np.abs(got - gf_reference(I, p, r, 1e-2, "truncate")).max() < 1e-3


def test_radius_zero(runtime):
    I, p = rand((H, W, 2), 11), rand((H, W, 3), 12)
    got = guided_filter(runtime, I, p, 0, 1e-2, border="truncate")
    assert np.abs(got - gf_reference(I, p, 0, 1e-2, "truncate")).max() < 1e-4


def test_720p_matches_opencv(runtime, cv2):
    h, w = 720, 1280
    I, p = rand((h, w, 3), 13), rand((h, w, 3), 14)
    got = guided_filter(runtime, I, p, 8, 1e-2, border="reflect")
    assert np.abs(got - cv2.ximgproc.guidedFilter(I, p, 8, 1e-2)).max() < 1e-3


def test_sliding_sums_restart(runtime):
    # A firefly enters and leaves the sliding sums; float rounding it leaves behind must stay
    # local (the sums restart every 64 pixels / 32 rows), not spread along the whole row.
    h, w = 96, 320
    I = rand((h, w, 3), 15)
    p = 0.1 * rand((h, w, 3), 16)
    p[48, 60] = 1e4
    got = guided_filter(runtime, I, p, 4, 1e-2, border="truncate")
    err = np.abs(got - gf_reference(I, p, 4, 1e-2, "truncate")).max(axis=2)
    assert err[40:57, 200:].max() < 1e-5
    assert err.max() < 1e-2 * 1e4 / 81


def test_non_finite_inputs_give_finite_output(runtime):
    I, p = rand((H, W, 4), 17), rand((H, W, 3), 18)
    rng = np.random.default_rng(19)
    for arr in (I, p):
        flat = arr.reshape(-1)
        idx = rng.choice(flat.size, flat.size // 50, replace=False)
        flat[idx] = rng.choice(np.array([np.nan, np.inf, -np.inf, 3e38], np.float32), idx.size)
    for border in ("reflect", "truncate"):
        for eps in (1e-2, 0.0):
            out = guided_filter(runtime, I, p, 3, eps, border=border)
            assert np.isfinite(out).all()


def test_constant_guide_is_box_mean(runtime):
    # With a constant guide, a = 0 and b = mean(p): the filter is a plain box mean of the box mean.
    I = np.full((H, W, 2), 0.5, np.float32)
    p = rand((H, W, 3), 20)
    got = guided_filter(runtime, I, p, 3, 0.0, border="truncate")
    want = box_mean(box_mean(p, 3, "truncate"), 3, "truncate")
    assert np.abs(got - want).max() < 1e-4


def test_bad_arguments(runtime):
    I, p = rand((H, W, 3), 21), rand((H, W, 3), 22)
    with pytest.raises(InputError):
        guided_filter(runtime, I[:10], p, 3, 1e-2)
    with pytest.raises(InputError):
        guided_filter(runtime, I, p, 3, -1.0)
    with pytest.raises(InputError):
        guided_filter(runtime, I, p, 3, 1e-2, border="wrap")
    with pytest.raises(InputError):
        guided_filter(runtime, rand((H, W, 11), 23), p, 3, 1e-2)


# ---- the denoiser ----------------------------------------------------------------------

def planes(rt, buf, c, h, w):
    out = np.empty((c, h, w), np.float32)
    rt.download(buf, out)
    return out


@pytest.mark.parametrize("groups", [("normal", "depth"), ("position", "albedo")])
def test_guide_planes(runtime, groups):
    # (two halves of the four groups: the 10-channel build alone takes ~25 s to compile)
    seq = SyntheticSequence(width=W, height=H, frames=1)
    f = seq[0]
    d = GuidedFilter(runtime, W, H, guide=groups, taa=False)
    d.process(f)
    g = planes(runtime, d.guide, guide_channels(groups), H, W)
    ext = d.temporal.extent
    hit = (f.depth > 0)[None]
    cam = np.asarray(f.camera_position, np.float32).reshape(3, 1, 1)
    parts = {
        "normal": np.moveaxis(f.normal, 2, 0),
        "depth": f.depth[None] / ext,
        "position": np.where(hit, (np.moveaxis(f.position, 2, 0) - cam) / ext, 0),
        "albedo": np.moveaxis(f.albedo, 2, 0),
    }
    want = np.concatenate([parts[name] for name in GUIDE_NAMES if name in groups])
    np.testing.assert_allclose(g, want, atol=1e-5, rtol=1e-5)


def test_guide_channel_count():
    assert [guide_channels((g,)) for g in GUIDE_NAMES] == [3, 1, 3, 3]
    assert guide_channels(GUIDE_NAMES) == 10


def test_denoiser_matches_reference_without_temporal_stages(runtime):
    # accumulate and TAA off, emission filtered, first frame: output = remodulate(GF(demodulated colour)).
    seq = SyntheticSequence(width=W, height=H, frames=1)
    f = seq[0]
    d = GuidedFilter(runtime, W, H, accumulate=False, taa=False, radius=4, eps=1e-2, emission=False)
    out = d.process(f)
    guide = planes(runtime, d.guide, d.channels, H, W).transpose(1, 2, 0)
    illum = planes(runtime, d.temporal.illum, 3, H, W).transpose(1, 2, 0)
    term = np.where(np.all(f.albedo == 0, axis=-1, keepdims=True), 1.0, np.maximum(f.albedo, 1e-3))
    want = gf_reference(guide, illum, 4, 1e-2, "truncate") * term
    np.testing.assert_allclose(out, want, atol=2e-3, rtol=1e-3)


@pytest.mark.parametrize("split,emission", [("both", True), ("indirect", True), ("none", True), ("both", False),
                                            ("indirect", False)])
def test_light_paths_match_reference_without_temporal_stages(runtime, split, emission):
    # both: emission + A·GF(direct/A) + A·GF(indirect/A); indirect: emission + direct + A·GF(indirect/A);
    # emission only: emission + A·GF((colour-emission)/A); emission=false with a split: the emission goes
    # into the direct chain, (colour - indirect)/A.
    seq = SyntheticSequence(width=W, height=H, frames=1)
    f = seq[0]
    d = GuidedFilter(runtime, W, H, accumulate=False, taa=False, radius=4, eps=1e-2, split=split, emission=emission)
    want_needs = ("emission",) if split == "none" else ("emission", "direct", "indirect") if emission else ("indirect",)
    assert d.needs(d.values) == want_needs
    out = d.process(f)
    guide = planes(runtime, d.guide, d.channels, H, W).transpose(1, 2, 0)
    term = np.where(np.all(f.albedo == 0, axis=-1, keepdims=True), 1.0, np.maximum(f.albedo, 1e-3))
    if split == "none":
        parts = [np.maximum(f.color - f.emission, 0)]
    else:
        parts = [f.direct if emission else np.maximum(f.color - f.indirect, 0), f.indirect]
    for c, part in enumerate(parts):
        np.testing.assert_allclose(planes(runtime, d.light.chains[c], 3, H, W).transpose(1, 2, 0), part / term,
                                   rtol=1e-6, atol=1e-7)
    filt = [(part if (split == "indirect" and c == 0) else gf_reference(guide, part / term, 4, 1e-2, "truncate")
             * term) for c, part in enumerate(parts)]
    want = (f.emission if emission else 0) + sum(filt)
    np.testing.assert_allclose(out, want, atol=2e-3, rtol=1e-3)
    assert set(d.last_timing.stages) == {"ingest", "guide", "box", "solve", "apply", "resolve"}


def test_needs_channels_the_frame_lacks(runtime):
    from dataclasses import replace

    f = replace(SyntheticSequence(width=W, height=H, frames=1)[0], direct=None)
    d = GuidedFilter(runtime, W, H, split="both")
    with pytest.raises(InputError, match="gf needs direct; the frame lacks it"):
        d.process(f)
    assert GuidedFilter.lacks({"split": "indirect"}, ("emission",)).startswith(
        "gf needs direct, indirect; the sequence lacks them (split=none")
    assert GuidedFilter.lacks({"split": "none", "emission": False}, ()) is None


@pytest.mark.parametrize("params", [{}, {"accumulate": False}, {"split": "both"}, {"split": "indirect"},
                                    {"split": "none", "emission": True}, {"guide": ("albedo",), "border": "reflect"},
                                    {"guide": ("position", "albedo"), "radius": 100, "taa": False}])
def test_denoiser_runs(runtime, params):
    seq = SyntheticSequence(width=W, height=H, frames=3, nan_fraction=0.02)
    d = GuidedFilter(runtime, W, H, **params)
    d.reset()
    for f in seq:
        out = d.process(f)
        assert out.shape == (H, W, 3) and out.dtype == np.float32
        assert np.isfinite(out).all()
    stages = set(d.last_timing.stages)
    assert {"ingest", "guide", "box", "solve", "apply", "resolve"} <= stages
    assert ("taa" in stages) == d.p.taa == ("output" in stages)
    assert stages <= {"ingest", "guide", "box", "solve", "apply", "resolve", "taa", "output"}


def test_denoiser_beats_its_input(runtime):
    seq = SyntheticSequence(width=W, height=H, frames=6)
    d = GuidedFilter(runtime, W, H)
    d.reset()
    err_in, err_out = [], []
    for i, f in enumerate(seq):
        out = d.process(f)
        if i >= 3:
            err_in.append(np.mean((np.nan_to_num(f.color) - f.reference) ** 2))
            err_out.append(np.mean((out - f.reference) ** 2))
    assert np.mean(err_out) < 0.5 * np.mean(err_in)


def test_denoiser_bad_params(runtime):
    with pytest.raises(InputError):
        GuidedFilter(runtime, W, H, guide=())
    with pytest.raises(InputError):
        GuidedFilter(runtime, W, H, guide=("normal", "colour"))
    with pytest.raises(InputError):
        GuidedFilter(runtime, W, H, border="wrap")
    with pytest.raises(InputError):
        GuidedFilter(runtime, W, H, eps=-1.0)


def test_tuned_defaults_name_a_tuning_set_disjoint_from_the_default_scenes():
    from denoisebench.denoisers import registry
    from denoisebench.renderer.api import default_scenes, scene_names

    tuned = {}
    for name in ("noisy", "accumulate", "bmfr", "svgf", "svgf-falcor", "gf"):
        for p in registry.get(name).params:
            if p.tuned_on:
                tuned[(name, p.name)] = p.tuned_on
    # BMFR and SVGF use published defaults only; GF's radius, eps and guide were tuned.
    assert {m for m, _ in tuned} == {"gf"}
    assert {"radius", "eps", "guide"} <= {p for _, p in tuned}
    for (m, p), scenes in tuned.items():
        assert not set(scenes) & set(default_scenes()), (m, p, scenes)
        assert all(s in scene_names() or s.endswith(".xml") for s in scenes), scenes
        assert GuidedFilter.describe()["params"][[q.name for q in GuidedFilter.params].index(p)]["tuned_on"]


_NO_CV2 = """
import sys
sys.modules["cv2"] = None  # as if opencv-contrib were not installed
import pytest
sys.exit(pytest.main(["-q", "-p", "no:cacheprovider", "tests/test_gf.py", "-k",
                      "reference_matches_opencv or guide_channel_count"]))
"""


@pytest.mark.parametrize("ci, rc", [("", 0), ("true", 1)])
def test_missing_opencv_skips_only_the_comparison_and_fails_under_ci(ci, rc):
    repo = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", _NO_CV2], cwd=repo, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "CI": ci})
    assert r.returncode == rc, r.stdout[-2000:]
    assert "1 passed" in r.stdout  # the NumPy-only test ran
    assert ("1 skipped" in r.stdout) if not ci else ("1 error" in r.stdout and "CI=true" in r.stdout)


def test_extrapolated_negatives_never_reach_the_output(runtime):
    # Low blue albedo: the demodulated blue is 500x noisier and the linear model a.I + b extrapolates
    # below -1 (the published filter's own behaviour; a float64 solve of the same windows agrees,
    # docs/GF.md). The shared resolve sanitises the radiance, so TAA's x/(1+x), which turns x < -1
    # into ~1.7e7, never sees it: no negative value and nothing far above the input.
    seq = SyntheticSequence(width=W, height=H, frames=4)
    d = GuidedFilter(runtime, W, H)
    lowest = 0.0
    for f in seq:
        f.albedo[..., 2] *= 0.002
        out = d.process(f)
        lowest = min(lowest, float(planes(runtime, d.filtered[0], 3, H, W).min()))
        assert np.isfinite(out).all() and out.min() >= 0 and out.max() <= 10 * f.color.max()
    assert lowest < -1
