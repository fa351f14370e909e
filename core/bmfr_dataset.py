"""The BMFR paper's dataset layout (Koskela et al. 2019, github.com/maZZZu/bmfr).

Per frame N (no zero padding): color{N}.exr, shading_normal{N}.exr,
world_position{N}.exr, albedo{N}.exr, reference{N}.exr, 3-channel float32;
camera data in the authors' C header camera_matrices.h
(`camera_matrices[F][4][4]`, `pixel_offsets[F][2]`, `position_limit_squared`,
`normal_limit_squared`), which we also write as plain JSON (camera.json).

The authors' kernels never divide by albedo, they only multiply by it at the
end: their colour input is demodulated. color{N}.exr is therefore colour / A
with A the denoisers' albedo term (max(albedo, eps) per channel, 1 where the
albedo is all zero), and import multiplies by A. Float32 division is not
exactly invertible (fl(fl(c/A)·A) != c for about 10 % of pixels), so the
export also writes the radiance itself (radiance{N}.exr, which the authors'
code never reads) and import prefers it: export then import is exact. Conventions, read from the authors' kernel
(`accumulate_noisy_data` in opencl/bmfr.cl): the matrix multiplies a ROW vector
(clip = (x, y, z, 1) · M), ndc.y grows downwards with the image row, and the
sample of pixel (i, j) lies at uv·(W, H) = (i + off.x, j + 1 - off.y). Ours
(docs/FORMAT.md) uses column vectors, ndc.y up and a centred jitter, so

    M_bmfr = (diag(1, -1, 1, 1) · M_ours)ᵀ
    off.x = 0.5 + jitter.x,  off.y = 0.5 - jitter.y
"""
from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np

from .atomic import StagingDir, write_atomic_bytes
from .conventions import DEMOD_EPS, albedo_term, reprojection_limits
from .errors import InputError
from .exr import exr_size, read_rgb, write_rgb
from .sequence import (FORMAT_VERSION, Sequence, frame_path, nonfinite_counts, reference_path, write_frame_exr,
                       write_manifest)

FLIP_Y = np.diag([1.0, -1.0, 1.0, 1.0])
NAMES = ("color", "shading_normal", "world_position", "albedo", "reference")
RADIANCE = "radiance"
# Optional channels exported as {name}{N}.exr beside the layout (the authors' code never opens them).
LIGHT = ("emission", "direct", "indirect")
# Changes what import makes of the same files: part of the import cache key.
IMPORT_VERSION = 2


def demodulate(color: np.ndarray, albedo: np.ndarray, eps: float) -> np.ndarray:
    return (np.asarray(color, np.float32) / albedo_term(albedo, eps)).astype(np.float32)


def remodulate(demod: np.ndarray, albedo: np.ndarray, eps: float) -> np.ndarray:
    return (np.asarray(demod, np.float32) * albedo_term(albedo, eps)).astype(np.float32)


def to_bmfr(w2c: np.ndarray, jitter) -> tuple[np.ndarray, np.ndarray]:
    m = (FLIP_Y @ np.asarray(w2c, np.float64)).T
    return m, np.array([0.5 + jitter[0], 0.5 - jitter[1]])


def from_bmfr(m: np.ndarray, offset) -> tuple[np.ndarray, np.ndarray]:
    w2c = FLIP_Y @ np.asarray(m, np.float64).T
    return w2c, np.array([offset[0] - 0.5, 0.5 - offset[1]])


def camera_position(w2c: np.ndarray) -> np.ndarray:
    """The centre of projection: where clip x, y and w all vanish."""
    a = w2c[[0, 1, 3], :3]
    b = -w2c[[0, 1, 3], 3]
    return np.linalg.solve(a, b)


def c_float(v: float) -> str:
    """A C float literal that reads back as float32(v): '0.0f', '1.5f', '1e-05f' (never '0f')."""
    v = float(np.float32(v))
    if not np.isfinite(v):
        raise ValueError(f"cannot write {v} as a C float literal")
    t = f"{v:.9g}"
    if not any(ch in t for ch in ".en"):
        t += ".0"
    return t + "f"


