"""The reference-side work of the metrics, done once per scene and frame for every method.

Every method of a scene is scored against the same references and warped with the same
geometry, so the reference's display encoding, its noise map (from the halves), the temporal
warp's taps and the warped reference difference are the same for all of them. `Shared` keeps
them in a scratch folder (one folder of raw .npy files per frame and kind, renamed into place whole,
so worker processes may share it too; they are read back memory-mapped, which costs no copy); the first method to reach a frame computes it, the others load it. Without a
folder (`Shared(None)`) everything is computed in place, as before.

The cached values are the very arrays the metrics would compute, so sharing changes no number
(tests/test_metrics_shared.py compares both paths).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import os
import shutil
import tempfile

import numpy as np


class Shared:
    """A memo of per-frame arrays, keyed by (kind, frame index), in `folder` (None: no memo).

    Picklable (a path), so a worker process's copy reads and writes the same entries.
    """

    def __init__(self, folder: str | Path | None):
        self.folder = None if folder is None else Path(folder)
        self.hits = 0
        self.misses = 0

    def _path(self, kind: str, index: int) -> Path:
        assert self.folder is not None
        return self.folder / f"{kind}-{int(index):05d}"

    def has(self, kind: str, index: int) -> bool:
        return self.folder is not None and self._path(kind, index).is_dir()

    def get(self, kind: str, index: int, compute: Callable[[], dict]) -> dict:
        """The arrays of `kind` for frame `index`: loaded when another method stored them, else
        compute() (a dict of arrays and scalars; None values are kept as None) and stored."""
        if self.folder is None:
            return compute()
        path = self._path(kind, index)
        if path.is_dir():
            try:
                # Copy-on-write maps: a reader that changes an array changes only its own pages.
                out = {f.stem: np.load(f, mmap_mode="c") for f in path.iterdir() if f.suffix == ".npy"}
                self.hits += 1
                return _unpack(out)
            except (OSError, ValueError):
                shutil.rmtree(path, ignore_errors=True)  # a damaged scratch entry is recomputed
        value = compute()
        self.misses += 1
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}-", dir=self.folder))
        for k, v in _pack(value).items():  # no fsync: scratch, rebuilt when lost
            np.save(tmp / f"{k}.npy", v)
        try:
            os.rename(tmp, path)  # whole or not at all
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)  # another process stored the same values first
        return value


_NONE = "__none__"


def _pack(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if v is None:
            out[_NONE + k] = np.zeros(1)  # a memory map cannot be empty
        else:
            out[k] = np.asarray(v)
    return out


def _unpack(d: dict) -> dict:
    out: dict = {}
    for k, v in d.items():
        if k.startswith(_NONE):
            out[k[len(_NONE):]] = None
        elif v.ndim == 0:
            out[k] = v.item()
        else:
            out[k] = v
    return out
