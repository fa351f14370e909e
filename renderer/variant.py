"""Pick the Mitsuba variant: `cuda_ad_rgb` where an NVIDIA driver is present and the variant
works, else `llvm_ad_rgb` with a libLLVM >= 16, else `scalar_rgb`. DENOISEBENCH_VARIANT names one.

drjit aborts the whole process (it cannot be caught) when it loads libLLVM 14
or 15, and it may pick one of those on its own if several are installed. So we
find a suitable library ourselves and point DRJIT_LIBLLVM_PATH at it before
Mitsuba is first imported; with none we never ask for an LLVM variant.
"""
from __future__ import annotations

import glob
import os
import re
import sys

from denoisebench.core.errors import InputError

MIN_LLVM = 16
GPU = "cuda_ad_rgb"
FAST = "llvm_ad_rgb"
SLOW = "scalar_rgb"
ORDER = (GPU, FAST, SLOW)
_CUDA_SEARCH = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib",
                "/usr/local/cuda/lib64", "/usr/lib/wsl/lib")

_SEARCH = (
    "/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib",
    "/usr/local/lib", "/usr/lib/llvm-*/lib", "/usr/local/opt/llvm/lib", "/opt/homebrew/opt/llvm/lib",
)
_state: dict = {}


def llvm_version(path: str) -> int | None:
    """Major version from a libLLVM path (following symlinks): libLLVM-19.so, libLLVM.so.19.1, llvm-19/lib/..."""
    found = []
    for p in (path, os.path.realpath(path)):
        m = re.match(r"libLLVM[-.](?:so\.)?(\d+)", os.path.basename(p))
        if m:
            found.append(int(m.group(1)))
        m = re.search(r"llvm-(\d+)/lib/", p)
        if m:
            found.append(int(m.group(1)))
    # A bare soname number (llvm-19/lib/libLLVM.so.1) is never the largest.
    return max(found) if found else None


def find_libllvm() -> tuple[str, int] | None:
    """The newest libLLVM >= 16 on this machine, as (path, major version)."""
    found = []
    for d in _SEARCH:
        for path in glob.glob(os.path.join(d, "libLLVM*.so*")) + glob.glob(os.path.join(d, "libLLVM*.dylib")):
            v = llvm_version(path)
            if v is not None and v >= MIN_LLVM and os.path.isfile(path):
                found.append((v, path))
    if not found:
        return None
    v, path = max(found, key=lambda t: (t[0], -len(t[1])))
    return path, v


def find_libcuda() -> str | None:
    """The NVIDIA driver library drjit's CUDA backend loads, if installed (no GPU, no driver: None)."""
    for d in _CUDA_SEARCH:
        for path in sorted(glob.glob(os.path.join(d, "libcuda.so*"))):
            if os.path.isfile(path):
                return path
    return None


def _choose() -> tuple[str, str | None]:
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        v = llvm_version(user)
        if os.path.isfile(user) and (v is None or v >= MIN_LLVM):
            return FAST, user
    lib = find_libllvm()
    if lib is None:
        return SLOW, None
    return FAST, lib[0]


def _requested() -> str | None:
    v = os.environ.get("DENOISEBENCH_VARIANT", "").strip()
    return v or None


def mitsuba():
    """Import Mitsuba with the chosen variant set; returns the `mitsuba` module.

    Order: cuda_ad_rgb (an NVIDIA driver is installed and the variant initialises), llvm_ad_rgb
    (a libLLVM >= 16), scalar_rgb. DENOISEBENCH_VARIANT=NAME uses that variant or fails.
    """
    if "mi" in _state:
        return _state["mi"]

    fast, lib = _choose()
    want = _requested()
    if lib is not None:
        os.environ["DRJIT_LIBLLVM_PATH"] = lib
        import mitsuba as mi
    else:
        # Never let drjit probe for a libLLVM on its own (14/15 abort the
        # process); point it at nothing and hide its complaint about that.
        os.environ["DRJIT_LIBLLVM_PATH"] = os.devnull
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 2)
                import mitsuba as mi
        finally:
            os.dup2(saved, 2)
            os.close(saved)
    if want is not None:
        if want not in mi.variants():
            raise InputError(f"DENOISEBENCH_VARIANT={want}: not a variant of this Mitsuba "
                             f"(available: {', '.join(mi.variants())})")
        if want.startswith("llvm") and lib is None:
            raise InputError(f"DENOISEBENCH_VARIANT={want}: no libLLVM >= {MIN_LLVM} found (set DRJIT_LIBLLVM_PATH)")
        try:
            mi.set_variant(want)
        except (ImportError, AttributeError, RuntimeError) as e:
            raise InputError(f"DENOISEBENCH_VARIANT={want}: unavailable here ({str(e).strip().splitlines()[-1]})") from None
        return _keep(mi, want, lib)
    tried = []
    if find_libcuda() is not None and GPU in mi.variants():
        try:
            mi.set_variant(GPU)
            import drjit as dr

            dr.zeros(mi.Float, 1).numpy()  # the device really runs kernels
            return _keep(mi, GPU, lib)
        except Exception as e:  # no usable GPU despite the driver: say why, use the CPU
            tried.append(f"{GPU} unavailable ({str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__})")
    variant = fast
    if variant == FAST:
        try:
            mi.set_variant(FAST)
        except (ImportError, AttributeError, RuntimeError) as e:
            print(f"denoisebench: {FAST} unavailable with {lib} ({e}); rendering with the slow {SLOW} variant",
                  file=sys.stderr)
            mi.set_variant(SLOW)
            return _keep(mi, SLOW, lib)
    else:
        mi.set_variant(SLOW)
        print(
            f"denoisebench: no libLLVM >= {MIN_LLVM} found, rendering with the slow {SLOW} variant; "
            "for llvm_ad_rgb install one (Debian: apt-get install libllvm19) "
            "or set DRJIT_LIBLLVM_PATH to it",
            file=sys.stderr,
        )
    if tried:
        print(f"denoisebench: {tried[0]}; rendering with {variant}", file=sys.stderr)
    return _keep(mi, variant, lib)


def _keep(mi, variant: str, lib):
    _state["mi"] = mi
    _state["variant"] = variant
    _state["libllvm"] = lib
    return mi


def variant() -> str:
    mitsuba()
    return _state["variant"]


def is_vectorized() -> bool:
    return variant().startswith(("llvm", "cuda"))
