"""Metrics: definitions, temporal behaviour, statistics, bad input, file round-trip."""
import json
import math
import os
import warnings

import numpy as np
import pytest

from denoisebench.metrics import image as im
from denoisebench.metrics.display import DisplayTransform
from denoisebench.core.errors import InputError
from denoisebench.metrics.io import CSV_HEADER, read_metrics, read_metrics_csv, write_metrics
from denoisebench.metrics.sequence import SequenceMetrics
from denoisebench.metrics.stats import bootstrap_ci
from denoisebench.metrics.timing import summarize_timings

H, W = 61, 97  # not a multiple of any window or block size


def _colour():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    return colour


def srgb_decode(enc):
    return np.asarray(_colour().cctf_decoding(enc, function="sRGB"), dtype=np.float32)


@pytest.fixture
def ref():
    rng = np.random.default_rng(7)
    # Smooth-ish HDR content with highlights above 1.
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    base = 0.3 + 0.25 * np.sin(x[..., None] / 9.0 + np.array([0, 1, 2], np.float32)) * np.cos(y[..., None] / 7.0)
    img = base + 0.05 * rng.random((H, W, 3), dtype=np.float32)
    img[20:25, 30:40] = 6.0
    return img.astype(np.float32)


# ---------------------------------------------------------------- display
def test_display_transform_curves():
    lin = np.array([[[0.0, 0.0031308, 0.5], [1.0, 4.0, -1.0]]], np.float32)
    enc = DisplayTransform().encode(lin)
    assert enc.dtype == np.float32 and enc.shape == lin.shape
    # IEC 61966-2-1: 12.92 x below 0.0031308, 1.055 x^(1/2.4) - 0.055 above.
    assert enc[0, 0, 1] == pytest.approx(0.0031308 * 12.92, abs=1e-6)
    assert enc[0, 0, 2] == pytest.approx(1.055 * 0.5 ** (1 / 2.4) - 0.055, abs=1e-6)
    assert enc[0, 1, 0] == pytest.approx(1.0) and enc[0, 1, 1] == pytest.approx(1.0) and enc[0, 1, 2] == 0.0
    # +1 EV doubles linear radiance before the tonemap.
    assert DisplayTransform(exposure=1.0).encode(lin)[0, 0, 2] == pytest.approx(1.0)
    r = DisplayTransform(tonemap="reinhard").tonemapped(np.full((1, 1, 3), 3.0, np.float32))
    assert r[0, 0, 0] == pytest.approx(0.75)
    a = DisplayTransform(tonemap="aces").tonemapped(np.full((1, 1, 3), 1.0, np.float32))
    x = 0.6
    assert a[0, 0, 0] == pytest.approx(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), rel=1e-6)
    d = DisplayTransform(exposure=-1, tonemap="aces").describe()
    assert d["tonemap"] == "aces" and d["exposure_ev"] == -1.0 and "sRGB" in d["text"]
    with pytest.raises(InputError, match="tonemap"):
        DisplayTransform(tonemap="filmic")
    with pytest.raises(InputError, match="exposure"):
        DisplayTransform(exposure=float("nan"))


# ---------------------------------------------------------------- per-frame metrics
def test_identical_images_are_perfect(ref):
    sm = SequenceMetrics(DisplayTransform(), warmup=0, ciede2000=True)
    rec = sm.add(0, ref.copy(), ref)
    v = rec.values
    assert v["psnr"] == im.PSNR_CAP_DB
    assert v["ssim"] == pytest.approx(1.0, abs=1e-9)
    assert v["ssim_luma"] == pytest.approx(1.0, abs=1e-9)
    assert v["flip_ldr"] == 0.0 and v["flip_hdr"] == 0.0
    assert v["relmse"] == 0.0 and v["smape"] == 0.0 and v["deltae2000"] == pytest.approx(0.0, abs=1e-9)
    for m in (rec.flip_map, rec.flip_hdr_map, rec.relmse_map):
        assert m.shape == (H, W) and m.dtype == np.float32 and not m.any()