def header_text(matrices: np.ndarray, offsets: np.ndarray, position_limit_squared: float,
                normal_limit_squared: float) -> str:
    n = len(matrices)
    rows = []
    for m in matrices:
        rows.append("    {" + ", ".join("{" + ", ".join(c_float(v) for v in r) + "}" for r in m) + "}")
    offs = ",\n".join(f"    {{{c_float(o[0])}, {c_float(o[1])}}}" for o in offsets)
    return (
        "// Camera data in the BMFR dataset's form (github.com/maZZZu/bmfr).\n"
        "// camera_matrices[f]: world -> clip for ROW vectors, ndc y down the image.\n"
        "// pixel_offsets[f]: the frame's sample position inside each pixel, x right, y up, in [0, 1].\n"
        "// The reprojection limits the authors' host code passes to its kernels (squared distances).\n"
        f"const float position_limit_squared = {c_float(position_limit_squared)};\n"
        f"const float normal_limit_squared = {c_float(normal_limit_squared)};\n\n"
        f"float camera_matrices[{n}][4][4] = {{\n" + ",\n".join(rows) + "\n};\n\n"
        f"float pixel_offsets[{n}][2] = {{\n" + offs + "\n};\n"
    )


def _numbers_after(text: str, name: str, shape: tuple) -> np.ndarray:
    m = re.search(rf"\b{name}\s*\[\s*(\d+)\s*\]((?:\s*\[\s*\d+\s*\])*)\s*=\s*\{{", text)
    if m is None:
        raise InputError(f"no `{name}[...] = {{...}}` array in the camera header")
    count = int(m.group(1))
    depth, i = 1, m.end()
    while depth and i < len(text):
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        i += 1
    body = re.sub(r"//[^\n]*|/\*.*?\*/", " ", text[m.end():i - 1], flags=re.S)
    nums = re.findall(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?", body)
    want = count * int(np.prod(shape))
    if len(nums) != want:
        raise InputError(f"`{name}` has {len(nums)} numbers, expected {want} for {count} frames")
    return np.array([float(v) for v in nums]).reshape((count,) + shape)


def parse_header(text: str) -> tuple[np.ndarray, np.ndarray]:
    return _numbers_after(text, "camera_matrices", (4, 4)), _numbers_after(text, "pixel_offsets", (2,))


def parse_limits(text: str) -> dict[str, float]:
    """`position_limit_squared` and `normal_limit_squared` where the header defines them."""
    out = {}
    for name in ("position_limit_squared", "normal_limit_squared"):
        m = re.search(rf"\b{name}\s*=\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)", text)
        if m:
            out[name] = float(m.group(1))
    return out


def export_bmfr(sequence: Path, outdir: Path, *, albedo_eps: float = DEMOD_EPS,
                position_limit_squared: float | None = None, normal_limit_squared: float | None = None) -> Path:
    """Write `sequence` in the BMFR layout; colour demodulated by the albedo term with `albedo_eps`.

    The limits go into camera_matrices.h for the authors' host code; by default the ones the
    denoisers' shared reprojection applies to this sequence (core/conventions.py).
    """
    seq = Sequence(sequence)
    seq.check_files()  # a damaged sequence is refused before anything is written
    if position_limit_squared is None or normal_limit_squared is None:
        f0 = seq.frame(0)
        lim = reprojection_limits(f0.position, f0.depth, seq.width, seq.height)
        position_limit_squared = lim["position_limit_squared"] if position_limit_squared is None \
            else position_limit_squared
        normal_limit_squared = lim["normal_limit_squared"] if normal_limit_squared is None else normal_limit_squared
    out = Path(outdir)
    try:
        staging = StagingDir(out)
    except OSError as e:
        raise InputError(f"output directory {out} cannot be created ({e.strerror or e})") from None
    try:
        _export(seq, staging.dir, albedo_eps, position_limit_squared, normal_limit_squared)
    except BaseException:
        staging.abort()  # a frame that turns out unreadable leaves nothing behind
        raise
    return staging.commit()


def _export(seq: Sequence, out: Path, albedo_eps: float, position_limit_squared: float,
            normal_limit_squared: float) -> None:
    mats, offs, poss = [], [], []
    for i in range(len(seq)):
        f = seq.frame(i)
        write_rgb(out / f"color{i}.exr", demodulate(f.color, f.albedo, albedo_eps))
        write_rgb(out / f"{RADIANCE}{i}.exr", f.color)
        for k in LIGHT:
            if getattr(f, k) is not None:
                write_rgb(out / f"{k}{i}.exr", getattr(f, k))
        write_rgb(out / f"shading_normal{i}.exr", f.normal)
        write_rgb(out / f"world_position{i}.exr", f.position)
        write_rgb(out / f"albedo{i}.exr", f.albedo)
        write_rgb(out / f"reference{i}.exr", seq.reference(i))
        m, o = to_bmfr(f.world_to_clip, f.jitter)
        mats.append(m)
        offs.append(o)
        poss.append(f.camera_position)
    mats, offs = np.array(mats), np.array(offs)
    limits = {"position_limit_squared": float(np.float32(position_limit_squared)),
              "normal_limit_squared": float(np.float32(normal_limit_squared))}
    write_atomic_bytes(out / "camera_matrices.h", header_text(mats, offs, **limits).encode())
    cam = {
        "convention": "BMFR: clip = [x y z 1] * M (row vector); uv = (clip.xy / clip.w + 1) / 2; row index = uv.y * height "
                      "(y down); pixel (i, j) was sampled at uv * (width, height) = (i + off.x, j + 1 - off.y)",
        "width": seq.width, "height": seq.height,
        "camera_matrices": mats.tolist(), "pixel_offsets": offs.tolist(),
        "camera_positions": np.array(poss).tolist(),
        **limits,
        "color": f"radiance / A, A = albedo term with eps {albedo_eps} (max(albedo, eps), 1 where the albedo "
                 f"is all zero); {RADIANCE}N.exr holds the radiance itself",
        "albedo_eps": albedo_eps,
        "source": {"sequence": str(seq.root), "scene": seq.manifest.get("scene", {})},
    }
    write_atomic_bytes(out / "camera.json", json.dumps(cam, indent=1).encode())


def _frame_count(d: Path) -> int:
    n = 0
    while (d / f"color{n}.exr").is_file():
        n += 1
    return n


def import_bmfr(src: Path, cache_dir: Path, *, albedo_eps: float = DEMOD_EPS) -> Path:
    """A sequence from a BMFR-layout directory: colour = color{N} · A (or radiance{N}.exr where present)."""
    d = Path(src)
    if not d.is_dir():
        raise InputError(f"{d}: not a directory")
    n = _frame_count(d)
    if n == 0:
        raise InputError(f"{d}: no color0.exr: not a BMFR-layout directory")
    if (d / "camera.json").is_file():
        try:
            cam = json.loads((d / "camera.json").read_text())
            mats = np.asarray(cam["camera_matrices"], np.float64).reshape(-1, 4, 4)
            offs = np.asarray(cam["pixel_offsets"], np.float64).reshape(-1, 2)
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InputError(f"{d / 'camera.json'}: malformed camera data ({e})") from None
    elif (d / "camera_matrices.h").is_file():
        try:
            mats, offs = parse_header((d / "camera_matrices.h").read_text(errors="replace"))
        except InputError as e:
            raise InputError(f"{d / 'camera_matrices.h'}: {e}") from None
    else:
        raise InputError(f"{d}: no camera data (camera.json or camera_matrices.h)")
    if len(mats) < n or len(offs) < n:
        raise InputError(f"{d}: {n} frames but camera data for only {min(len(mats), len(offs))}")
    have_ref = all((d / f"reference{i}.exr").is_file() for i in range(n))
    light = [k for k in LIGHT if all((d / f"{k}{i}.exr").is_file() for i in range(n))]
    stat = [(p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(d.iterdir()) if p.is_file()]
    key = hashlib.sha256(json.dumps([IMPORT_VERSION, albedo_eps, str(d.resolve()), stat]).encode()).hexdigest()[:16]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in d.resolve().name) or "bmfr"
    root = Path(cache_dir) / f"bmfr-{safe}-{n}f-{key}"
    if (root / "manifest.json").is_file() and Sequence(root).manifest.get("complete"):
        return root
    _check_sizes(d, n, have_ref, light)  # every file's header before anything is written
    staging = StagingDir(root)
    try:
        _import(d, n, staging.dir, mats, offs, have_ref, light, safe, albedo_eps)
    except BaseException:
        staging.abort()
        raise
    if root.is_dir():  # an incomplete earlier import (from before staging) is replaced whole
        shutil.rmtree(root, ignore_errors=True)
    return staging.commit()


def _check_sizes(d: Path, n: int, have_ref: bool, light: list[str]) -> None:
    """Every file of the layout is a readable EXR of frame 0's size (headers only)."""
    size = None
    for i in range(n):
        names = [*NAMES[:4], *light] + (["reference"] if have_ref else []) \
            + ([RADIANCE] if (d / f"{RADIANCE}{i}.exr").is_file() else [])
        for k in names:
            path = d / f"{k}{i}.exr"
            wh = exr_size(path)
            if size is None:
                size = wh
            elif wh != size:
                raise InputError(f"{path}: size {wh[0]}x{wh[1]}, expected {size[0]}x{size[1]} (as {d / 'color0.exr'})")


def _import(d: Path, n: int, root: Path, mats, offs, have_ref: bool, light: list[str], safe: str,
            albedo_eps: float) -> None:
    frames = []
    size = None
    bad: dict[str, int] = {}
    for i in range(n):
        bufs = {k: read_rgb(d / f"{k}{i}.exr") for k in NAMES[:4]}
        for k, c in nonfinite_counts(bufs).items():
            bad[k] = bad.get(k, 0) + c
        h, w = bufs["color"].shape[:2]
        if size is None:
            size = (w, h)
        for k, v in bufs.items():
            if v.shape[:2] != (size[1], size[0]):
                raise InputError(f"{d / f'{k}{i}.exr'}: size {v.shape[1]}x{v.shape[0]}, expected {size[0]}x{size[1]}")
        raw = d / f"{RADIANCE}{i}.exr"
        if raw.is_file():
            color = read_rgb(raw)
            if color.shape != bufs["color"].shape:
                raise InputError(f"{raw}: size {color.shape[1]}x{color.shape[0]}, expected {size[0]}x{size[1]}")
        else:
            color = remodulate(bufs["color"], bufs["albedo"], albedo_eps)
        w2c, jit = from_bmfr(mats[i], offs[i])
        pos = bufs["world_position"].astype(np.float64)
        hit = np.any(bufs["shading_normal"] != 0, axis=-1)
        depth = np.where(hit, pos @ w2c[3, :3] + w2c[3, 3], 0.0).astype(np.float32)
        extra = {k: read_rgb(d / f"{k}{i}.exr") for k in light}
        for k, v in extra.items():
            if v.shape != color.shape:
                raise InputError(f"{d / f'{k}{i}.exr'}: size {v.shape[1]}x{v.shape[0]}, expected {size[0]}x{size[1]}")
        write_frame_exr(frame_path(root, i), color=color, albedo=bufs["albedo"], normal=bufs["shading_normal"],
                        position=bufs["world_position"], depth=depth, **extra)
        if have_ref:
            write_rgb(reference_path(root, i), read_rgb(d / f"reference{i}.exr"))
        frames.append({"index": i, "world_to_clip": w2c.tolist(), "camera_position": camera_position(w2c).tolist(),
                       "jitter": jit.tolist()})
    write_manifest(root, {
        "format_version": FORMAT_VERSION, "complete": True,
        "scene": {"name": f"bmfr-{safe}", "kind": "bmfr-import", "source": str(d.resolve())},
        "resolution": list(size), "frame_count": n, "has_reference": have_ref, "channels": light,
        "spp": {"frame": None, "reference": None},
        "depth": "recomputed as clip.w of world_position (the layout has no depth)",
        "color": f"color{{N}}.exr (demodulated) times the albedo term with eps {albedo_eps}, "
                 f"or {RADIANCE}{{N}}.exr where present",
        "nonfinite_inputs": bad,
        "frames": frames,
    })
