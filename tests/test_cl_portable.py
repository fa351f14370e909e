"""The kernels' portable path (no clang extensions, what any OpenCL 1.2 compiler builds) gives
the same outputs as the clang path PoCL normally takes."""
from __future__ import annotations

import numpy as np
import pytest

from denoisebench.denoisers import registry
from denoisebench.denoisers.cl import build_flags
from denoisebench.harness.synthetic import SyntheticSequence

W, H = 97, 61  # not a multiple of any block or work-group size


def _run(name: str, portable: bool, monkeypatch) -> list[np.ndarray]:
    from denoisebench.denoisers.cl import Runtime

    if portable:
        monkeypatch.setenv("DENOISEBENCH_CL_PORTABLE", "1")
    else:
        monkeypatch.delenv("DENOISEBENCH_CL_PORTABLE", raising=False)
    rt = Runtime()  # a fresh program cache
    den = registry.get(name)(rt, W, H)
    den.reset()
    return [np.asarray(den.process(f), dtype=np.float32).copy() for f in SyntheticSequence(width=W, height=H, frames=2)]


@pytest.mark.parametrize("name", ["svgf", "gf", "bmfr"])
def test_portable_build_matches(name, monkeypatch):
    a = _run(name, False, monkeypatch)
    b = _run(name, True, monkeypatch)
    # Both are built with -cl-fast-relaxed-math, so the compiler may round the two paths differently:
    # measured on PoCL, at most one value in 17751 differed, by 1.6e-5 relative (GF's LDLt solve);
    # BMFR's loads and stores give the same bits either way.
    for x, y in zip(a, b):
        np.testing.assert_allclose(y, x, rtol=1e-4, atol=1e-5)


def test_portable_source_has_no_clang_extensions():
    import subprocess
    import shutil
    from pathlib import Path

    cpp = shutil.which("cpp")
    if cpp is None:
        pytest.skip("no C preprocessor (cpp) to expand the kernels as a non-clang compiler would")
    kdir = Path(__file__).resolve().parents[1] / "denoisers" / "kernels"
    for cl in ("svgf.cl", "gf.cl", "bmfr.cl"):
        # GCC's preprocessor does not define __clang__: the expansion a non-clang compiler sees.
        flags = build_flags({"VW": 8, "FV": "float8", "GF_C": 3, "GF_P": 4})
        out = subprocess.run([cpp, "-P", "-undef", "-x", "c", "-I", str(kdir), *flags, str(kdir / cl)],
                             capture_output=True, text=True, check=True).stdout
        for ext in ("ext_vector_type", "always_inline", "aligned(4)"):
            assert ext not in out, (cl, ext)
