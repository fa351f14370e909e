"""`denoisebench render`: render (or reuse from the cache) one sequence and print its path."""
from __future__ import annotations

from .defaults import CACHE_HELP
from .options import RENDER_OPTIONS, add_arguments


def register(sub) -> None:
    from denoisebench.renderer.presets import DEFAULT, PRESETS

    p = sub.add_parser("render", help="render a 1-spp sequence with features and references")
    p.add_argument("scene", help="a built-in scene name (see `denoisebench scenes`), a Mitsuba 3 .xml file, "
                                 "a glTF 2.0 .gltf/.glb file or a scene spec .toml")
    p.add_argument("--scene-dir", metavar="DIR",
                   help="where the classic scenes are (default: $DENOISEBENCH_SCENES, else ../shared/scenes)")
    p.add_argument("--camera-path", metavar="F", help="camera keyframes, TOML or JSON (docs/RENDERER.md)")
    p.add_argument("--preset", choices=list(PRESETS), default=DEFAULT, help=f"size, frames and spp (default {DEFAULT})")
    p.add_argument("--frames", type=int, metavar="N", help="number of frames (overrides the preset)")
    p.add_argument("--size", metavar="WxH", help="image size, e.g. 320x180 (overrides the preset)")
    p.add_argument("--spp-ref", type=int, metavar="N", help="reference samples per pixel (overrides the preset)")
    p.add_argument("--seed", type=int, metavar="S", help="sequence seed (default 1)")
    p.add_argument("--integrator", choices=["path", "direct", "volpath"], help="Mitsuba integrator (default path)")
    p.add_argument("--max-depth", type=int, metavar="D", help="path length limit (default 3: one bounce)")
    p.add_argument("--cache", metavar="DIR", help=CACHE_HELP)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_render_options(p)
    p.set_defaults(func=main)


def add_render_options(p) -> None:
    """Reference options shared by `render` and `run` (declared in harness/options.py)."""
    add_arguments(p, RENDER_OPTIONS)


def main(args) -> int:
    from denoisebench.renderer.api import ensure_sequence, executor, settings_for

    # Settings are checked before a cluster is started.
    settings_for(args.preset, frames=args.frames, size=args.size, spp_ref=args.spp_ref, seed=args.seed,
                 ref_ceiling=args.ref_ceiling)
    with executor(args.workers, args.scheduler, args.scheduler_timeout) as ex:
        path = ensure_sequence(
            args.scene, args.preset, cache_dir=args.cache, frames=args.frames, size=args.size, spp_ref=args.spp_ref,
            seed=args.seed, camera_path=args.camera_path, progress=not args.quiet, integrator=args.integrator,
            max_depth=args.max_depth, ref_ceiling=args.ref_ceiling, executor=ex, scene_dir=args.scene_dir,
            lock_timeout=args.lock_timeout,
        )
    print(path)
    return 0
