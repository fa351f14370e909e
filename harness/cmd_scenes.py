"""`denoisebench scenes`: list the built-in scenes and where the classic ones are."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("scenes", help="list the built-in scenes, one line each, and where the classic scenes are")
    p.add_argument("--scene-dir", metavar="DIR",
                   help="where the classic scenes are (default: $DENOISEBENCH_SCENES, else ../shared/scenes)")
    p.set_defaults(func=main)


def main(args) -> int:
    from denoisebench.renderer.api import scene_summaries
    from denoisebench.scenes.builtin import SCENES
    from denoisebench.scenes.classic import CLASSIC, WHERE_TO_GET, candidates, scene_dir

    root = scene_dir(args.scene_dir)
    for name, summary in scene_summaries().items():
        if name in CLASSIC:
            c = CLASSIC[name]
            found = root is not None and (root / c.folder).is_dir()
            where = f"  [{root / c.folder}]" if found else "  [assets not found]"
            mark = f"  (default for: {', '.join(c.presets)})" + where
        else:
            b = SCENES[name]
            mark = f"  (default for: {', '.join(b.presets)})" if b.presets else "  (not in any default set)"
        print(f"{name}: {summary}{mark}")
    if root is None or not all((root / c.folder).is_dir() for c in CLASSIC.values()):
        print(f"classic scenes: not found (looked in {', '.join(candidates(args.scene_dir))}); {WHERE_TO_GET}")
    else:
        print(f"classic scenes: {root}")
    return 0
