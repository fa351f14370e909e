"""The sentences the reports print about a run and its scenes: what was reused, how the emission was
treated, what fell back, the outlier warning and the scene's credit line."""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .model import Row, SceneTable


def reused(t: SceneTable) -> list[tuple[str, str]]:
    """(method, when it was measured) for runs linked from an identical earlier run."""
    return [(m, (r.get("reused") or {}).get("measured") or "?") for m, r in t.info.get("runs", {}).items()
            if r.get("reused")]


EMISSION_TEXT = {
    "separate": "outside the filters: every method with an `emission` switch takes the 1-spp emission out before "
                "filtering and adds it back after remodulation (`--emission filter` filters it with the rest)",
    "filter": "filtered with the rest, as the published filters do (`--emission filter`; the default takes it out "
              "before filtering and adds it back)",
}


def emission_note(results: dict) -> str | None:
    """How the run treated directly visible emission (None for results that predate the option)."""
    mode = results.get("emission")
    return None if mode not in EMISSION_TEXT else f"Emission: {EMISSION_TEXT[mode]}."


def fallback_notes(t: SceneTable) -> list[str]:
    """One line per method whose defaults fell back on this sequence (what it lacks, what ran instead)."""
    return [f"{m} ran with {'; '.join(run['fallbacks'])}: its default reads channels this sequence does not have."
            for m, run in t.info.get("runs", {}).items() if run.get("fallbacks")]


def outlier_mark(r: Row) -> str:
    """The warning printed beside a method whose output had outlier pixels."""
    return f"⚠ outliers in {r.outlier_frames} frame{'s' if r.outlier_frames != 1 else ''}" if r.outlier_frames else ""


def scene_notes(t: SceneTable) -> list[str]:
    """The notes printed above a scene's summary table."""
    notes = [n for n in (reuse_note(t),) if n] + fallback_notes(t)
    if t.flip_hdr_every > 1:
        notes.append(f"FLIP (HDR), the slowest metric, was computed on every {t.flip_hdr_every}th frame "
                     "(frame indices divisible by it); its mean and CI are over those frames.")
    return notes


def reuse_note(t: SceneTable) -> str | None:
    r = reused(t)
    if not r:
        return None
    when = sorted({w for _, w in r})
    return (f"Outputs, metrics and timings of {', '.join(m for m, _ in r)} were reused from an identical earlier run "
            f"(measured {', '.join(when)}): the sequence, code, parameters, device and display settings are unchanged. "
            "\u201cdenoisebench run --no-reuse\u201d recomputes them.")


def attribution(settings: dict) -> str | None:
    """One line of credit for a scene with an attribution in its manifest (the licence's terms ask for it)."""
    a = (settings or {}).get("attribution")
    if not isinstance(a, dict) or not a:
        return None
    title, author = a.get("title"), a.get("author")
    head = f"\u201c{title}\u201d" if title else "Scene"
    parts = [head + (f" by {author}" if author else "")]
    if a.get("source"):
        parts[0] += f" ({a['source']})"
    if a.get("licence"):
        parts.append(f"licence: {a['licence']}" + (f" ({a['licence_url']})" if a.get("licence_url") else ""))
    if a.get("copyright"):
        parts.append(str(a["copyright"]))
    if a.get("changes"):
        parts.append(f"changes: {a['changes']}")
    return ". ".join(parts) + "."
