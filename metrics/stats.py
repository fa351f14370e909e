"""Summary statistics over frames."""
from __future__ import annotations

import math
import warnings

import numpy as np

from .errors import InputError

N_RESAMPLES = 9999
SEED = 0


def bootstrap_ci(values, confidence: float = 0.95, n_resamples: int = N_RESAMPLES, seed: int = SEED):
    """(mean, lo, hi): the mean and its BCa bootstrap confidence interval (scipy.stats.bootstrap).

    Frames are resampled as independent draws. A fixed seed makes reports reproducible.
    One value, or all values equal, gives lo = hi = mean.
    """
    from scipy import stats

    x = np.asarray([float(v) for v in values], dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise InputError("bootstrap_ci needs at least one value")
    if not np.isfinite(x).all():
        raise InputError("bootstrap_ci: values must be finite")
    if not 0.0 < confidence < 1.0:
        raise InputError(f"bootstrap_ci: confidence must lie in (0, 1), got {confidence}")
    mean = float(np.mean(x))
    if x.size == 1 or float(np.ptp(x)) <= 1e-12 * max(1.0, abs(mean)):
        return mean, mean, mean
    # BCa is undefined for some near-degenerate samples: then fall back to percentiles.
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = stats.bootstrap(
                (x,), np.mean, n_resamples=int(n_resamples), confidence_level=confidence,
                method=method, vectorized=True, rng=np.random.default_rng(seed),
            )
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(lo) and math.isfinite(hi):
            break
    return mean, min(lo, mean), max(hi, mean)


def summarize(values) -> dict:
    """{"mean", "ci_low", "ci_high", "n"} of the defined (non-None) values; None fields when empty."""
    xs = [float(v) for v in values if v is not None]
    if not xs:
        return {"mean": None, "ci_low": None, "ci_high": None, "n": 0}
    m, lo, hi = bootstrap_ci(xs)
    return {"mean": m, "ci_low": lo, "ci_high": hi, "n": len(xs)}
