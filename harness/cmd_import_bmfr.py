"""`denoisebench import-bmfr DIR`: turn a BMFR-layout directory into a sequence; print its path."""
from __future__ import annotations

from .defaults import CACHE_HELP


def register(sub) -> None:
    p = sub.add_parser("import-bmfr", help="import the BMFR paper's dataset layout as a sequence")
    p.add_argument("dir", help="directory with colorN.exr, shading_normalN.exr, ... and camera_matrices.h or camera.json")
    p.add_argument("--cache", metavar="DIR", help=CACHE_HELP)
    p.set_defaults(func=main)


def main(args) -> int:
    from pathlib import Path

    import json
    import sys

    from denoisebench.renderer.api import default_cache_dir
    from denoisebench.core.bmfr_dataset import import_bmfr
    from denoisebench.core.sequence import MANIFEST, describe_nonfinite

    root = import_bmfr(args.dir, Path(args.cache) if args.cache else default_cache_dir())
    bad = json.loads((Path(root) / MANIFEST).read_text()).get("nonfinite_inputs") or {}
    if bad:
        print(f"denoisebench: warning: non-finite values (NaN/Inf) imported, per buffer over all frames: "
              f"{describe_nonfinite(bad)}; denoisers replace them, which costs quality", file=sys.stderr)
    print(root)
    return 0
