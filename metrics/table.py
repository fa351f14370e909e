"""Every metric, declared once: its key, label, direction, unit, kind and legend.

The metrics compute the keys of each kind (metrics/sequence.py) and the reports read the rest
(reports/model.py), so a metric's name, direction and explanation cannot differ between them.
Definitions: docs/METRICS.md.
"""
from __future__ import annotations

from dataclasses import dataclass

BETTER = ("high", "low", "target", "one")
"""high / low: larger / smaller is better; target: closest to the reference's own value (`target`);
one: closest to 1."""

FORMATS = ("2f", "4f", "time", "count", "auto")
"""How a value is printed: 2 or 4 decimals; time and count: 2 or 1 decimals below 100, none above;
auto: 4 decimals, exponent notation below 1e-3 and from 1e4."""

KINDS = ("image", "temporal", "block", "sequence", "timing")
"""image: per frame from the output and the reference; temporal: per frame from two consecutive frames;
block: per frame on a block grid; sequence: once per sequence; timing: from the denoiser's timings."""


@dataclass(frozen=True)
class Metric:
    key: str
    label: str  # "" for a per-frame value that is no column of its own (flicker_ref, warp_valid)
    better: str
    unit: str
    kind: str
    legend: str = ""  # the sentence the reports' legend gives it, where its label alone does not say enough
    ranked: bool = True  # False: shown, but never ranked or marked best
    target: str | None = None  # better == "target": the per-frame key of the reference's own value
    plot: str | None = None  # the y-axis title of its per-frame plot, for the metrics that get one
    format: str = "auto"  # FORMATS


METRICS: tuple[Metric, ...] = (
    Metric("psnr", "PSNR", "high", "dB", "image", format="2f", plot="PSNR (dB)"),
    Metric("psnr_corrected", "PSNR corrected", "high", "dB", "image", format="2f", ranked=False, legend=(
        "PSNR corrected: PSNR against the noise-free image, estimated by subtracting the reference's own noise "
        "(measured from its two independent halves) from the MSE; \"≥ x\": reference-limited (the reference's "
        "noise is half the error or more), x is a lower bound (docs/METRICS.md). It is not ranked: paired "
        "differences between methods need no correction, because the reference noise is common to all and "
        "cancels.")),
    Metric("ssim", "SSIM", "high", "", "image", format="4f", plot="SSIM"),
    Metric("ssim_luma", "SSIM (luma)", "high", "", "image", format="4f"),
    Metric("flip_ldr", "FLIP (LDR)", "low", "", "image", plot="FLIP (LDR)"),
    Metric("flip_hdr", "FLIP (HDR)", "low", "", "image"),
    Metric("relmse", "relMSE", "low", "", "image"),
    Metric("smape", "SMAPE", "low", "", "image"),
    Metric("outliers", "Outliers", "low", "px", "image", format="count", legend=(
        "Outliers: pixels per frame that were non-finite, negative or above 10× the reference's maximum.")),
    Metric("tpsnr", "tPSNR", "high", "dB", "temporal", format="2f"),
    Metric("tmae", "tMAE", "low", "", "temporal", plot="Temporal error (tMAE)"),
    Metric("trmae", "tRMAE", "low", "", "temporal"),
    Metric("flicker", "Flicker", "target", "", "temporal", target="flicker_ref",
           plot="Flicker: RMS of the warped change", legend=(
               "Flicker: RMS over pixels of the output's change from the previous frame warped into this one "
               "(camera motion removed, disocclusions masked); the reference's value has its own noise removed.")),
    Metric("flicker_ref", "", "low", "", "temporal"),
    Metric("tpsnr_warped", "tPSNR warped", "high", "dB", "temporal", format="2f",
           plot="tPSNR of the warped changes (dB)", legend="tPSNR warped: PSNR of the warped change against the reference's (does the output change as "
                  "the reference does)."),
    Metric("warp_valid", "", "high", "", "temporal"),
    Metric("blockiness", "Blockiness", "one", "", "block", legend=(
        "Blockiness: error-gradient energy across block-grid lines (the method's own grid, else the one the run "
        "names: BMFR's by default) over that across lines half a block away; 1 means no seams.")),
    Metric("cvvdp", "CVVDP", "high", "JOD", "sequence"),  # optional (--metrics +cvvdp)
    Metric("time_ms", "Time", "low", "ms", "timing", format="time", legend=(
        "Time: the median total device time per frame (frame 0, which builds the programs, left out) and its "
        "95th percentile, measured while the method had the device to itself; no ≈ marks.")),
)

BY_KEY = {m.key: m for m in METRICS}


def keys(kind: str) -> tuple[str, ...]:
    """The keys of one kind, in table order."""
    if kind not in KINDS:
        raise ValueError(f"unknown metric kind {kind!r}")
    return tuple(m.key for m in METRICS if m.kind == kind)
