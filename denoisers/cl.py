"""OpenCL runtime shared by every denoiser: device choice, program cache, profiled launches.

Timing: every kernel launch and copy records a profiling event under a stage
name; `end_frame()` sums each stage's event durations (device time) and also
reports host wall time, so all denoisers are timed the same way. Each launch
also counts the bytes of its buffer arguments, read (`const` pointers) and
written (the others), each distinct buffer once at its full size: the traffic
that bench's roofline divides by the stage's time.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from denoisebench.core.conventions import RADIANCE_MAX
from denoisebench.core.errors import InputError

KERNEL_DIR = Path(__file__).parent / "kernels"
DEVICE_ENV = "DENOISEBENCH_DEVICE"
INSTALL_HINT = "pip install 'denoisebench[pocl]' (the CPU platform) or install your GPU vendor's OpenCL driver"


class NoOpenCL(InputError):
    pass


class KernelBuildError(RuntimeError):
    pass


class KernelArgError(TypeError):
    """A launch that names an argument the kernel lacks, or leaves a scalar argument out."""


SCALARS = {"int": np.int32, "uint": np.uint32, "float": np.float32, "long": np.int64, "ulong": np.uint64,
           "short": np.int16, "ushort": np.uint16, "char": np.int8, "uchar": np.uint8}
"""The OpenCL scalar argument types, as NumPy types (launch converts Python numbers to them)."""


def _platforms():
    try:
        import pyopencl as cl
    except ImportError as e:  # pragma: no cover - dependency missing
        raise NoOpenCL(f"pyopencl is not importable ({e}); {INSTALL_HINT}") from None
    try:
        plats = cl.get_platforms()
    except cl.Error:
        plats = []
    if not plats:
        raise NoOpenCL(f"no OpenCL platform found; {INSTALL_HINT}")
    return plats


def list_devices() -> list[tuple[str, object]]:
    """All devices as (id, device); the id is 'platform:device' by index."""
    out = []
    for pi, p in enumerate(_platforms()):
        try:
            devs = p.get_devices()
        except Exception:
            devs = []
        for di, d in enumerate(devs):
            out.append((f"{pi}:{di}", d))
    if not out:
        raise NoOpenCL(f"OpenCL platforms exist but expose no device; {INSTALL_HINT}")
    return out


def select_device(spec: str | None = None):
    """Pick a device: `spec` or $DENOISEBENCH_DEVICE, else the first GPU, else the first CPU.

    spec is 'gpu', 'cpu', a 'platform:device' index pair, or a substring of the
    device or platform name (case-insensitive).
    """
    import pyopencl as cl

    spec = spec or os.environ.get(DEVICE_ENV) or None
    devs = list_devices()
    if spec is None:
        for kind in (cl.device_type.GPU, cl.device_type.CPU):
            for _, d in devs:
                if d.type & kind:
                    return d
        return devs[0][1]
    s = spec.strip().lower()
    if s in ("gpu", "cpu"):
        kind = cl.device_type.GPU if s == "gpu" else cl.device_type.CPU
        for _, d in devs:
            if d.type & kind:
                return d
    for ident, d in devs:
        if s == ident or s in d.name.lower() or s in d.platform.name.lower():
            return d
    valid = ", ".join(f"{i} ({d.name.strip()})" for i, d in devs)
    raise InputError(f"unknown OpenCL device {spec!r}; valid: gpu, cpu, {valid}")


@dataclass
class FrameTiming:
    """One frame's timings in milliseconds."""

    stages: dict[str, float] = field(default_factory=dict)  # device time per stage
    traffic: dict[str, list[int]] = field(default_factory=dict)  # [bytes read, bytes written] per stage
    upload_ms: float = 0.0
    download_ms: float = 0.0
    host_ms: float = 0.0

    @property
    def device_ms(self) -> float:
        return float(sum(self.stages.values()))

    def as_dict(self) -> dict:
        return {
            "stages": dict(self.stages),
            "traffic": {k: {"read": v[0], "write": v[1]} for k, v in self.traffic.items()},
            "device_ms": self.device_ms,
            "upload_ms": self.upload_ms,
            "download_ms": self.download_ms,
            "host_ms": self.host_ms,
        }


