"""Variant choice: never a libLLVM < 16; scalar_rgb fallback with one notice renders the same format."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from denoisebench.renderer.variant import MIN_LLVM, find_libllvm, llvm_version

REPO = Path(__file__).resolve().parents[1]


def test_llvm_version_from_names():
    assert llvm_version("/usr/lib/x86_64-linux-gnu/libLLVM-19.so") == 19
    assert llvm_version("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1") == 19
    assert llvm_version("/usr/lib/x86_64-linux-gnu/libLLVM-14.0.6.so.1") == 14
    assert llvm_version("/usr/lib/llvm-18/lib/libLLVM.so.1") == 18
    assert llvm_version("/opt/libfoo.so") is None


def test_found_library_is_new_enough():
    lib = find_libllvm()
    if lib is not None:
        assert lib[1] >= MIN_LLVM and os.path.isfile(lib[0])


@pytest.mark.slow
def test_scalar_fallback_one_notice_and_valid_sequence(tmp_path):
    code = textwrap.dedent(f"""
        import denoisebench.renderer.variant as v
        v.find_libllvm = lambda: None
        from denoisebench.renderer.api import ensure_sequence
        print(ensure_sequence("cornell", size=(12, 7), frames=2, spp_ref=2, cache_dir={str(tmp_path)!r},
                              progress=False))
    """)
    env = {k: val for k, val in os.environ.items() if k not in ("DRJIT_LIBLLVM_PATH", "DENOISEBENCH_VARIANT")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    notices = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(notices) == 1 and "scalar_rgb" in notices[0] and "libllvm19" in notices[0], r.stderr
    from denoisebench.core.sequence import Sequence

    seq = Sequence(Path(r.stdout.strip().splitlines()[-1]))
    assert seq.manifest["mitsuba"]["variant"] == "scalar_rgb"
    for i in range(len(seq)):
        f = seq.frame(i, with_reference=True)
        assert all(np.all(np.isfinite(x)) for x in (f.color, f.albedo, f.normal, f.position, f.depth, f.reference))
        hit = f.depth > 0
        ys, xs = np.nonzero(hit)
        p = np.concatenate([f.position[hit].astype(np.float64), np.ones((len(xs), 1))], axis=1) @ f.world_to_clip.T
        px = (p[:, 0] / p[:, 3] * 0.5 + 0.5) * seq.width
        py = (0.5 - p[:, 1] / p[:, 3] * 0.5) * seq.height
        assert len(xs) > 20
        assert np.abs(px - (xs + 0.5 + f.jitter[0])).max() < 1e-3
        assert np.abs(py - (ys + 0.5 + f.jitter[1])).max() < 1e-3
