"""Summary statistics over frames: means with moving-block bootstrap confidence intervals.

Consecutive frames are strongly correlated, so frames are resampled in blocks (Künsch 1989),
with the block length chosen from the series itself by arch's `optimal_block_length` (Politis
and White 2004, corrected by Patton, Politis and White 2009); the interval is the percentile
interval of the resample means. The resampling is vectorised here: arch's bootstraps loop in
Python per resample (77 µs each, 0.8 s per 9999-resample interval), and a report has hundreds
of intervals. Definitions and measured coverage: docs/METRICS.md, "Summaries and confidence
intervals".
"""
from __future__ import annotations

import math

import numpy as np

from denoisebench.core.errors import InputError

N_RESAMPLES = 9999
SEED = 0
MIN_SERIES_FOR_BLOCK_LENGTH = 11  # arch's optimal_block_length needs at least 11 values


def block_length(x: np.ndarray) -> int:
    """Moving-block length for `x`: arch's automatic (circular/moving) block length, rounded,
    in [1, n // 2]; n^(1/3) for series too short to estimate it from."""
    n = int(x.size)
    if n < 4:
        return 1
    if n < MIN_SERIES_FOR_BLOCK_LENGTH or float(np.ptp(x)) == 0.0:
        b = n ** (1.0 / 3.0)
    else:
        from arch.bootstrap import optimal_block_length

        b = float(optimal_block_length(x)["circular"].iloc[0])
        if not math.isfinite(b):
            b = n ** (1.0 / 3.0)
    return int(min(max(1, round(b)), n // 2))


def bootstrap_ci(values, confidence: float = 0.95, n_resamples: int = N_RESAMPLES, seed: int = SEED,
                 block: int | None = None):
    """(mean, lo, hi): the mean and its moving-block bootstrap (percentile) confidence interval.

    block: the block length; None chooses it from the series (`block_length`); 1 resamples
    frames independently (the i.i.d. bootstrap). A fixed seed makes reports reproducible. One
    value, or all values equal, gives lo = hi = mean.
    """
    x = np.asarray([float(v) for v in values], dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise InputError("bootstrap_ci needs at least one value")
    if not np.isfinite(x).all():
        raise InputError("bootstrap_ci: values must be finite")
    if not 0.0 < confidence < 1.0:
        raise InputError(f"bootstrap_ci: confidence must lie in (0, 1), got {confidence}")
    n = x.size
    mean = float(np.mean(x))
    if n == 1 or float(np.ptp(x)) <= 1e-12 * max(1.0, abs(mean)):
        return mean, mean, mean
    b = block_length(x) if block is None else int(min(max(1, block), n))
    k = -(-n // b)  # blocks per resample; the last one is cut to n values in all
    rng = np.random.default_rng(seed)
    # Moving-block resamples: k block starts each, uniform over the n - b + 1 blocks. Only the
    # resample means are needed: whole blocks' sums plus the cut last block's prefix sum.
    c = np.concatenate([[0.0], np.cumsum(x)])
    starts = rng.integers(0, n - b + 1, size=(int(n_resamples), k))
    last = n - (k - 1) * b
    sums = (c[starts[:, :-1] + b] - c[starts[:, :-1]]).sum(axis=1) + (c[starts[:, -1] + last] - c[starts[:, -1]])
    alpha = (1.0 - confidence) / 2.0
    lo, hi = (float(q) for q in np.quantile(sums / n, [alpha, 1.0 - alpha]))  # percentile interval
    return mean, min(lo, mean), max(hi, mean)


def summarize(values) -> dict:
    """{"mean", "ci_low", "ci_high", "n"} of the defined (non-None) values; None fields when empty."""
    xs = [float(v) for v in values if v is not None]
    if not xs:
        return {"mean": None, "ci_low": None, "ci_high": None, "n": 0}
    m, lo, hi = bootstrap_ci(xs)
    return {"mean": m, "ci_low": lo, "ci_high": hi, "n": len(xs)}
