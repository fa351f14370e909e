"""Reuse of a method's complete outputs and metrics when nothing that changes them has changed.

A run of one method on one sequence is stored under CACHE/runs/<key>/ after it
succeeds. The key hashes everything that changes its pixels, numbers or timings:
the sequence's manifest and frame files (size and mtime), the method's class and
resolved parameters, the source of every project module that writes a stored run
(`code_modules`: the import closure of harness/methods.py and of the method's own
module, plugins included, lazy imports counted) with the OpenCL kernels, the
OpenCL device and driver, the display transform,
the warm-up and the versions of every dependency that can change a number
(DEPENDENCIES). A later run with the same key links those files into its result
instead of recomputing; results.json records that the run was reused and when it
was measured. `denoisebench run --no-reuse` always recomputes.
"""
from __future__ import annotations

import ast
import hashlib
import inspect
import json
import os
import shutil
import tempfile
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from importlib.util import find_spec
from pathlib import Path

from denoisebench.core.sequence import MANIFEST, frame_path, reference_path
from denoisebench.renderer.api import default_cache_dir

REPO = Path(__file__).resolve().parents[1]
VERSION = 2
KINDS = ("exr", "png", "flip", "relmse")
# Every installed distribution whose version can change an output pixel, a metric or a timing.
DEPENDENCIES = ("numpy", "scipy", "scikit-image", "colour-science", "numba", "llvmlite", "OpenImageIO", "mitsuba",
                "drjit", "pyopencl", "pocl-binary-distribution", "jinja2")
PACKAGE = "denoisebench"
RUN_ROOTS = ("denoisebench.harness.methods",)
"""Where a stored run's files are written; everything they import is hashed (`code_modules`)."""
PREVIEW_ROOTS = ("denoisebench.harness.previews",)
KERNELS = REPO / "denoisers" / "kernels"


def cache_dir(cfg) -> Path:
    """The cache a run's stored runs (and sequences) live in: --cache, else the renderer's default."""
    return Path(cfg.cache) if cfg.cache is not None else Path(default_cache_dir())


def dependency_versions() -> dict:
    out = {}
    for d in DEPENDENCIES:
        try:
            out[d] = version(d)
        except PackageNotFoundError:
            out[d] = None
    return out


def _hash_tree(h, root: Path, patterns=("*.py", "*.cl", "*.h")) -> None:
    files = sorted({p for pat in patterns for p in root.rglob(pat) if "__pycache__" not in p.parts})
    for p in files:
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())


def _imports(tree: ast.AST, module: str, is_package: bool) -> set:
    """The absolute names every import statement of a module's source names, at any depth
    (so imports inside functions count); `from X import Y` also names X.Y, which may be a module."""
    package = module if is_package else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                if not package:
                    continue  # a relative import in a top-level module fails anyway
                parts = package.split(".")
                parts = parts[:len(parts) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


@lru_cache(maxsize=None)
def _source(name: str) -> tuple[Path, bool] | None:
    try:
        spec = find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin), spec.submodule_search_locations is not None


def code_modules(roots) -> dict:
    """{module name: source path} of the roots and of every project module they import, transitively.

    Read from the source rather than sys.modules, so the set does not depend on what
    this process happened to import before; a root outside the project (a plugin) is
    included with what it imports from the project."""
    seen: dict = {}
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        src = _source(name)
        if src is None:
            continue
        path, is_package = src
        seen[name] = path
        parents = name.split(".")
        for i in range(1, len(parents)):  # importing a.b.c runs a/__init__ and a/b/__init__
            todo.append(".".join(parents[:i]))
        st = path.stat()
        todo.extend(_project_imports(path, st.st_mtime_ns, st.st_size, name, is_package))
    return seen


@lru_cache(maxsize=None)
def _project_imports(path: Path, mtime_ns: int, size: int, name: str, is_package: bool) -> tuple:
    """The project modules one source file imports; parsed once per version of the file (a run asks
    for every method's key, and parsing the closure each time was most of a warm run)."""
    tree = ast.parse(path.read_bytes(), filename=str(path))
    return tuple(n for n in _imports(tree, name, is_package) if n == PACKAGE or n.startswith(PACKAGE + "."))


def _hash_modules(h, modules: dict) -> None:
    for name in sorted(modules):
        h.update(name.encode())
        h.update(modules[name].read_bytes())


def code_hash(cls) -> str:
    h = hashlib.sha256()
    _hash_modules(h, code_modules((*RUN_ROOTS, cls.__module__)))
    _hash_tree(h, KERNELS, ("*.cl", "*.h"))
    try:
        src = inspect.getsourcefile(cls)
    except TypeError:
        src = None
    if src and Path(src).is_file():  # a class defined in __main__ or a notebook has no importable module
        h.update(Path(src).read_bytes())
    return h.hexdigest()


def sequence_hash(seq) -> str:
    h = hashlib.sha256((seq.root / MANIFEST).read_bytes())
    for i in range(len(seq)):
        for p in (frame_path(seq.root, i), reference_path(seq.root, i)):
            st = p.stat()
            h.update(f"{i}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()


def run_key(seq, name: str, cls, params: dict, device: dict, display: dict, warmup: int,
            extra: dict | None = None) -> str:
    """extra: anything else the stored metrics depend on (e.g. the block grid of `blockiness`)."""
    doc = {
        "version": VERSION,
        "sequence": sequence_hash(seq),
        "method": name,
        "class": f"{cls.__module__}.{cls.__qualname__}",
        "params": params,
        "code": code_hash(cls),
        "device": device,
        "display": display,
        "warmup": warmup,
        **({"extra": extra} if extra else {}),
        "versions": dependency_versions(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:24]


def _link_tree(src: Path, dst: Path) -> None:
    """Hard-link every file of src into dst (copy where links are impossible)."""
    for root, _, files in os.walk(src):
        r = Path(root)
        d = dst / r.relative_to(src)
        d.mkdir(parents=True, exist_ok=True)
        for f in files:
            if f.startswith("."):
                continue
            target = d / f
            target.unlink(missing_ok=True)
            try:
                os.link(r / f, target)
            except OSError:
                shutil.copy2(r / f, target)


def preview_key(seq, display: dict) -> str:
    """Key of a sequence's input and reference previews."""
    h = hashlib.sha256(sequence_hash(seq).encode())
    h.update(json.dumps(display, sort_keys=True).encode())
    h.update(json.dumps(dependency_versions(), sort_keys=True).encode())
    _hash_modules(h, code_modules(PREVIEW_ROOTS))
    return "previews-" + h.hexdigest()[:24]


def load(cache: Path, key: str, dest: Path, kinds=KINDS) -> dict | None:
    """Link a stored run into `dest`; returns its record, or None when there is none."""
    entry = Path(cache) / "runs" / key
    meta = entry / "run.json"
    if not meta.is_file():
        return None
    try:
        rec = json.loads(meta.read_text())
    except (OSError, ValueError):
        return None
    for k in kinds:
        if (entry / k).is_dir():
            _link_tree(entry / k, dest / k)
    return rec


def store(cache: Path, key: str, src: Path, record: dict, kinds=KINDS) -> None:
    """Store a successful run (its files are hard-linked, so this costs no copy). Best effort."""
    runs = Path(cache) / "runs"
    entry = runs / key
    try:
        runs.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=runs))
        for k in kinds:
            if (src / k).is_dir():
                _link_tree(src / k, tmp / k)
        (tmp / "run.json").write_text(json.dumps(record, default=str))
        if entry.exists():
            shutil.rmtree(entry, ignore_errors=True)
        os.replace(tmp, entry)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True) if "tmp" in locals() else None
