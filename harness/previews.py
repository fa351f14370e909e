"""Per sequence: what results.json records about it (describe_sequence, the reference's noise
ceiling) and the input and reference previews, linked from an identical earlier run where one exists."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from denoisebench.metrics.image import psnr
from denoisebench.reports.images import write_png

from . import reuse
from .config import RunConfig
from .progress import progress_bar


def _mean(values) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else None


def reference_noise_psnr(seq, transform) -> list[float | None]:
    """Per frame, PSNR between the reference's two independent halves in the metrics' display encoding.

    The metrics compare display-encoded images, so the reference's noise ceiling is measured the
    same way. Sequences without stored halves (e.g. imported) fall back to the manifest's value.
    """
    out = []
    for i in range(len(seq)):
        halves = seq.reference_halves(i)
        if halves is None:
            out.append(seq.reference_psnr(i))
            continue
        a, b = (transform.encode(h, f"reference half {i}") for h in halves)
        out.append(psnr(a, b))
    return out


def describe_sequence(seq, sdir: str, transform) -> dict:
    """The scene and render settings the report prints (from the sequence's manifest)."""
    m = dict(seq.manifest)
    ref_psnr = reference_noise_psnr(seq, transform)
    settings = {k: v for k, v in m.items() if k not in ("frames",)}
    return {
        "name": seq.name,
        "dir": sdir,
        "sequence": str(seq.root.resolve()),
        "width": seq.width,
        "height": seq.height,
        "frames": len(seq),
        "settings": settings,
        "reference_noise_psnr": {"mean": _mean(ref_psnr), "per_frame": ref_psnr},
        "inputs": {"input": f"{sdir}/input", "reference": f"{sdir}/reference"},
        "runs": {},
    }


def write_input_previews(seq, out: Path, sdir: str, transform, enabled: bool) -> None:
    for i in progress_bar(range(len(seq)), len(seq), f"{seq.name}: input and reference previews", enabled):
        f = seq.frame(i)
        write_png(out / sdir / "input" / f"{i:04d}.png", transform.encode(_sanitised(f.color), "input"))
        write_png(out / sdir / "reference" / f"{i:04d}.png", transform.encode(seq.reference(i), "reference"))


def previews(seq, out: Path, sdir: str, transform, cfg: RunConfig) -> None:
    """Input and reference previews, linked from an identical earlier run where one exists."""
    kinds = ("input", "reference")
    key = None
    if cfg.reuse:
        try:
            key = reuse.preview_key(seq, transform.describe())
        except OSError:
            key = None
        if key is not None:
            rec = reuse.load(reuse.cache_dir(cfg), key, out / sdir, kinds)
            if rec is not None and rec.get("frames") == len(seq):
                return
    write_input_previews(seq, out, sdir, transform, cfg.progress)
    if key is not None:
        reuse.store(reuse.cache_dir(cfg), key, out / sdir, {"frames": len(seq)}, kinds)


def _sanitised(img):
    # The raw 1-spp input may hold NaN/Inf samples; previews show them as black.
    return np.nan_to_num(np.asarray(img, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
