"""`denoisebench scenes`: list the built-in scenes."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("scenes", help="list the built-in scenes, one line each")
    p.set_defaults(func=main)


def main(args) -> int:
    from renderer.api import default_scenes, scene_summaries

    defaults = set(default_scenes())
    for name, summary in scene_summaries().items():
        mark = "" if name in defaults else "  (not in the default set)"
        print(f"{name}: {summary}{mark}")
    return 0
