"""Whether a method's difference from the best one in a column is significant: a paired 95%
moving-block bootstrap CI (metrics.stats.bootstrap_ci) of the per-frame differences (of the distances
to the target, for Flicker, or to 1, for Blockiness), after warm-up; when it contains 0 the difference
is not significant. The one statistic the reports compute themselves."""
from __future__ import annotations

from denoisebench.metrics import table
from denoisebench.metrics.stats import bootstrap_ci

TARGETS = {m.key: m.target for m in table.METRICS if m.target}


def _best_index(values: list[tuple[int, float]], better: str) -> int | None:
    if not values:
        return None
    if better == "high":
        return max(values, key=lambda t: t[1])[0]
    if better == "target":  # the values are distances to the target already
        return min(values, key=lambda t: abs(t[1]))[0]
    if better == "one":
        return min(values, key=lambda t: abs(t[1] - 1.0))[0]
    return min(values, key=lambda t: t[1])[0]


def _paired(a_series, b_series, index, warmup):
    pairs = [(a, b) for i, a, b in zip(index, a_series, b_series) if i >= warmup and a is not None and b is not None]
    return pairs


def _distance_series(res: dict, key: str, better: str) -> list:
    """Per frame, what `better` compares: the value, or its distance to 1 or to the target."""
    vals = res["frames"].get(key, [])
    if better == "target":
        ref = res["frames"].get(TARGETS[key], [None] * len(vals))
        return [None if v is None or r is None else abs(v - r) for v, r in zip(vals, ref)]
    if better == "one":
        return [None if v is None else abs(v - 1.0) for v in vals]
    return list(vals)


def paired_difference(best_res: dict, res: dict, key: str, warmup: int, better: str):
    """(mean, lo, hi) of the per-frame difference of `res` from `best_res` in what `better` compares
    (the value, or its distance to the target), after warm-up, with its paired 95% moving-block
    bootstrap CI; None where the two were not scored on the same frames."""
    ia, ib = best_res.get("index", []), res.get("index", [])
    if ia != ib:
        return None
    pairs = _paired(_distance_series(best_res, key, better), _distance_series(res, key, better), ia, warmup)
    if len(pairs) < 2:
        return None
    diffs = [b - a for a, b in pairs]
    if all(d == 0 for d in diffs):
        return 0.0, 0.0, 0.0
    return bootstrap_ci(diffs)


def _not_significant(best_res: dict, res: dict, key: str, warmup: int, better: str) -> bool:
    d = paired_difference(best_res, res, key, warmup, better)
    return d is not None and d[1] <= 0.0 <= d[2]


def sort_key(v: float, better: str) -> float:
    """Smaller is better: the value turned so that sorting ascending ranks it (a `target` value is a
    distance to the target already)."""
    return -v if better == "high" else abs(v - 1.0) if better == "one" else abs(v) if better == "target" else v