def test_constant_offset_gives_exact_psnr(ref):
    enc_ref = np.clip(DisplayTransform().encode(ref), 0.2, 0.8)
    for off, want in ((0.1, 20.0), (0.01, 40.0), (0.05, 10 * math.log10(1 / 0.0025))):
        assert im.psnr(enc_ref + np.float32(off), enc_ref) == pytest.approx(want, abs=1e-4)
    # Through the display transform: linear images whose encodings differ by exactly 0.1.
    sm = SequenceMetrics(DisplayTransform(), warmup=0)
    v = sm.add(0, srgb_decode(enc_ref + np.float32(0.1)), srgb_decode(enc_ref)).values
    assert v["psnr"] == pytest.approx(20.0, abs=1e-3)
    assert 0.0 < v["ssim"] < 1.0 and 0.0 < v["flip_ldr"] < 1.0


def test_known_noise_level_gives_expected_relmse():
    y = np.full((H, W, 3), 2.0, np.float32)
    sigma = 0.1
    signs = np.where((np.indices((H, W, 3)).sum(axis=0) % 2) == 0, 1.0, -1.0).astype(np.float32)
    want = sigma**2 / (2.0**2 + im.RELMSE_EPS)
    rmap = im.relmse_map(y + sigma * signs, y)
    assert rmap.shape == (H, W) and float(rmap.mean()) == pytest.approx(want, rel=1e-5)
    # Gaussian noise of the same level: within 5 standard errors of the estimate.
    rng = np.random.default_rng(3)
    noisy = y + rng.normal(0, sigma, y.shape).astype(np.float32)
    se = want * math.sqrt(2.0 / y.size)
    assert float(im.relmse_map(noisy, y).mean()) == pytest.approx(want, abs=5 * se)
    # SMAPE: |x - y| / (|x| + |y| + eps).
    assert im.smape(y * 2, y) == pytest.approx(2.0 / (6.0 + im.SMAPE_EPS), rel=1e-6)


def test_ssim_follows_wang_2004_settings(ref):
    from skimage.metrics import structural_similarity

    t = DisplayTransform()
    a, b = t.encode(ref), t.encode(ref * 1.3)
    want = np.mean([structural_similarity(a[..., c], b[..., c], data_range=1.0, gaussian_weights=True, sigma=1.5,
                                          use_sample_covariance=False) for c in range(3)])
    assert im.ssim(a, b) == pytest.approx(want, rel=1e-6)
    ya = 0.2126 * a[..., 0] + 0.7152 * a[..., 1] + 0.0722 * a[..., 2]
    yb = 0.2126 * b[..., 0] + 0.7152 * b[..., 1] + 0.0722 * b[..., 2]
    want_l = structural_similarity(ya, yb, data_range=1.0, gaussian_weights=True, sigma=1.5, use_sample_covariance=False)
    assert im.ssim_luma(a, b) == pytest.approx(want_l, rel=1e-5)


