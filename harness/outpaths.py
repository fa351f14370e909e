"""Output paths are checked before any work starts, so a long run never ends in a path error."""
from __future__ import annotations

import os
from pathlib import Path

from denoisebench.core.atomic import StagingDir

from denoisebench.core.errors import InputError


def check_out_dir(path, what: str, hint: str = "") -> Path:
    """Make sure `path` is, or can be created as, a writable directory (it is created)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{what} {path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise InputError(f"{what} {path} is not writable ({e.strerror or e}){hint}") from None
    return path


def check_out_file(path, what: str) -> Path:
    """Make sure the file `path` can be written later: its folder is writable and it is no directory."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{what} {path}: is a directory, expected a file name")
    check_out_dir(path.parent if str(path.parent) else Path("."), f"{what} {path}: folder")
    return path


def check_parent(final, hint: str = "") -> Path:
    """The folder a directory `final` will be moved into when complete: there, or creatable, and writable."""
    final = Path(final)
    parent = final.parent
    if parent.exists() and not parent.is_dir() or any(p.is_file() for p in parent.parents):
        raise InputError(f"output directory {final} is not writable (a file is in its path){hint}")
    return check_out_dir(parent, f"output directory {final}: its folder", hint)


class Staging(StagingDir):
    """`run`'s result built beside --out (renderer.atomic.StagingDir), its folder checked first."""

    def __init__(self, final: Path):
        check_parent(final, "; choose another with --out")
        super().__init__(final)