class Runtime:
    """A context and profiling queue on one device, with a per-context program cache."""

    def __init__(self, device=None):
        import pyopencl as cl

        self.cl = cl
        self.device = device if isinstance(device, cl.Device) else select_device(device)
        self.ctx = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.ctx, properties=cl.command_queue_properties.PROFILING_ENABLE)
        self._programs: dict = {}
        self._arg_kinds: dict = {}
        self._arg_specs: dict = {}
        self._dummy = None
        self._events: list[tuple[str, object, int, int]] = []
        self._t0 = None

    # ---- description -------------------------------------------------------------
    def describe(self) -> dict:
        d = self.device
        return {
            "device": d.name.strip(),
            "platform": d.platform.name.strip(),
            "platform_version": d.platform.version.strip(),
            "opencl_version": d.version.strip(),
            "driver_version": d.driver_version.strip(),
            "compute_units": int(d.max_compute_units),
            "type": self.cl.device_type.to_string(d.type),
        }

    @property
    def is_cpu(self) -> bool:
        return bool(self.device.type & self.cl.device_type.CPU)

    # ---- programs ----------------------------------------------------------------
    def program(self, name: str | Path, defines: dict | None = None, fast_math: bool = True):
        """Build kernels/<name>.cl (or the .cl file at a Path) with -D defines, cached per context.

        A Path lets an installed plugin ship its own kernels; its folder and
        kernels/ (for common.h) are both on the include path. fast_math adds
        -cl-fast-relaxed-math; kernels built with it must never see NaN/Inf,
        which is why inputs are sanitised first (stages.cl).
        """
        defines = {**BUILD_DEFINES, **(defines or {})}
        if os.environ.get("DENOISEBENCH_CL_PORTABLE") == "1":
            defines.setdefault("DB_PORTABLE", 1)  # the path every OpenCL 1.2 compiler takes
        key = (str(name), tuple(sorted(defines.items())), fast_math)
        prg = self._programs.get(key)
        if prg is not None:
            return prg
        path = Path(name) if isinstance(name, Path) else KERNEL_DIR / f"{name}.cl"
        try:
            src = path.read_text()
        except OSError as e:
            raise KernelBuildError(f"cannot read kernel source {path}: {e}") from None
        opts = build_flags(defines)
        if path.parent != KERNEL_DIR:
            opts += ["-I", str(path.parent)]
        opts += ["-I", str(KERNEL_DIR), "-cl-std=CL1.2", "-cl-kernel-arg-info"]
        if fast_math:
            opts.append("-cl-fast-relaxed-math")
        try:
            prg = self.cl.Program(self.ctx, src).build(options=opts)
        except self.cl.RuntimeError as e:
            raise KernelBuildError(f"{path.name}: OpenCL build failed with {' '.join(opts)}:\n{e}") from None
        self._programs[key] = prg
        return prg

    def kernel(self, name: str | Path, kernel_name: str, defines: dict | None = None, fast_math: bool = True):
        key = ("k", str(name), kernel_name, tuple(sorted((defines or {}).items())), fast_math)
        k = self._programs.get(key)
        if k is None:
            k = getattr(self.program(name, defines, fast_math), kernel_name)
            self._programs[key] = k
        return k

    # ---- memory ------------------------------------------------------------------
    def buffer(self, nbytes: int):
        return self.cl.Buffer(self.ctx, self.cl.mem_flags.READ_WRITE, max(int(nbytes), 4))

    def floats(self, n: int):
        return self.buffer(4 * int(n))

    def zeros(self, n: int, dtype=np.float32):
        buf = self.buffer(np.dtype(dtype).itemsize * int(n))
        self.fill(buf, 0, np.dtype(dtype).itemsize * int(n))
        return buf

    def fill(self, buf, value, nbytes: int):
        ev = self.cl.enqueue_fill_buffer(self.queue, buf, np.float32(value), 0, int(nbytes))
        self._events.append(("fill", ev, 0, int(nbytes)))
        return ev

    def host_buffer(self, array: np.ndarray):
        """A read-only buffer over the host array itself (no copy on CPU devices); keep both until
        the kernels that read it have run."""
        mf = self.cl.mem_flags
        return self.cl.Buffer(self.ctx, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=np.ascontiguousarray(array))

    def upload(self, buf, array: np.ndarray, stage: str = "upload"):
        a = np.ascontiguousarray(array)
        ev = self.cl.enqueue_copy(self.queue, buf, a, is_blocking=False)
        self._events.append((stage, ev, a.nbytes, a.nbytes))
        return ev

    def download(self, buf, array: np.ndarray, stage: str = "download"):
        ev = self.cl.enqueue_copy(self.queue, array, buf, is_blocking=True)
        self._events.append((stage, ev, array.nbytes, array.nbytes))
        return array

    def copy(self, dst, src, nbytes: int, stage: str):
        ev = self.cl.enqueue_copy(self.queue, dst, src, byte_count=int(nbytes))
        self._events.append((stage, ev, int(nbytes), int(nbytes)))
        return ev

    # ---- launches ----------------------------------------------------------------
    def launch(self, stage: str, kernel, global_size, local_size, **args):
        """Launch `kernel` with its arguments bound by name, and charge its device time to `stage`.

        The names are the kernel's own parameter names (OpenCL's argument info; programs are built
        with -cl-kernel-arg-info), so no positional list has to match the .cl signature by hand. A
        buffer argument left out is bound to a 4-byte dummy (what a variant that does not touch it
        is given); a scalar left out, or a name the kernel lacks, is a KernelArgError. Python numbers
        become the scalar's OpenCL type."""
        return self._enqueue(stage, kernel, global_size, local_size, self.bind(kernel, **args))

    def bind(self, kernel, **args) -> list:
        """The positional argument list of `kernel` for these named arguments (see launch())."""
        spec = self.arg_spec(kernel)
        unknown = sorted(set(args) - {name for name, _, _ in spec})
        if unknown:
            raise KernelArgError(f"{kernel.function_name}: no argument {', '.join(unknown)}; it takes "
                                 f"{', '.join(name for name, _, _ in spec)}")
        values = []
        for name, pointer, scalar in spec:
            if name in args:
                v = args[name]
                values.append(v if pointer else scalar(v))
            elif pointer:
                values.append(self.dummy)
            else:
                raise KernelArgError(f"{kernel.function_name}: scalar argument {name!r} not given")
        return values

    def arg_spec(self, kernel) -> list[tuple[str, bool, Any]]:
        """(name, is a buffer, NumPy scalar type or None) of each argument of `kernel`, in order."""
        key = kernel.int_ptr
        spec = self._arg_specs.get(key)
        if spec is None:
            cl, info = self.cl, self.cl.kernel_arg_info
            spec, consts = [], []
            for i in range(kernel.num_args):
                name = kernel.get_arg_info(i, info.NAME)
                addr = kernel.get_arg_info(i, info.ADDRESS_QUALIFIER)
                tname = kernel.get_arg_info(i, info.TYPE_NAME).strip()
                pointer = addr != cl.kernel_arg_address_qualifier.PRIVATE or tname.endswith("*")
                scalar = None if pointer else SCALARS.get(tname)
                if not pointer and scalar is None:
                    raise KernelArgError(f"{kernel.function_name}: argument {name} has type {tname}, which launch "
                                         "does not bind")
                spec.append((name, pointer, scalar))
                consts.append(bool(kernel.get_arg_info(i, info.TYPE_QUALIFIER) & cl.kernel_arg_type_qualifier.CONST))
            self._arg_specs[key] = spec
            self._arg_kinds[key] = consts  # which arguments are const, for the traffic
        return spec

    @property
    def dummy(self):
        """The buffer every unused buffer argument is bound to."""
        if self._dummy is None:
            self._dummy = self.zeros(1)
        return self._dummy

    def _enqueue(self, stage: str, kernel, global_size, local_size, args):
        """Launch `kernel` with these positional arguments (launch binds them by name)."""
        kernel.set_args(*args)
        ev = self.cl.enqueue_nd_range_kernel(self.queue, kernel, tuple(global_size),
                                            None if local_size is None else tuple(local_size))
        self._events.append((stage, ev, *self._traffic(kernel, args)))
        return ev

    def _traffic(self, kernel, args) -> tuple[int, int]:
        """(bytes read, bytes written) of a launch: its distinct buffer arguments at full size."""
        cl = self.cl
        self.arg_spec(kernel)
        kinds = self._arg_kinds[kernel.int_ptr]
        size: dict[int, int] = {}
        const: dict[int, bool] = {}  # a buffer passed to any non-const argument is written
        for a, c in zip(args, kinds):
            if isinstance(a, cl.MemoryObjectHolder):
                size[a.int_ptr] = a.size
                const[a.int_ptr] = const.get(a.int_ptr, True) and c
        read = sum(v for p, v in size.items() if const[p])
        return read, sum(size.values()) - read

    # ---- frame timing ------------------------------------------------------------
    def begin_frame(self) -> None:
        self.queue.finish()
        self._events = []
        self._t0 = time.perf_counter()

    def end_frame(self) -> FrameTiming:
        self.queue.finish()
        host_ms = (time.perf_counter() - self._t0) * 1e3 if self._t0 is not None else 0.0
        t = FrameTiming(host_ms=host_ms)
        for stage, ev, read, write in self._events:
            ms = (ev.profile.end - ev.profile.start) * 1e-6
            if stage == "fill":
                continue  # history clears on reset, not per-frame work
            if stage == "upload":
                t.upload_ms += ms
            elif stage == "download":
                t.download_ms += ms
            else:
                t.stages[stage] = t.stages.get(stage, 0.0) + ms
            rw = t.traffic.setdefault(stage, [0, 0])
            rw[0] += read
            rw[1] += write
        self._events = []
        self._t0 = None
        return t