def test_flip_grows_with_error_and_survives_black_reference(ref):
    t = DisplayTransform()
    small = im.flip_ldr(t.encode(ref * 1.05), t.encode(ref))[0]
    large = im.flip_ldr(t.encode(ref * 1.5), t.encode(ref))[0]
    assert 0.0 < small < large < 1.0
    assert 0.0 < im.flip_hdr(ref * 1.05, ref)[0] < im.flip_hdr(ref * 1.5, ref)[0] < 1.0
    # An all-black reference has no automatic HDR exposure range; the tool would exit.
    black = np.zeros_like(ref)
    m, emap = im.flip_hdr(ref, black)
    assert math.isfinite(m) and m > 0.0 and emap.shape == (H, W)
    # More than half black: the median luminance is 0 and the tool widens its exposure range.
    half = ref.copy()
    half[: H * 2 // 3] = 0.0
    assert 0.0 < im.flip_hdr(half * 1.2, half)[0] < 1.0
    # Negative linear values (some regressions undershoot) are clamped for HDR-FLIP only.
    assert math.isfinite(im.flip_hdr(ref - 0.5, ref)[0])


# ---------------------------------------------------------------- temporal metrics
def _run(seq_out, seq_ref, **kw):
    sm = SequenceMetrics(DisplayTransform(), warmup=0, flip=False, **kw)
    for i, (o, r) in enumerate(zip(seq_out, seq_ref)):
        sm.add(i, o, r)
    return sm.result()


def test_temporal_metrics_perfect_for_reference_and_worse_for_flicker_than_bias(ref):
    n = 9
    refs = [ref * np.float32(1 + 0.03 * t) for t in range(n)]
    perfect = _run([r.copy() for r in refs], refs)
    f = perfect["frames"]
    assert f["tpsnr"][0] is None and f["tmae"][0] is None and f["trmae"][0] is None
    assert all(x == im.PSNR_CAP_DB for x in f["tpsnr"][1:])
    assert all(x == 0.0 for x in f["tmae"][1:]) and all(x == 0.0 for x in f["trmae"][1:])
    # Without G-buffers nothing can be warped: the warped metrics are undefined, with the reason.
    assert all(x is None for k in ("flicker", "flicker_ref", "tpsnr_warped") for x in f[k])
    assert "no G-buffer" in perfect["undefined"]["flicker"]

    bias = _run([r + np.float32(0.05) for r in refs], refs)
    flick = _run([r * np.float32(1 + 0.05 * (-1) ** t) for t, r in enumerate(refs)], refs)
    sb, sf = bias["summary"], flick["summary"]
    assert sf["tmae"]["mean"] > 5 * sb["tmae"]["mean"]
    assert sf["trmae"]["mean"] > 5 * sb["trmae"]["mean"]
    assert sf["tpsnr"]["mean"] < sb["tpsnr"]["mean"] - 10
    # A bias lowers PSNR without any flicker.
    assert sb["psnr"]["mean"] < perfect["summary"]["psnr"]["mean"]


def test_unwarped_temporal_errors_of_alternating_output():
    ref = np.full((H, W, 3), 0.25, np.float32)
    delta = 0.1
    enc = DisplayTransform().encode(ref)
    # Output alternates +-delta around the reference in display space.
    outs = [srgb_decode(enc + np.float32(delta * (-1) ** t)) for t in range(8)]
    r = _run(outs, [ref] * 8)
    # Δout − Δref = ±2δ everywhere: tPSNR (peak 1) = −10 log10(4δ²), tMAE = 2δ, and with Δref = 0
    # noisebase's tRMAE = mean(2δ / 0.01) / 3.
    assert r["frames"]["tpsnr"][1:] == pytest.approx([-10 * math.log10(4 * delta**2)] * 7, abs=1e-3)
    assert r["frames"]["tmae"][1:] == pytest.approx([2 * delta] * 7, abs=1e-5)
    assert r["frames"]["trmae"][1:] == pytest.approx([2 * delta / 0.01 / 3] * 7, rel=1e-4)


def test_gap_in_frames_resets_temporal_state(ref):
    sm = SequenceMetrics(DisplayTransform(), warmup=0, flip=False)
    sm.add(0, ref, ref)
    assert sm.add(1, ref, ref).values["tmae"] == 0.0
    assert sm.add(3, ref, ref).values["tmae"] is None
    with pytest.raises(InputError, match="increasing"):
        sm.add(3, ref, ref)


# ---------------------------------------------------------------- summaries and statistics
def test_bootstrap_ci_contains_true_mean():
    rng = np.random.default_rng(11)
    x = rng.normal(3.0, 1.0, 200)
    m, lo, hi = bootstrap_ci(x)
    assert lo < 3.0 < hi and lo <= m <= hi and m == pytest.approx(float(np.mean(x)))
    assert (hi - lo) == pytest.approx(2 * 1.96 / math.sqrt(200), rel=0.25)
    # Coverage over many synthetic sequences is near 95 %.
    covered = 0
    for s in range(40):
        v = np.random.default_rng(100 + s).exponential(2.0, 50)
        _, lo, hi = bootstrap_ci(v, n_resamples=2000, seed=s)
        covered += lo <= 2.0 <= hi
    assert covered >= 33
    assert bootstrap_ci([4.0, 4.0, 4.0]) == (4.0, 4.0, 4.0)
    assert bootstrap_ci([5.0]) == (5.0, 5.0, 5.0)
    with pytest.raises(InputError):
        bootstrap_ci([])


def test_warmup_excluded_from_summary_and_kept_in_series(ref):
    rng = np.random.default_rng(5)
    sm = SequenceMetrics(DisplayTransform(), warmup=3, flip=False, reference_noise_psnr=41.5)
    for i in range(8):
        noise = (0.5 if i < 3 else 0.02) * rng.standard_normal(ref.shape).astype(np.float32)
        sm.add(i, ref + noise, ref)
    r = sm.result()
    assert r["index"] == list(range(8)) and len(r["frames"]["psnr"]) == 8
    assert r["summary"]["psnr"]["n"] == 5 and r["summary"]["tpsnr"]["n"] == 5
    assert r["summary"]["psnr"]["mean"] == pytest.approx(np.mean(r["frames"]["psnr"][3:]))
    assert r["summary"]["psnr"]["ci_low"] <= r["summary"]["psnr"]["mean"] <= r["summary"]["psnr"]["ci_high"]
    assert r["reference_noise_psnr"] == 41.5 and r["warmup"] == 3
    assert r["display"]["tonemap"] == "clamp"


def test_timing_summary():
    ts = [{"stages": {"solve": 100.0, "filter": 50.0}, "device_ms": 150.0, "upload_ms": 9, "download_ms": 8, "host_ms": 300}]
    for i in range(1, 21):
        ts.append({"stages": {"solve": float(i), "filter": 2.0}, "device_ms": i + 2.0, "upload_ms": 1.0,
                   "download_ms": 0.5, "host_ms": 4.0})
    s = summarize_timings(ts)
    assert s["first_frame"]["device_ms"] == 150.0
    assert s["stages"]["solve"]["median"] == 10.5 and s["stages"]["solve"]["max"] == 20.0
    assert s["stages"]["solve"]["p95"] == pytest.approx(float(np.percentile(np.arange(1, 21), 95)))
    assert s["total"]["median"] == 12.5 and s["upload"]["max"] == 1.0 and s["frames"] == 21
    with pytest.raises(InputError):
        summarize_timings([{"stages": {"solve": float("nan")}}])


# ---------------------------------------------------------------- bad input
def test_bad_input_is_a_clear_error(ref):
    sm = SequenceMetrics(DisplayTransform(), warmup=0)
    with pytest.raises(InputError, match="shape"):
        sm.add(0, ref[:-1], ref)
    bad = ref.copy()
    bad[3, 4, 1] = np.nan
    bad[5, 6, :] = np.inf
    with pytest.raises(InputError, match="reference"):
        sm.add(0, ref, bad)
    # A method's non-finite output is counted as outliers and scored as 0, not an error of the run.
    rec = SequenceMetrics(DisplayTransform(), warmup=0).add(0, bad, ref)
    assert rec.values["outliers_nonfinite"] == rec.values["outliers"] == 2 and rec.values["psnr"] > 20
    with pytest.raises(InputError, match=r"\(H, W, 3\)"):
        sm.add(0, ref[..., 0], ref[..., 0])
    # Too small for SSIM's window: no error, SSIM is undefined with the reason, the rest is computed.
    small = SequenceMetrics(DisplayTransform(), warmup=0)
    rec = small.add(0, ref[:8, :8], ref[:8, :8])
    why = small.result()["undefined"]
    assert rec.values["ssim"] is None and rec.values["psnr"] is not None and "11x11" in why["ssim"]
    assert "11x11" in why["ssim_luma"]
    with pytest.raises(InputError, match="11x11"):
        im.ssim(ref[:8, :8], ref[:8, :8])
    # FLIP checks its inputs: one clear error, not a crash in compiled code.
    with pytest.raises(InputError):
        im.flip_hdr(bad, ref)
    with pytest.raises(InputError):
        im.flip_ldr(ref[:10], ref)
    with pytest.raises(InputError):
        SequenceMetrics(DisplayTransform(), warmup=-1)
    with pytest.raises(InputError):
        sm.add(0, ref, ref, timing={"stages": {"x": "slow"}})


# ---------------------------------------------------------------- files
def _results(ref):
    out = {}
    rng = np.random.default_rng(9)
    for method, sigma in (("noisy", 0.2), ("bmfr", 0.02)):
        sm = SequenceMetrics(DisplayTransform(), warmup=1, flip=False, reference_noise_psnr=40.0)
        for i in range(4):
            t = {"stages": {"fit": 1.0 + i, "blend": 0.25}, "device_ms": 1.25 + i, "upload_ms": 0.1,
                 "download_ms": 0.2, "host_ms": 3.0}
            sm.add(i, ref + sigma * rng.standard_normal(ref.shape).astype(np.float32), ref, timing=t)
        out[method] = sm.result()
    return {"cornell": out}


def test_metrics_files_round_trip(ref, tmp_path):
    results = _results(ref)
    meta = {"device": {"device": "cpu-haswell", "opencl_version": "OpenCL 3.0 PoCL", "platform": "Portable Computing Language"},
            "display": DisplayTransform().describe(), "warmup": 1}
    jpath, cpath = write_metrics(tmp_path, results, meta)
    assert sorted(os.listdir(tmp_path)) == ["metrics.csv", "metrics.json"]  # no temporaries left
    doc = read_metrics(tmp_path)
    assert doc["meta"]["device"]["opencl_version"] == "OpenCL 3.0 PoCL"
    got = doc["results"]["cornell"]["bmfr"]
    assert got["timing"]["device"]["device"] == "cpu-haswell"
    assert got["frames"] == results["cornell"]["bmfr"]["frames"]
    assert got["summary"] == json.loads(json.dumps(results["cornell"]["bmfr"]["summary"]))
    # The first timed frame (program build) is summarised apart, even inside the summary window.
    assert got["summary"]["time_ms"]["n"] == 3 and got["summary"]["psnr"]["n"] == 3
    sm = SequenceMetrics(DisplayTransform(), warmup=0, flip=False)
    for i, ms in enumerate((500.0, 2.0, 4.0)):
        sm.add(i, ref, ref, timing={"stages": {"fit": ms}, "device_ms": ms})
    r0 = sm.result()
    assert r0["summary"]["time_ms"]["mean"] == 3.0 and r0["summary"]["psnr"]["n"] == 3
    assert r0["timing"]["first_frame"]["device_ms"] == 500.0 and r0["timing"]["total"]["max"] == 4.0
    rows = read_metrics_csv(cpath)
    with open(cpath) as f:
        assert f.readline().strip() == ",".join(CSV_HEADER) == "scene,method,frame,metric,value"
    want = {(s, m, fr, k): v for s, ms in results.items() for m, r in ms.items()
            for pos, fr in enumerate(r["index"]) for k, ser in r["frames"].items()
            if (v := ser[pos]) is not None}
    assert {(r["scene"], r["method"], r["frame"], r["metric"]): r["value"] for r in rows} == want
    names = {r["metric"] for r in rows}
    assert {"psnr", "ssim", "ssim_luma", "relmse", "smape", "tpsnr", "tmae", "trmae", "time_ms",
            "time_ms_fit", "time_ms_blend"} <= names
    assert all(n == n.lower() for n in names)
    # Rewriting replaces both files whole.
    write_metrics(tmp_path, {"cornell": {"noisy": results["cornell"]["noisy"]}}, meta)
    assert set(read_metrics(jpath)["results"]["cornell"]) == {"noisy"}
    assert {r["method"] for r in read_metrics_csv(cpath)} == {"noisy"}


def test_metrics_files_bad_input(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_metrics(tmp_path / "none.json")
    (tmp_path / "metrics.json").write_text("{truncated")
    with pytest.raises(InputError, match="readable"):
        read_metrics(tmp_path)
    with pytest.raises(InputError):
        write_metrics(tmp_path, {"scene": {"m": {"frames": {"psnr": [1.0]}, "index": []}}}, {})


@pytest.mark.parametrize("shape", [(61, 97, 3), (11, 30, 3)])
def test_ssim_is_skimages_to_the_bit_with_a_shared_reference_side(shape):
    """metrics.image.ssim shares the reference's window means between methods; it must still be
    skimage.metrics.structural_similarity exactly (measured: equal to the last bit)."""
    from skimage.metrics import structural_similarity

    rng = np.random.default_rng(7)
    ref = rng.random(shape, dtype=np.float32)
    out = np.clip(ref + rng.normal(0, 0.1, shape).astype(np.float32), 0, 1)
    want = float(structural_similarity(out, ref, channel_axis=-1, data_range=1.0, **im.SSIM_KW))
    want_luma = float(structural_similarity(im.luma(out), im.luma(ref), data_range=1.0, **im.SSIM_KW))
    side = im.ssim_reference(ref)
    assert im.ssim(out, ref) == want and im.ssim(out, ref, side) == want
    assert im.ssim_luma(out, ref) == want_luma and im.ssim_luma(out, ref, side) == want_luma
