"""What of a result folder's per-frame files is still there (a report can be regenerated from a folder
whose outputs were deleted since the run)."""
from __future__ import annotations

from pathlib import Path


def missing_outputs(results: dict) -> list[tuple[str, str, str]]:
    """(scene, method, what is missing) for runs whose output files left the result folder."""
    return [(scene.get("name", scene["dir"]), m, run["missing_outputs"])
            for scene in results.get("scenes", []) for m, run in scene.get("runs", {}).items()
            if run.get("missing_outputs")]


_EXT = {"exr": "exr", "png": "png", "flip": "png", "relmse": "png"}


def check_outputs(out: Path, results: dict) -> list[tuple[str, str, str]]:
    """Mark runs (in `results`, in memory) whose per-frame files are missing from `out`; return them."""
    for scene in results.get("scenes", []):
        n = scene.get("frames") or 0
        for run in scene.get("runs", {}).values():
            if run.get("status") != "ok":
                continue
            gone = []
            for kind, rel in (run.get("outputs") or {}).items():
                d = Path(out) / rel
                have = sum((d / f"{i:04d}.{_EXT.get(kind, 'png')}").is_file() for i in range(n))
                if have < n:
                    gone.append(f"{kind} {n - have} of {n} frames")
            if gone:
                run["missing_outputs"] = ", ".join(gone)
    return missing_outputs(results)
