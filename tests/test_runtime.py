"""OpenCL runtime: device choice, the no-platform message, program cache, build errors, timing."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from denoisebench.denoisers import cl as dcl
from denoisebench.denoisers.base import Denoiser, Param
from denoisebench.core.errors import InputError


def test_no_platform_is_one_line_and_exit_2(monkeypatch, capsys):
    import pyopencl

    monkeypatch.setattr(pyopencl, "get_platforms", lambda: [])
    from denoisebench.harness.cli import main

    rc = main(["bench", "noisy", "--size", "64x36", "--frames", "2", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert "no OpenCL platform" in err and "pip install 'denoisebench[pocl]'" in err


def test_platform_error_is_no_platform(monkeypatch):
    import pyopencl

    def boom():
        raise pyopencl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")

    monkeypatch.setattr(pyopencl, "get_platforms", boom)
    with pytest.raises(dcl.NoOpenCL, match="install"):
        dcl.Runtime()


def test_device_selection(monkeypatch):
    devs = dcl.list_devices()
    assert devs
    d = dcl.select_device("cpu")
    assert d.type & d.type  # a device came back
    ident, first = devs[0]
    assert dcl.select_device(ident) == first
    assert dcl.select_device(first.name.strip()[:6]) is not None
    with pytest.raises(InputError, match="valid: gpu, cpu"):
        dcl.select_device("no-such-device-xyz")
    monkeypatch.setenv(dcl.DEVICE_ENV, "no-such-device-xyz")
    with pytest.raises(InputError):
        dcl.select_device(None)
    monkeypatch.setenv(dcl.DEVICE_ENV, ident)
    assert dcl.select_device(None) == first


def test_program_cache_and_defines(runtime, tmp_path):
    src = tmp_path / "scale.cl"
    src.write_text("__kernel void scale(__global float* a) { a[get_global_id(0)] *= FACTOR; }\n")
    p1 = runtime.program(src, {"FACTOR": 2.0})
    assert runtime.program(src, {"FACTOR": 2.0}) is p1
    p3 = runtime.program(src, {"FACTOR": 3.0})
    assert p3 is not p1
    buf = runtime.floats(5)
    runtime.upload(buf, np.arange(5, dtype=np.float32))
    runtime.begin_frame()
    runtime.launch("scale", runtime.kernel(src, "scale", {"FACTOR": 3.0}), (5,), None, a=buf)
    out = runtime.download(buf, np.empty(5, np.float32))
    t = runtime.end_frame()
    np.testing.assert_array_equal(out, np.arange(5) * 3.0)
    assert set(t.stages) == {"scale"} and t.stages["scale"] >= 0
    assert t.download_ms >= 0 and t.host_ms > 0
    assert t.device_ms == pytest.approx(sum(t.stages.values()))


def test_build_failure_reports_the_compiler_log(runtime, tmp_path):
    bad = tmp_path / "bad.cl"
    bad.write_text("__kernel void broken(__global float* a) { a[0] = undefined_symbol_q; }\n")
    with pytest.raises(dcl.KernelBuildError) as e:
        runtime.program(bad)
    msg = str(e.value)
    assert "bad.cl" in msg and "undefined_symbol_q" in msg
    with pytest.raises(dcl.KernelBuildError, match="cannot read"):
        runtime.program(tmp_path / "missing.cl")


def test_shipped_kernels_build(runtime):
    kdir = Path(dcl.KERNEL_DIR)
    assert (kdir / "stages.cl").is_file() and (kdir / "common.h").is_file()
    from denoisebench.denoisers.stages import MATS_DEFINES

    prg = runtime.program("stages", MATS_DEFINES)
    names = {k.function_name for k in prg.all_kernels()}
    assert names == {"ingest", "resolve", "taa"}


class _Toy(Denoiser):
    name = "toy"
    params = (Param("k", 2, "an int", minimum=1, maximum=5), Param("on", True, "a flag"),
              Param("mode", "a", "a choice", choices=("a", "b")))


def test_params_resolve_and_reject(runtime):
    d = _Toy(runtime, 4, 4, k=3)
    assert d.p.k == 3 and d.p.on is True
    for bad in ({"k": 9}, {"k": 1.5}, {"zzz": 1}, {"mode": "c"}):
        with pytest.raises(InputError):
            _Toy(runtime, 4, 4, **bad)
    assert _Toy.params[1].parse("off") is False
    with pytest.raises(InputError):
        _Toy.params[0].parse("x")
    desc = _Toy.describe()
    assert [p["name"] for p in desc["params"]] == ["k", "on", "mode"]
    with pytest.raises(InputError):
        _Toy(runtime, 0, 4)


def test_launch_binds_by_name(runtime, tmp_path):
    from denoisebench.denoisers.cl import KernelArgError

    src = tmp_path / "axpy.cl"
    src.write_text("__kernel void axpy(const int n, const float a, __global const float* x, __global float* y,\n"
                   "                   __global float* unused) {\n"
                   "    const int i = get_global_id(0); if (i < n) y[i] += a * x[i]; }\n")
    k = runtime.kernel(src, "axpy")
    assert [(name, ptr) for name, ptr, _ in runtime.arg_spec(k)] == [
        ("n", False), ("a", False), ("x", True), ("y", True), ("unused", True)]
    x, y = runtime.floats(7), runtime.floats(7)
    runtime.upload(x, np.arange(7, dtype=np.float32))
    runtime.upload(y, np.ones(7, np.float32))
    runtime.begin_frame()
    runtime.launch("axpy", k, (7,), None, y=y, x=x, a=2, n=7)  # any order; 'unused' gets the dummy
    out = runtime.download(y, np.empty(7, np.float32))
    runtime.end_frame()
    np.testing.assert_array_equal(out, 1 + 2 * np.arange(7))
    with pytest.raises(KernelArgError, match="no argument z"):
        runtime.launch("axpy", k, (7,), None, n=7, a=1.0, x=x, y=y, z=y)
    with pytest.raises(KernelArgError, match="scalar argument 'a' not given"):
        runtime.launch("axpy", k, (7,), None, n=7, x=x, y=y)
