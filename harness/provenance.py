"""What a reader needs to reproduce the numbers: the git commit, the versions, the device."""
from __future__ import annotations

import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version

from denoisebench import source_checkout


def _git(*args: str) -> str | None:
    """git in the checkout the package runs from; None when installed (a commit of whatever repository
    encloses site-packages would be someone else's)."""
    checkout = source_checkout()
    if checkout is None:
        return None
    try:
        r = subprocess.run(["git", "-C", str(checkout), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def _dist_version(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def environment(runtime) -> dict:
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    dev = runtime.describe() if runtime is not None else {}
    return {
        "git_commit": commit,
        "git_dirty": bool(dirty) if dirty is not None else None,
        "denoisebench": _dist_version("denoisebench"),
        "mitsuba": _dist_version("mitsuba"),
        "pyopencl": _dist_version("pyopencl"),
        "pocl": _dist_version("pocl-binary-distribution"),
        "opencl_platform": dev.get("platform_version"),
        "python": platform.python_version(),
        "os": platform.platform(),
        "device": dev,
    }


def version_text() -> str:
    """`denoisebench --version`: the package's version, and in a checkout its commit."""
    text = f"denoisebench {_dist_version('denoisebench') or 'unknown'}"
    commit = _git("rev-parse", "HEAD")
    if commit:
        dirty = _git("status", "--porcelain", "--untracked-files=no")
        text += f" (commit {commit[:12]}{', with uncommitted changes' if dirty else ''})"
    return text
