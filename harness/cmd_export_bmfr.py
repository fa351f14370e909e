"""`denoisebench export-bmfr SEQUENCE OUTDIR`: write a sequence in the BMFR dataset layout."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("export-bmfr", help="export a sequence to the BMFR paper's dataset layout")
    p.add_argument("sequence", help="a sequence directory (as printed by `denoisebench render`)")
    p.add_argument("outdir", help="directory for colorN.exr, ..., camera_matrices.h, camera.json")
    p.set_defaults(func=main)


def bmfr_limits(sequence) -> dict[str, float]:
    """The reprojection limits the denoisers use on this sequence (derived from frame 0's extent)."""
    from denoisebench.denoisers.stages import NORMAL_LIMIT, default_pos_limit, scene_extent
    from denoisebench.renderer.sequence import Sequence

    seq = Sequence(sequence)
    f = seq.frame(0)
    ext = scene_extent(f.position, f.depth)
    pos = default_pos_limit(ext, seq.width, seq.height) if ext is not None else 0.0
    return {"position_limit_squared": pos, "normal_limit_squared": NORMAL_LIMIT}


def main(args) -> int:
    from denoisebench.denoisers.stages import DEMOD_EPS
    from denoisebench.renderer.bmfr import export_bmfr
    from denoisebench.renderer.sequence import Sequence

    from .errors import InputError
    from .outpaths import check_parent

    Sequence(args.sequence).check_files()  # a bad sequence is reported before anything is created
    out = Path(args.outdir)
    if out.exists() and not out.is_dir():
        raise InputError(f"output directory {out}: exists and is not a directory")
    check_parent(out)  # out itself appears when complete
    print(export_bmfr(args.sequence, out, albedo_eps=DEMOD_EPS, **bmfr_limits(args.sequence)))
    return 0
