"""The GPU path: cuda_ad_rgb rendering and OpenCL denoisers on a GPU device. Skipped, with the
reason, on machines without an NVIDIA driver or without an OpenCL GPU device."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from denoisebench.renderer.variant import find_libcuda

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _opencl_gpu() -> str | None:
    """Why there is no OpenCL GPU device, or None when there is one."""
    try:
        import pyopencl as cl

        for p in cl.get_platforms():
            if p.get_devices(device_type=cl.device_type.GPU):
                return None
    except Exception as e:  # no ICD loader or platform
        return f"no OpenCL platform ({e})"
    return "no OpenCL GPU device on this machine"


def _env(**kw):
    env = {k: v for k, v in os.environ.items() if k != "DENOISEBENCH_VARIANT"}
    env.update(kw)
    return env


@pytest.mark.skipif(find_libcuda() is None, reason="no NVIDIA driver (libcuda.so) on this machine: cuda_ad_rgb untested")
def test_cuda_variant_is_chosen_and_renders(tmp_path):
    r = subprocess.run([sys.executable, "-m", "denoisebench.harness", "render", "cornell", "--preset", "smoke", "--frames", "2",
                        "--quiet", "--cache", str(tmp_path)], cwd=REPO, env=_env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    m = json.loads((Path(r.stdout.strip()) / "manifest.json").read_text())
    assert m["mitsuba"]["variant"] == "cuda_ad_rgb", r.stderr
    assert m["complete"]


@pytest.mark.skipif(_opencl_gpu() is not None, reason=f"{_opencl_gpu()}: --device gpu untested")
def test_denoisers_on_the_gpu_device(tmp_path):
    r = subprocess.run([sys.executable, "-m", "denoisebench.harness", "run", "--preset", "smoke", "--scenes", "cornell", "--frames",
                        "3", "--warmup", "1", "--device", "gpu", "--no-progress", "--no-reuse", "--cache",
                        str(tmp_path / "c"), "--out", str(tmp_path / "r")], cwd=REPO, env=_env(), capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "r" / "results.json").read_text())
    assert res["environment"]["device"].get("type", "").lower().find("gpu") >= 0
    assert all(run["status"] == "ok" for run in res["scenes"][0]["runs"].values())


def test_variant_override_must_exist(tmp_path):
    r = subprocess.run([sys.executable, "-m", "denoisebench.harness", "render", "cornell", "--preset", "smoke", "--frames", "1",
                        "--quiet", "--cache", str(tmp_path)], cwd=REPO, env=_env(DENOISEBENCH_VARIANT="no_such_variant"),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "DENOISEBENCH_VARIANT=no_such_variant" in lines[0] and "llvm_ad_rgb" in lines[0]
