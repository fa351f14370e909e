"""The reference's own noise, measured from its two independent halves, and scores corrected for it.

A reference is the mean of N samples split into independent halves of n_a and n_b samples.
Its noise is independent of every method's output, so E[MSE(out, ref)] = MSE(out, truth) +
sigma^2_ref; the halves give sigma^2_ref = E[MSE(a, b)] * n_a n_b / N^2 (a quarter for equal
halves). Derivation, validity rule and limits: docs/METRICS.md ("Noise-corrected scores").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from denoisebench.core.errors import InputError
from .image import psnr_from_mse

# A corrected MSE is a value only when (1) it is at least VALID_SE standard errors above zero (its
# 1-SE uncertainty is then <= 5%, 0.21 dB) and (2) the reference's noise is at most MAX_NOISE_SHARE
# of the measured MSE (a correction of at most 3.01 dB): beyond that the display encoding's
# curvature, not the noise, sets the error (docs/METRICS.md has the measurement).
VALID_SE = 20.0
MAX_NOISE_SHARE = 0.5
# Otherwise a bound: PSNR_corrected >= PSNR of CorrectedMSE.upper.
BOUND_SE = 2.0


def half_weight(spp: tuple[int, int] | None = None) -> float:
    """n_a n_b / (n_a + n_b)^2: sigma^2_ref per unit MSE between the halves (1/4 for equal halves)."""
    if spp is None:
        return 0.25
    try:
        na, nb = (int(v) for v in spp)
    except (TypeError, ValueError):
        raise InputError(f"reference half sample counts must be two integers, got {spp!r}") from None
    if na < 1 or nb < 1:
        raise InputError(f"reference half sample counts must be >= 1, got {na}, {nb}")
    return na * nb / float(na + nb) ** 2


def _pair(a, b, what: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape or a.size == 0:
        raise InputError(f"{what}: the two reference halves must have one non-empty shape, got {a.shape} and {b.shape}")
    return a, b


def noise_values(half_a, half_b, spp: tuple[int, int] | None = None) -> np.ndarray:
    """sigma^2_ref per value: (half_a - half_b)^2 * n_a n_b / N^2, float64, the halves' shape.

    Its mean is `reference_noise_variance`; the corrected scores use it as is, the temporal
    metrics carry it (as float32) through their warp.
    """
    a, b = _pair(half_a, half_b, "reference noise")
    d = a.astype(np.float64) - b
    d *= d
    d *= half_weight(spp)
    return d


def reference_noise_variance(half_a, half_b, spp: tuple[int, int] | None = None) -> float:
    """sigma^2_ref: the full reference's noise variance per value, MSE(half_a, half_b) * n_a n_b / N^2.

    Pass the halves in the encoding the score uses (e.g. display-encoded for PSNR); any shape
    (images, temporal differences of halves) as long as both halves have the same one.
    """
    return float(np.mean(noise_values(half_a, half_b, spp)))


@dataclass(frozen=True)
class CorrectedMSE:
    mse: float  # MSE(out, ref)
    sigma2: float  # the reference's noise variance, estimated from the halves
    corrected: float  # mse - sigma2: the estimate of MSE(out, truth)
    se: float  # standard error of `corrected` (pixels taken as independent draws)
    valid: bool  # the rule above

    @property
    def upper(self) -> float:
        """A conservative upper limit of MSE(out, truth) for reference-limited frames.

        max(corrected, 0) + BOUND_SE * se, but never below (1 - MAX_NOISE_SHARE) * mse: where the
        noise dominates, only "the noise is at least that share" is trusted, not its exact size.
        """
        return min(self.mse, max((1.0 - MAX_NOISE_SHARE) * self.mse, max(self.corrected, 0.0) + BOUND_SE * self.se))


def corrected_mse(out, ref, half_a, half_b, spp: tuple[int, int] | None = None) -> CorrectedMSE:
    """MSE(out, ref) minus the reference's noise variance, with its standard error and the validity rule.

    All four images in the score's encoding. The per-value terms (out - ref)^2 - w (a - b)^2 have
    mean MSE - sigma^2_ref; their spread gives the standard error.
    """
    return corrected_mse_noise(out, ref, noise_values(half_a, half_b, spp))


def corrected_mse_noise(out, ref, noise) -> CorrectedMSE:
    """`corrected_mse` from the per-value noise `noise_values` (shared by every method of a scene)."""
    out = np.asarray(out)
    ref = np.asarray(ref)
    noise = np.asarray(noise, dtype=np.float64)
    if out.shape != ref.shape or out.shape != noise.shape:
        raise InputError(f"noise-corrected MSE: output {out.shape}, reference {ref.shape} and halves {noise.shape} "
                         "must have one shape")
    e = out.astype(np.float64) - ref
    e *= e
    m = float(np.mean(e))
    s2 = float(np.mean(noise))
    e -= noise  # per-value corrected squared error
    se = float(np.std(e)) / math.sqrt(e.size)
    c = m - s2
    valid = c > 0.0 and c >= VALID_SE * se and s2 <= MAX_NOISE_SHARE * m
    return CorrectedMSE(m, s2, c, se, valid)


def corrected_psnr(out_enc, ref_enc, half_a_enc, half_b_enc, spp: tuple[int, int] | None = None) -> dict:
    """{"value", "bound", "sigma2"}: PSNR (peak 1) from MSE - sigma^2_ref of display-encoded images.

    value: the corrected PSNR where the rule calls it valid, else None (reference-limited);
    bound: for reference-limited frames a lower bound (PSNR of CorrectedMSE.upper), else None.
    """
    return corrected_psnr_noise(out_enc, ref_enc, noise_values(half_a_enc, half_b_enc, spp))


def corrected_psnr_noise(out_enc, ref_enc, noise) -> dict:
    """`corrected_psnr` from the per-value noise `noise_values` of the encoded halves."""
    c = corrected_mse_noise(out_enc, ref_enc, noise)
    if c.valid:
        return {"value": psnr_from_mse(c.corrected), "bound": None, "sigma2": c.sigma2}
    return {"value": None, "bound": psnr_from_mse(c.upper), "sigma2": c.sigma2}
