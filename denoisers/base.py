"""The Denoiser interface every method implements, and its parameter description."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any, ClassVar, cast

import numpy as np

from .cl import FrameTiming, Runtime
from denoisebench.core.errors import InputError


FLOAT32_MAX = 3.4028234663852886e38  # every float parameter reaches a kernel as a float32


@dataclass(frozen=True)
class Param:
    """One documented parameter: its default, type, bounds and where the default comes from.

    tuned_on: the scenes the default was chosen on, when it was tuned rather than published
    (reports mark such parameters and name the tuning set; it must be disjoint from the
    default benchmark scenes).
    """

    name: str
    default: Any
    doc: str
    source: str = ""
    choices: tuple | None = None
    minimum: float | None = None
    maximum: float | None = None
    tuned_on: tuple[str, ...] = ()

    @property
    def kind(self) -> type:
        return type(self.default)

    def parse(self, text: str) -> Any:
        """Parse a `--param` value from the command line."""
        k = self.kind
        try:
            if k is bool:
                t = text.strip().lower()
                if t in ("1", "true", "yes", "on"):
                    return True
                if t in ("0", "false", "no", "off"):
                    return False
                raise ValueError(text)
            if k is tuple:
                return tuple(s.strip() for s in text.split(",") if s.strip())
            return k(text)
        except ValueError:
            raise InputError(f"parameter {self.name}: cannot read {text!r} as {k.__name__}") from None

    def validate(self, value: Any, owner: str) -> Any:
        k = self.kind
        if k is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if k is tuple and isinstance(value, (list, str)):
            value = tuple(value.split(",")) if isinstance(value, str) else tuple(value)
        if not isinstance(value, k) or (k is int and isinstance(value, bool)):
            raise InputError(f"{owner}.{self.name}: expected {k.__name__}, got {value!r}")
        value = cast(Any, value)  # of type `kind` now, which a type checker cannot follow through `k`
        if isinstance(value, float) and not math.isfinite(value):
            # NaN passes every bounds check (all comparisons are false); infinity is no parameter value either.
            raise InputError(f"{owner}.{self.name}: expected a finite number, got {value!r}")
        if isinstance(value, float) and abs(value) > FLOAT32_MAX:
            raise InputError(f"{owner}.{self.name}: {value!r} does not fit the kernels' float32 (|x| <= 3.4e38)")
        if k is tuple and self.choices is not None and not value:
            raise InputError(f"{owner}.{self.name}: needs at least one of {', '.join(map(str, self.choices))}")
        if self.choices is not None:
            items = value if k is tuple else (value,)
            bad = [v for v in items if v not in self.choices]
            if bad:
                raise InputError(f"{owner}.{self.name}: {bad[0]!r} is not one of {', '.join(map(str, self.choices))}")
        if self.minimum is not None and value < self.minimum:
            raise InputError(f"{owner}.{self.name}: {value} is below the minimum {self.minimum}")
        if self.maximum is not None and value > self.maximum:
            raise InputError(f"{owner}.{self.name}: {value} is above the maximum {self.maximum}")
        return value

    def describe(self) -> dict:
        d = {"name": self.name, "default": _jsonable(self.default), "type": self.kind.__name__, "doc": self.doc}
        if self.source:
            d["source"] = self.source
        if self.choices is not None:
            d["choices"] = list(self.choices)
        if self.minimum is not None:
            d["minimum"] = self.minimum
        if self.maximum is not None:
            d["maximum"] = self.maximum
        if self.tuned_on:
            d["tuned_on"] = list(self.tuned_on)
        return d


def with_defaults(params: tuple[Param, ...], **defaults) -> tuple[Param, ...]:
    """A copy of `params` with some defaults changed (for named presets)."""
    names = {p.name for p in params}
    unknown = set(defaults) - names
    if unknown:
        raise KeyError(f"unknown parameters {sorted(unknown)}")
    return tuple(replace(p, default=defaults[p.name]) if p.name in defaults else p for p in params)


def lacks_message(name: str, missing, what: str = "the sequence") -> str:
    """One line: 'svgf needs direct, indirect; the sequence lacks them'."""
    missing = list(missing)
    return f"{name} needs {', '.join(missing)}; {what} lacks {'it' if len(missing) == 1 else 'them'}"


def _jsonable(v):
    return list(v) if isinstance(v, tuple) else v


def _text(v) -> str:
    """A parameter value as `--param` takes it."""
    return str(v).lower() if isinstance(v, bool) else ",".join(v) if isinstance(v, tuple) else str(v)


TIMED_ON = ("device", "host")


class Denoiser:
    """A denoiser on one OpenCL runtime at one resolution.

    Subclasses set `name`, `summary` and `params`, and implement
    `_process(frame)`, returning linear HDR RGB as (H, W, 3) float32. Every
    kernel launch goes through `self.rt.launch(stage, ...)` so that per-stage
    device time is measured the same way for every method; the stage names are
    those of the launches, never declared.

    A method that reads optional frame channels (docs/FORMAT.md: emission,
    direct, indirect, motion) lists them in `inputs`, or overrides `needs()`
    when they depend on its parameters; the harness then reports "needs X,
    the sequence lacks it" before running it on a sequence without them.

    A method that is not OpenCL (a library such as OIDN) sets `timed_on = "host"`:
    its `_process` is then timed with the host's monotonic clock as its one stage,
    and reports mark its times as host-timed, since they are not comparable to
    OpenCL profiling events. `traits` are words the reports print beside the
    method (e.g. "offline", "single-frame"). `unavailable()` returns why the method
    cannot run here (a missing optional extra, with the install hint), or None.
    A method that works on blocks returns its grid from `block_grid()`: its own
    blockiness is measured across that grid's lines, and other methods' on the grid
    the run names (`run --block-grid`).
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    citation: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()
    host_stage: ClassVar[str] = "host"  # the one stage of a host-timed method
    inputs: ClassVar[tuple[str, ...]] = ()
    lacks_hint: ClassVar[str] = ""  # appended to the "needs X" line, e.g. the parameter that avoids X
    timed_on: ClassVar[str] = "device"
    traits: ClassVar[tuple[str, ...]] = ()
    # (parameter, value) pairs, tried in order, that make the method read fewer optional channels.
    fallbacks: ClassVar[tuple[tuple[str, Any], ...]] = ()
    # A baseline (the input, temporal reuse alone) is shown beside the methods but never "best" on
    # Time or Blockiness, where doing nothing wins.
    baseline: ClassVar[bool] = False
    # What the method's paper reports of its device time over another method's:
    # {other registry name: (self / other, a note saying where it was measured)}; quoted beside the measured ratio.
    published_ratios: ClassVar[dict[str, tuple[float, str]]] = {}

    def __init__(self, runtime: Runtime, width: int, height: int, **params):
        if width < 1 or height < 1:
            raise InputError(f"{self.name}: impossible resolution {width}x{height}")
        self.rt = runtime
        self.width = int(width)
        self.height = int(height)
        self.values = self.resolve(params)
        self.p = SimpleNamespace(**self.values)
        self._timing: FrameTiming | None = None
        self._state: list = []
        self.frame_index = 0  # frames processed since the last reset

    def keep(self, *objects):
        """Register frame state (objects with reset() and end_frame(): a Temporal, a History, ...).

        The base resets it on reset() and ends the frame on it after every process(), so no
        method swaps or resets its own buffers. Returns the (first) object."""
        self._state.extend(objects)
        return objects[0]

    @classmethod
    def resolve(cls, params: dict) -> dict:
        known = {p.name: p for p in cls.params}
        unknown = [k for k in params if k not in known]
        if unknown:
            valid = ", ".join(known) or "(none)"
            raise InputError(f"{cls.name}: unknown parameter {unknown[0]!r}; valid: {valid}")
        out = {}
        for p in cls.params:
            out[p.name] = p.validate(params.get(p.name, p.default), cls.name)
        return out

    @classmethod
    def needs(cls, values: dict) -> tuple[str, ...]:
        """Optional frame channels read with these (resolved) parameter values."""
        return tuple(cls.inputs)

    @classmethod
    def lacks(cls, params: dict, channels) -> str | None:
        """One line naming what this method needs with `params` that a sequence with `channels` lacks."""
        have = set(channels)
        missing = [c for c in cls.needs(cls.resolve(params)) if c not in have]
        return lacks_message(cls.name, missing) + cls.lacks_hint if missing else None

    @classmethod
    def adapt(cls, params: dict, channels, fixed=()) -> tuple[dict, list[str]]:
        """`params` with the `fallbacks` a sequence with `channels` calls for, and one line per fallback.

        Only parameters not in `fixed` (those the user set) fall back, so a default method runs on
        every valid sequence while an explicit request that cannot be met is still reported by lacks().
        """
        have, values, notes = set(channels), dict(params), []
        for name, value in cls.fallbacks:
            resolved = cls.resolve(values)
            missing = [c for c in cls.needs(resolved) if c not in have]
            if not missing:
                break
            if name in fixed or resolved[name] == value:
                continue
            values[name] = value
            still = set(cls.needs(cls.resolve(values)))
            dropped = [c for c in missing if c not in still] or missing
            notes.append(f"{name}={_text(value)}: the sequence lacks {', '.join(dropped)}")
        return values, notes

    @classmethod
    def published_ratio(cls, other: str) -> dict | None:
        """{"ratio", "note"} of `published_ratios` for `other`, or None."""
        if other not in cls.published_ratios:
            return None
        r, note = cls.published_ratios[other]
        return {"ratio": float(r), "note": str(note)}

    @classmethod
    def block_grid(cls, values: dict, width: int, height: int):
        """The block grid the output is built on with these (resolved) parameters, or None.

        The object has `bs` (block edge), `origin(frame)` (top-left pixel of block 0)
        and `describe()` (a JSON-able record); see bmfr.BlockGrid."""
        return None

    @classmethod
    def unavailable(cls) -> str | None:
        """Why this method cannot run on this installation, or None when it can."""
        return None

    @classmethod
    def describe(cls) -> dict:
        if cls.timed_on not in TIMED_ON:
            raise InputError(f"{cls.name}: timed_on must be one of {', '.join(TIMED_ON)}, got {cls.timed_on!r}")
        return {
            "name": cls.name,
            "summary": cls.summary,
            "citation": cls.citation,
            "inputs": list(cls.inputs),
            "params": [p.describe() for p in cls.params],
            "timed_on": cls.timed_on,
            "traits": list(cls.traits),
            "baseline": bool(cls.baseline),
            # What reports print beside the method, e.g. "offline, single-frame, host-timed".
            "marks": list(cls.traits) + (["host-timed"] if cls.timed_on == "host" else []),
        }

    def reset(self) -> None:
        """Forget all temporal history (a new sequence or a camera cut)."""
        for s in self._state:
            s.reset()
        self.frame_index = 0

    def end_frame(self) -> None:
        """This frame's state becomes the previous frame's (process() calls it)."""
        for s in self._state:
            s.end_frame()
        self.frame_index += 1

    def process(self, frame) -> np.ndarray:
        missing = [c for c in self.needs(self.values) if getattr(frame, c, None) is None]
        if missing:
            raise InputError(lacks_message(self.name, missing, "the frame"))
        if self.timed_on == "host":
            t0 = time.perf_counter()
            out = self._process(frame)
            ms = (time.perf_counter() - t0) * 1e3
            self._timing = FrameTiming(stages={self.host_stage: ms}, host_ms=ms)
            self.end_frame()
            return out
        self.rt.begin_frame()
        out = self._process(frame)
        self._timing = self.rt.end_frame()
        self.end_frame()
        return out

    def _process(self, frame) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def last_timing(self) -> FrameTiming | None:
        """Per-stage timings of the last processed frame."""
        return self._timing