COPY_BYTES = 64 << 20
"""Bytes the roofline's copy kernel moves each way: well beyond the caches."""


class CopyProbe:
    """A plain device copy (kernels/copy.cl), the bandwidth reference of bench's roofline."""

    CHUNK = 16384  # floats per work-item

    def __init__(self, rt: Runtime, nbytes: int = COPY_BYTES):
        self.rt = rt
        self.n = max(1, int(nbytes) // (4 * self.CHUNK)) * self.CHUNK
        self.nbytes = 4 * self.n
        self.src = rt.zeros(self.n)
        self.dst = rt.zeros(self.n)
        self.k = rt.kernel("copy", "copy")

    def run(self) -> float:
        """One copy; returns its bandwidth in GB/s (bytes read + written over device time)."""
        cl = self.rt.cl
        self.k.set_args(*self.rt.bind(self.k, chunk=self.CHUNK, src=self.src, dst=self.dst))  # its own event
        ev = cl.enqueue_nd_range_kernel(self.rt.queue, self.k, (self.n // self.CHUNK,), None)
        ev.wait()
        return 2 * self.nbytes / (ev.profile.end - ev.profile.start)


BUILD_DEFINES = {"DB_RADIANCE_MAX": float(RADIANCE_MAX)}
"""What every program is built with: common.h's conventions, from their one home (core/conventions.py)."""


def build_flags(defines: dict) -> list[str]:
    """-D flags for these defines and BUILD_DEFINES, as the builds pass them."""
    return [f"-D{k}={_define(v)}" for k, v in sorted({**BUILD_DEFINES, **defines}.items())]


def _define(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(float(v)) + "f"
    return str(v)


def round_up(n: int, m: int) -> int:
    return (int(n) + m - 1) // m * m
