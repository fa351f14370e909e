"""Block-bootstrap confidence intervals (metrics/stats.py): coverage on autocorrelated series."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from denoisebench.core.errors import InputError
from denoisebench.metrics.stats import block_length, bootstrap_ci

RHO = 0.9


def ar1(n: int, rho: float, rng) -> np.ndarray:
    e = rng.normal(size=n + 200)
    return lfilter([1.0], [1.0, -rho], e)[200:]  # burn-in: stationary from the start


def coverage(n: int, trials: int, block, seed: int, resamples: int = 499) -> float:
    rng = np.random.default_rng(seed)
    hits = 0
    for k in range(trials):
        _, lo, hi = bootstrap_ci(ar1(n, RHO, rng), n_resamples=resamples, seed=k, block=block)
        hits += lo <= 0.0 <= hi
    return hits / trials


def test_block_bootstrap_covers_ar1_and_iid_does_not():
    # AR(1) with rho = 0.9 (mean 0): consecutive values as dependent as a slow camera's frames.
    # The i.i.d. interval is sqrt((1 + rho) / (1 - rho)) = 4.4 times too narrow whatever n; the
    # block bootstrap's coverage approaches 95% as the series grows (docs/METRICS.md has the table).
    # Measured here (200 series each, seeds below): block 0.910 at n = 3000, i.i.d. 0.305 at n = 1000.
    block = coverage(3000, 200, None, seed=1)
    iid = coverage(1000, 200, 1, seed=1)
    print(f"coverage of nominal 95%: block {block:.3f}, iid {iid:.3f}")
    assert 0.89 <= block <= 0.99
    assert iid <= 0.40


def test_block_length_follows_the_dependence():
    rng = np.random.default_rng(3)
    white = rng.normal(size=400)
    assert block_length(white) <= 3
    assert block_length(ar1(400, RHO, rng)) >= 10
    assert block_length(np.arange(3.0)) == 1 and block_length(np.arange(6.0)) == 2  # short: n^(1/3)


def test_bootstrap_ci_edge_cases():
    assert bootstrap_ci([2.0]) == (2.0, 2.0, 2.0)
    assert bootstrap_ci([1.5] * 7) == (1.5, 1.5, 1.5)
    m, lo, hi = bootstrap_ci([1.0, 2.0, 4.0])
    assert lo <= m <= hi and m == pytest.approx(7 / 3)
    assert bootstrap_ci([1.0, 2.0, 4.0, 3.0, 5.0]) == bootstrap_ci([1.0, 2.0, 4.0, 3.0, 5.0])  # fixed seed
    for bad in ([], [1.0, float("nan")]):
        with pytest.raises(InputError):
            bootstrap_ci(bad)
    with pytest.raises(InputError):
        bootstrap_ci([1.0, 2.0], confidence=1.5)
