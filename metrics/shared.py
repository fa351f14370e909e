"""The reference-side work of the metrics, done once per scene and frame for every method.

Every method of a scene is scored against the same references and warped with the same
geometry, so the reference's display encoding, its noise map (from the halves), the temporal
warp's taps and the warped reference difference are the same for all of them. `Shared` keeps
them in a scratch folder (one core.arrays folder per frame and kind, so worker processes may share
it too); the first method to reach a frame computes it, the others load it. Without a
folder (`Shared(None)`) everything is computed in place, as before.

The cached values are the very arrays the metrics would compute, so sharing changes no number
(tests/test_metrics_shared.py compares both paths).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from denoisebench.core.arrays import load_arrays, store_arrays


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
        stored = load_arrays(path)  # a damaged entry is removed and recomputed
        if stored is not None:
            self.hits += 1
            return _unpack(stored)
        value = compute()
        self.misses += 1
        store_arrays(path, _pack(value))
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
