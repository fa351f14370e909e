"""Noise-corrected PSNR: synthetic truth, independent noisy reference halves, known answers."""
import math

import numpy as np
import pytest

from denoisebench.metrics.display import DisplayTransform
from denoisebench.core.errors import InputError
from denoisebench.metrics.image import psnr
from denoisebench.metrics.noise import corrected_mse, corrected_psnr, half_weight, reference_noise_variance

H, W = 97, 161  # not a multiple of any block size
TR = DisplayTransform()


def _scene(rng):
    truth = rng.uniform(0.15, 0.85, (H, W, 3)).astype(np.float32)
    return truth, TR.encode(truth)


def _halves(rng, truth, sigma, spp=(1, 1)):
    """Halves of n_a and n_b 'samples', each sample with noise sigma * sqrt(N): the full mean has sigma."""
    na, nb = spp
    n = na + nb
    a = truth + rng.normal(0, sigma * math.sqrt(n / na), truth.shape)
    b = truth + rng.normal(0, sigma * math.sqrt(n / nb), truth.shape)
    ref = (na * a + nb * b) / n
    return (TR.encode(x.astype(np.float32)) for x in (a, b, ref))


@pytest.mark.parametrize("out_sigma", [0.004, 0.012])
def test_corrected_psnr_matches_truth_where_valid(out_sigma):
    rng = np.random.default_rng(11)
    truth, t_enc = _scene(rng)
    # The output's own error, in the encoded domain and independent of the reference's noise.
    out = np.clip(t_enc + rng.normal(0, out_sigma, t_enc.shape), 0, 1).astype(np.float32)
    valid, limited = 0, 0
    for sigma in (0.0005, 0.001, 0.002, 0.004, 0.008, 0.016, 0.03):
        a, b, ref = _halves(rng, truth, sigma)
        got = corrected_psnr(out, ref, a, b)
        true = psnr(out, t_enc)
        if got["value"] is not None:
            valid += 1
            assert got["bound"] is None
            assert abs(got["value"] - true) <= 0.3, (sigma, got, true)
        else:
            limited += 1
            # A reference-limited frame shows a lower bound, above the raw PSNR and below the truth.
            assert psnr(out, ref) <= got["bound"] <= true + 0.3, (sigma, got, true)
    assert valid >= 2 and limited >= 2  # both sides of the rule are exercised


def test_unequal_halves_are_weighted_by_their_sample_counts():
    rng = np.random.default_rng(3)
    truth, _ = _scene(rng)
    sigma = 0.003
    a, b, ref = _halves(rng, truth, sigma, spp=(3, 1))
    t_lin = TR.encode(truth)
    true = float(np.mean((ref.astype(np.float64) - t_lin) ** 2))
    est = reference_noise_variance(a, b, spp=(3, 1))
    assert half_weight((3, 1)) == pytest.approx(3 / 16)
    assert half_weight(None) == 0.25
    assert est == pytest.approx(true, rel=0.05)
    # The equal-halves weight would be a third too large here.
    assert reference_noise_variance(a, b) == pytest.approx(true * 4 / 3, rel=0.05)


def test_noise_free_reference_needs_no_correction():
    rng = np.random.default_rng(5)
    _, t_enc = _scene(rng)
    out = np.clip(t_enc + rng.normal(0, 0.01, t_enc.shape), 0, 1).astype(np.float32)
    c = corrected_mse(out, t_enc, t_enc, t_enc)
    assert c.sigma2 == 0.0 and c.valid and c.corrected == c.mse


def test_mismatched_shapes_are_input_errors():
    a = np.zeros((4, 4, 3), np.float32)
    with pytest.raises(InputError):
        reference_noise_variance(a, a[:2])
    with pytest.raises(InputError):
        corrected_mse(a[:2], a[:2], a, a)
    with pytest.raises(InputError):
        half_weight((0, 2))


def test_sequence_metrics_series_and_summary():
    from denoisebench.metrics.sequence import SequenceMetrics

    rng = np.random.default_rng(7)
    truth, t_enc = _scene(rng)
    sm = SequenceMetrics(TR, warmup=0, flip=False)
    sm_limited = SequenceMetrics(TR, warmup=0, flip=False)
    for i in range(3):
        out = truth + rng.normal(0, 0.01, truth.shape).astype(np.float32)
        a, b = (truth + rng.normal(0, 0.001 * math.sqrt(2), truth.shape).astype(np.float32) for _ in range(2))
        sm.add(i, out, (a + b) / 2, ref_halves=(a, b))
        a, b = (truth + rng.normal(0, 0.05 * math.sqrt(2), truth.shape).astype(np.float32) for _ in range(2))
        sm_limited.add(i, out, (a + b) / 2, ref_halves=(a, b))
    r = sm.result()
    assert all(v is not None for v in r["frames"]["psnr_corrected"])
    assert r["summary"]["psnr_corrected"]["mean"] > r["summary"]["psnr"]["mean"]
    assert r["summary"]["psnr_corrected"]["n"] == 3
    rl = sm_limited.result()
    assert rl["frames"]["psnr_corrected"] == [None] * 3
    assert all(v is not None for v in rl["frames"]["psnr_corrected_bound"])
    s = rl["summary"]["psnr_corrected"]
    # A summary over reference-limited frames is a bound, never a value.
    assert s["mean"] is None and s["limited"] == 3
    assert s["bound"] == pytest.approx(np.mean(rl["frames"]["psnr_corrected_bound"]))
    assert s["bound"] >= rl["summary"]["psnr"]["mean"]
