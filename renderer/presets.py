"""Render presets: image size, frame count and reference sample count."""
from __future__ import annotations

from dataclasses import dataclass

from denoisebench.core.errors import InputError


@dataclass(frozen=True)
class Preset:
    name: str
    width: int
    height: int
    frames: int
    spp_ref: int
    summary: str


PRESETS = {
    p.name: p
    for p in (
        # 13 frames: the 5 warm-up frames leave 8 to summarise (and the static hold, frames 4-11, fits).
        Preset("smoke", 128, 72, 13, 32, "seconds per scene; used by the tests"),
        # 64 spp, not 256: see docs/RENDERER.md (timings) - 256 spp would make
        # `make run` take a quarter of an hour on two cores.
        Preset("quick", 320, 180, 30, 64, "the default: a few minutes per scene on 2 cores"),
        # The paper's resolution with references a 2-core machine can render: ~30 min per scene
        # (measured per-spp rates in docs/RENDERER.md); --ref-ceiling or --spp-ref for more.
        Preset("hd", 1280, 720, 30, 64, "the BMFR paper's 1280x720 with 64-spp references: up to ~30 min per scene on 2 cores"),
        Preset("paper", 1280, 720, 60, 4096, "the BMFR paper's setting: 720p, 60 frames, 4096-spp references"),
    )
}
DEFAULT = "quick"


def get(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})") from None


def parse_size(text: str, what: str = "size", minimum: int = 1, maximum: int | None = None) -> tuple[int, int]:
    """'WxH' -> (W, H), each side in [minimum, maximum]; the one parser of sizes for every command."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"{what} {text!r}: expected WIDTHxHEIGHT, e.g. 320x180") from None
    if w < minimum or h < minimum or (maximum is not None and (w > maximum or h > maximum)):
        bound = f"{minimum}..{maximum}" if maximum is not None else f"at least {minimum}"
        raise InputError(f"{what} {text!r}: width and height must be {bound}")
    return w, h
