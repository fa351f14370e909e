"""`denoisebench export-bmfr SEQUENCE OUTDIR`: write a sequence in the BMFR dataset layout."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("export-bmfr", help="export a sequence to the BMFR paper's dataset layout")
    p.add_argument("sequence", help="a sequence directory (as printed by `denoisebench render`)")
    p.add_argument("outdir", help="directory for colorN.exr, ..., camera_matrices.h, camera.json")
    p.set_defaults(func=main)


def main(args) -> int:
    from denoisebench.core.bmfr_dataset import export_bmfr
    from denoisebench.core.sequence import Sequence

    from denoisebench.core.errors import InputError
    from .outpaths import check_parent

    Sequence(args.sequence).check_files()  # a bad sequence is reported before anything is created
    out = Path(args.outdir)
    if out.exists() and not out.is_dir():
        raise InputError(f"output directory {out}: exists and is not a directory")
    check_parent(out)  # out itself appears when complete
    print(export_bmfr(args.sequence, out))  # with the denoisers' conventions (core/conventions.py)
    return 0
