"""Where a method loses: its squared error split over pixel classes of the frame (docs/METRICS.md,
"Error by pixel class").

Every pixel gets one class, the first that applies in CLASSES' order: a directly visible emitter
(the frame's emission channel is non-zero), disoccluded (a hit with no valid history in the
temporal warp), a geometric edge (a normal or depth discontinuity to a 4-neighbour, or a hit/miss
boundary), low albedo (a hit with an albedo channel below LOW_ALBEDO), else the rest. The map
depends on the frame alone, so one is made per frame for every method (metrics/shared.py).
"""
from __future__ import annotations

import math

import numpy as np

from .image import psnr_from_mse

CLASSES = ("emitter", "disoccluded", "edge", "low_albedo", "rest")
LOW_ALBEDO = 0.01
EDGE_ANGLE_DEG = 25.0
EDGE_COS = math.cos(math.radians(EDGE_ANGLE_DEG))
EDGE_DEPTH = 0.1  # a relative depth jump above this between neighbours is an edge
SERIES = tuple(f"class_{kind}_{c}" for c in CLASSES for kind in ("pixels", "sse"))
"""The per-frame series: each class's pixel count and summed squared error (display-encoded RGB)."""


def edges(normal: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels with a normal, depth or hit/miss discontinuity to a right or lower neighbour
    (both sides are marked)."""
    hit = depth > 0
    out = np.zeros(depth.shape, bool)
    for a, b in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
                 ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):
        ha, hb = hit[a], hit[b]
        za, zb = depth[a], depth[b]
        cos = np.einsum("...c,...c->...", normal[a].astype(np.float64), normal[b].astype(np.float64))
        jump = np.abs(za - zb) > EDGE_DEPTH * np.minimum(za, zb)
        d = (ha != hb) | (ha & hb & (jump | (cos < EDGE_COS)))
        out[a] |= d
        out[b] |= d
    return out


def class_map(normal, depth, albedo, emission=None, history=None) -> np.ndarray:
    """(H, W) uint8 index into CLASSES. history: (H, W) bool, where the warp found a valid history
    (None: none anywhere, as on a first frame); emission None: no emitter class."""
    depth = np.asarray(depth, np.float32)
    hit = depth > 0
    labels = np.full(depth.shape, CLASSES.index("rest"), np.uint8)
    masks = {
        "low_albedo": hit & (np.asarray(albedo).min(axis=-1) < LOW_ALBEDO),
        "edge": edges(np.asarray(normal), depth),
        "disoccluded": hit & (True if history is None else ~np.asarray(history, bool)),
        "emitter": (np.asarray(emission).max(axis=-1) > 0) if emission is not None else np.zeros_like(hit),
    }
    for c in ("low_albedo", "edge", "disoccluded", "emitter"):  # later assignments win: CLASSES' order
        labels[masks[c]] = CLASSES.index(c)
    return labels


def class_errors(out_enc: np.ndarray, ref_enc: np.ndarray, labels: np.ndarray) -> dict:
    """This frame's SERIES values: per class, its pixels and the sum of its squared errors."""
    d = out_enc.astype(np.float64) - ref_enc.astype(np.float64)
    se = np.einsum("...c,...c->...", d, d).ravel()
    idx = labels.ravel()
    pixels = np.bincount(idx, minlength=len(CLASSES))
    sse = np.bincount(idx, weights=se, minlength=len(CLASSES))
    v = {}
    for i, c in enumerate(CLASSES):
        v[f"class_pixels_{c}"] = float(pixels[i])
        v[f"class_sse_{c}"] = float(sse[i])
    return v


def summarize_classes(frames: dict, keep: list[bool]) -> dict | None:
    """Per class over the kept frames, pooled: its share of the pixels, its share of the squared error,
    and its PSNR (dB, display-encoded, as the PSNR column); None without the series."""
    if any(k not in frames for k in SERIES):
        return None
    tot = {c: [0.0, 0.0] for c in CLASSES}
    for c in CLASSES:
        for n, e, ok in zip(frames[f"class_pixels_{c}"], frames[f"class_sse_{c}"], keep):
            if ok and n is not None and e is not None:
                tot[c][0] += n
                tot[c][1] += e
    pixels = sum(n for n, _ in tot.values())
    sse = sum(e for _, e in tot.values())
    if pixels <= 0:
        return None
    return {c: {"pixel_share": n / pixels, "error_share": (e / sse) if sse > 0 else 0.0,
                "psnr": psnr_from_mse(e / (3 * n)) if n > 0 else None, "pixels": int(n)}
            for c, (n, e) in tot.items()}
