"""Denoisers are found through the `denoisebench.denoisers` entry-point group."""
from __future__ import annotations

from contextlib import contextmanager
from importlib.metadata import entry_points

from denoisebench.core.errors import InputError

GROUP = "denoisebench.denoisers"
_extra: dict[str, type] = {}


def register(name: str, cls: type) -> None:
    """Register a denoiser class in this process (tests, notebooks)."""
    _extra[name] = cls


def unregister(name: str) -> None:
    _extra.pop(name, None)


@contextmanager
def registered(classes: dict[str, type]):
    """Register `classes` (name -> denoiser class) for the length of a block, e.g. a test fixture."""
    for name, cls in classes.items():
        register(name, cls)
    try:
        yield
    finally:
        for name in classes:
            unregister(name)


def names() -> list[str]:
    eps = {ep.name for ep in entry_points(group=GROUP)}
    return sorted(eps | set(_extra))


def get(name: str) -> type:
    if name in _extra:
        return _extra[name]
    for ep in entry_points(group=GROUP):
        if ep.name == name:
            try:
                return ep.load()
            except Exception as e:
                raise InputError(f"denoiser {name!r} failed to load from {ep.value}: {e}") from None
    raise InputError(f"unknown denoiser {name!r}; valid: {', '.join(names())}")


def available() -> dict[str, type | Exception]:
    """Every registered name mapped to its class, or to the error that stopped it loading."""
    out: dict[str, type | Exception] = {}
    for n in names():
        try:
            out[n] = get(n)
        except InputError as e:
            out[n] = e
    return out


def published_ratio(a: str, b: str) -> dict | None:
    """{"ratio", "note"}: what method `a` declares its paper published about its device time over
    `b`'s (`Denoiser.published_ratios`), or None (also when `a` does not load)."""
    try:
        cls = get(a)
    except InputError:
        return None
    getter = getattr(cls, "published_ratio", None)
    return getter(b) if getter is not None else None
