"""A folder of named arrays as raw .npy files: stored whole (written beside it, then renamed into
place) and read back memory-mapped, so readers in other processes share the pages and copy nothing.
The scratch stores of run use it: decoded frames (core/sequence.py) and the shared reference side
of the metrics (metrics/shared.py)."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np


def load_arrays(folder: Path) -> dict[str, np.ndarray] | None:
    """The arrays stored in `folder`, memory-mapped copy-on-write (a reader that changes one changes
    only its own pages); None when there are none, or when they are damaged (then removed, so that
    they can be stored again)."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    try:
        return {f.stem: np.load(f, mmap_mode="c") for f in folder.iterdir() if f.suffix == ".npy"}
    except (OSError, ValueError):
        shutil.rmtree(folder, ignore_errors=True)
        return None


def store_arrays(folder: Path, arrays: dict[str, np.ndarray]) -> None:
    """Store `arrays` as `folder`, whole or not at all (no fsync: scratch, rebuilt when lost). When
    another process stored the folder first, its copy is kept. OSError (no room) propagates."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    try:
        for k, v in arrays.items():
            np.save(tmp / f"{k}.npy", v)
        os.rename(tmp, folder)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not folder.is_dir():
            raise
