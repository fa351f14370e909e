"""The renderer's entry points for the rest of denoisebench."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

import platformdirs
from denoisebench import source_checkout
from denoisebench.scenes.builtin import SCENES
from denoisebench.scenes.classic import (
    CLASSIC,
    missing_assets,  # noqa: F401  (the harness asks the renderer's API)
)
from denoisebench.scenes.classic import scene_dir as find

from . import presets
from .distributed import open_executor
from denoisebench.core.errors import InputError
from .render import render_sequence
from .scene_spec import resolve_scene
from .scenefile import load_spec
from .settings import Settings


def default_cache_dir() -> Path:
    """$DENOISEBENCH_CACHE; else `cache/` in the current folder when running from a checkout, else the
    user's cache folder (an installed copy should not scatter caches wherever it is run)."""
    env = os.environ.get("DENOISEBENCH_CACHE")
    if env:
        return Path(env)
    if source_checkout() is not None:
        return Path("cache")
    return Path(platformdirs.user_cache_dir("denoisebench"))


def scene_names() -> list[str]:
    """Procedural built-ins, then the classic glTF scenes (whose assets may be absent)."""
    return list(SCENES) + list(CLASSIC)


def default_scenes(preset: str | None = None, scene_dir=None) -> list[str]:
    """The procedural scenes listed for `preset` (None: for any preset), plus the classic scenes listed for
    it whose assets are found."""
    out = [n for n, s in SCENES.items() if (preset in s.presets if preset is not None else s.presets)]
    root = find(scene_dir) if preset is not None else None
    if root is not None:
        out += [n for n, c in CLASSIC.items() if preset in c.presets and (root / c.folder).is_dir()]
    return out


def scene_summaries() -> dict[str, str]:
    return {**{n: s.summary for n, s in SCENES.items()}, **{n: load_spec(c.spec).summary for n, c in CLASSIC.items()}}


def settings_for(preset: str = presets.DEFAULT, *, frames=None, size=None, spp_ref=None, seed=None,
                 integrator=None, max_depth=None, ref_ceiling=None):
    p = presets.get(preset)
    if isinstance(size, str):
        size = presets.parse_size(size, "--size")
    w, h = size if size is not None else (p.width, p.height)
    s = Settings(width=int(w), height=int(h), frames=int(frames if frames is not None else p.frames),
                 spp_ref=int(spp_ref if spp_ref is not None else p.spp_ref), seed=int(seed if seed is not None else 1))
    if integrator is not None:
        s.integrator = integrator
    if max_depth is not None:
        s.max_depth = int(max_depth)
    if ref_ceiling is not None:
        s.ref_ceiling = float(ref_ceiling)
    s.validate()
    return s


def ensure_sequence(scene: str, preset: str = presets.DEFAULT, *, cache_dir=None, frames=None, size=None,
                    spp_ref=None, seed=None, camera_path=None, progress=True, integrator=None,
                    max_depth=None, ref_ceiling=None, executor=None, scene_dir=None,
                    lock_timeout=None) -> Path:
    """Render whatever of the sequence is missing from the cache; return its directory.

    `scene` is a built-in name (scene_names()) or a path to a Mitsuba 3 XML file, a glTF 2.0 file
    (.gltf/.glb) or a scene spec (.toml); `scene_dir` is where the classic scenes are. `executor`
    (from executor()) renders the references on a Dask cluster; None renders them here. When another
    process is rendering the same sequence, this waits for it (at most `lock_timeout` seconds;
    None: as long as it takes) and returns the finished sequence.
    """
    s = settings_for(preset, frames=frames, size=size, spp_ref=spp_ref, seed=seed, integrator=integrator,
                     max_depth=max_depth, ref_ceiling=ref_ceiling)
    spec = resolve_scene(str(scene), camera_path, scene_dir)
    if integrator is None and spec.integrator is not None:
        s.integrator = spec.integrator
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{cache}: cannot create cache directory ({e.strerror})") from None
    return render_sequence(spec, s, cache, progress=progress, executor=executor, lock_timeout=lock_timeout)


def check_executor(workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0) -> None:
    """Raise InputError for executor arguments that cannot work (nothing is started)."""
    open_executor(workers, scheduler, timeout)  # lazy: validates only


@contextlib.contextmanager
def executor(workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0):
    """A Dask executor for references (LocalCluster of `workers`, or the cluster at `scheduler`), or None."""
    ex = open_executor(workers, scheduler, timeout)
    try:
        yield ex
    finally:
        if ex is not None:
            ex.close()
