"""Classic interiors: glTF scenes from a scene directory, each with a spec in scenes/classic/.

The assets are not in the repository. The directory is the first of `--scene-dir`,
`$DENOISEBENCH_SCENES`, and `../shared/scenes` beside the repository that exists.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
ENV = "DENOISEBENCH_SCENES"
WHERE_TO_GET = ("the classic scenes come from Benedikt Bitterli's Rendering Resources "
                "(https://benedikt-bitterli.me/resources/) and AMD's Capsaicin test media (sponza, breakfast-room), "
                "converted to plain glTF 2.0 (docs/SCENES.md); "
                f"put them in a folder and name it with --scene-dir or ${ENV}")


@dataclass(frozen=True)
class ClassicScene:
    name: str
    folder: str  # inside the scene directory
    presets: tuple[str, ...]  # presets whose default scene set includes it (when the assets are found)

    @property
    def spec(self) -> Path:
        return HERE / "classic" / f"{self.name}.toml"


CLASSIC = {
    s.name: s
    for s in (
        ClassicScene("wooden-staircase", "wooden-staircase", ("quick", "hd", "paper")),
        ClassicScene("country-kitchen", "country-kitchen", ("hd", "paper")),
        ClassicScene("sponza", "sponza", ("hd", "paper")),
        ClassicScene("breakfast-room", "breakfast-room", ("hd", "paper")),
    )
}


def scene_dir(explicit: str | os.PathLike | None = None) -> Path | None:
    """Where the classic scenes' folders are, or None when no candidate exists."""
    for c in (explicit, os.environ.get(ENV) or None, REPO.parent / "shared" / "scenes"):
        if c is not None and Path(c).is_dir():
            return Path(c).resolve()
    return None


def candidates(explicit=None) -> list[str]:
    return [str(c) for c in (explicit, os.environ.get(ENV) or None, REPO.parent / "shared" / "scenes") if c]


def missing_assets(scene: str, explicit=None) -> str | None:
    """For a classic scene whose files are not found: the message saying where to get them."""
    if scene not in CLASSIC:
        return None
    if explicit is not None and not Path(explicit).is_dir():
        return f"--scene-dir {explicit}: not a directory"
    root = scene_dir(explicit)
    if root is not None and (root / CLASSIC[scene].folder).is_dir():
        return None
    return f"scene {scene!r}: its assets were not found (looked in {', '.join(candidates(explicit))}); {WHERE_TO_GET}"
