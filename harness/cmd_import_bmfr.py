"""`denoisebench import-bmfr DIR`: turn a BMFR-layout directory into a sequence; print its path."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("import-bmfr", help="import the BMFR paper's dataset layout as a sequence")
    p.add_argument("dir", help="directory with colorN.exr, shading_normalN.exr, ... and camera_matrices.h or camera.json")
    p.add_argument("--cache", metavar="DIR", help="cache directory (default $DENOISEBENCH_CACHE or ./cache)")
    p.set_defaults(func=main)


def main(args) -> int:
    from pathlib import Path

    from denoisers.stages import DEMOD_EPS
    from renderer.api import default_cache_dir
    from renderer.bmfr import import_bmfr

    print(import_bmfr(args.dir, Path(args.cache) if args.cache else default_cache_dir(), albedo_eps=DEMOD_EPS))
    return 0
