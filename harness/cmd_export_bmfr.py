"""`denoisebench export-bmfr SEQUENCE OUTDIR`: write a sequence in the BMFR dataset layout."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("export-bmfr", help="export a sequence to the BMFR paper's dataset layout")
    p.add_argument("sequence", help="a sequence directory (as printed by `denoisebench render`)")
    p.add_argument("outdir", help="directory for colorN.exr, ..., camera_matrices.h, camera.json")
    p.set_defaults(func=main)


def main(args) -> int:
    from renderer.bmfr import export_bmfr

    print(export_bmfr(args.sequence, args.outdir))
    return 0
