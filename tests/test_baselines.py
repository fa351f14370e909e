"""The `noisy` and `accumulate` baselines through the registry."""
from __future__ import annotations

import numpy as np
import pytest

from denoisebench.denoisers import registry
from denoisebench.harness.synthetic import SyntheticSequence

W, H = 97, 61


def test_registered_via_entry_points():
    assert {"noisy", "accumulate"} <= set(registry.names())
    from denoisebench.denoisers.baselines import Accumulate, Noisy

    assert registry.get("noisy") is Noisy and registry.get("accumulate") is Accumulate


def test_noisy_is_the_sanitised_input(runtime):
    seq = SyntheticSequence(W, H, frames=2, nan_fraction=0.05)
    den = registry.get("noisy")(runtime, W, H)
    for f in seq:
        out = den.process(f)
        assert out.shape == (H, W, 3) and out.dtype == np.float32
        ref = np.where(np.isfinite(f.color), np.maximum(f.color, 0), 0)
        np.testing.assert_array_equal(out, ref)
    assert set(den.last_timing.stages) == {"ingest", "output"}


def test_accumulate_reduces_error_on_a_moving_camera(runtime):
    seq = SyntheticSequence(W, H, frames=10, orbit_deg_per_frame=0.5)
    acc = registry.get("accumulate")(runtime, W, H)
    for f in seq:
        out = acc.process(f)
    hit = f.depth > 0
    err_acc = np.abs(out - f.reference)[hit].mean()
    err_noisy = np.abs(f.color - f.reference)[hit].mean()
    assert err_acc < 0.6 * err_noisy
    assert set(acc.last_timing.stages) == {"ingest", "resolve"}
    assert "taa" not in acc.last_timing.stages


def test_accumulate_reset_and_cut(runtime):
    seq = SyntheticSequence(W, H, frames=4, cut_at=2)
    acc = registry.get("accumulate")(runtime, W, H)
    outs = [acc.process(f) for f in seq]
    # The cut rejects all history: frame 2 is its own input.
    np.testing.assert_allclose(outs[2], np.maximum(seq[2].color, 0), rtol=3e-6)
    acc.reset()
    again = acc.process(seq[3])
    np.testing.assert_allclose(again, np.maximum(seq[3].color, 0), rtol=3e-6)


def test_accumulate_alpha_min_one_is_noisy(runtime):
    seq = SyntheticSequence(W, H, frames=3)
    acc = registry.get("accumulate")(runtime, W, H, alpha_min=1.0)
    for f in seq:
        np.testing.assert_allclose(acc.process(f), np.maximum(f.color, 0), rtol=3e-6)


def test_accumulate_taa_option_and_nan(runtime):
    seq = SyntheticSequence(W, H, frames=4, nan_fraction=0.05)
    acc = registry.get("accumulate")(runtime, W, H, taa=True)
    for f in seq:
        out = acc.process(f)
        assert np.isfinite(out).all()
    assert set(acc.last_timing.stages) == {"ingest", "resolve", "taa", "output"}


def test_accumulate_pos_limit_parameter(runtime):
    seq = SyntheticSequence(W, H, frames=2, orbit_deg_per_frame=2.0)
    tight = registry.get("accumulate")(runtime, W, H, pos_limit=1e-12)
    for f in seq:
        tight.process(f)
    assert tight.temporal.pos_limit == pytest.approx(1e-12)
    acc = tight.temporal.download_planes(tight.temporal.accepted)
    assert acc.mean() < 0.05
