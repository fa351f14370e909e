"""Atomic file writes: a file appears complete or not at all.

The one implementation every room uses (renderer, metrics, reports, harness):
write into a hidden temporary sibling, then rename it over the target. A
killed writer leaves only a `.NAME.*.tmp` file, never a truncated one.
"""
from __future__ import annotations

import errno
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError

# Below this much free space a failed write is taken for a full disk whatever the library reported.
LOW_SPACE = 16 << 20


class DiskFull(InputError):
    """A write ran out of space: one line with the path and the free space; the partial file is gone."""


def free_bytes(path) -> int | None:
    """Free space on the file system holding `path` (or its nearest existing parent)."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return shutil.disk_usage(p).free
    except OSError:
        return None


def size_text(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def disk_full(path, e: BaseException | None = None) -> DiskFull | None:
    """The DiskFull that `e`, a failed write of `path`, amounts to (None: another failure)."""
    free = free_bytes(path)
    full = isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)
    if not full and (e is not None and not isinstance(e, OSError) or free is None or free >= LOW_SPACE):
        return None
    return DiskFull(f"{path}: no space left on the device ({size_text(free or 0)} free there)")


def ensure_space(path, nbytes: int) -> None:
    """Refuse before writing `nbytes` (an upper bound) where they cannot fit."""
    free = free_bytes(path)
    if free is not None and free < nbytes:
        raise DiskFull(f"{path}: no space left on the device ({size_text(free)} free there, "
                       f"{size_text(nbytes)} needed)")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would have given a new file


@contextmanager
def atomic_target(path):
    """Yield a temporary sibling of `path`; it replaces `path` when the block completes, else is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix + ".tmp", dir=path.parent)
    except OSError as e:
        full = disk_full(path, e)
        if full is not None:
            raise full from None
        raise
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, _FILE_MODE)  # mkstemp's 0600 would make every result private to its writer
        os.replace(tmp, path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        full = disk_full(path, e) if isinstance(e, OSError) else None
        if full is not None:
            raise full from None
        raise


def write_atomic_bytes(path, data: bytes) -> None:
    with atomic_target(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


MARKER = ".denoisebench-partial"  # in a staging folder: the pid of the process building it


class StagingDir:
    """A folder built in a hidden sibling of its final place and moved there only when complete, so that
    a failed, interrupted or killed writer never leaves a half-written folder (or an empty one) at
    `final`. A killed writer's staging folder is removed by the next one beside it."""

    def __init__(self, final):
        self.final = Path(final)
        self.final.parent.mkdir(parents=True, exist_ok=True)
        remove_stale(self.final.parent)
        self.dir = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.partial-", dir=self.final.parent))
        (self.dir / MARKER).write_text(str(os.getpid()))

    def commit(self, clear=None) -> Path:
        """Move the folder into place. Over an existing non-empty folder: `clear(final)` first removes what
        an earlier writer left there (None: nothing), then each entry replaces its namesake; other files stay."""
        (self.dir / MARKER).unlink(missing_ok=True)
        f = self.final
        if f.is_dir() and not any(f.iterdir()):
            f.rmdir()
        if not f.exists():
            os.replace(self.dir, f)
            return f
        if clear is not None:
            clear(f)
        for entry in self.dir.iterdir():
            target = f / entry.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(entry, target)
        self.dir.rmdir()
        return f

    def abort(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def remove_stale(folder) -> None:
    """Staging folders in `folder` whose process is gone (a writer killed with SIGKILL, a power cut)."""
    for d in Path(folder).glob(".*.partial-*"):
        try:
            pid = int((d / MARKER).read_text())
        except (OSError, ValueError):
            continue  # not ours, or just being created
        if not _alive(pid):
            shutil.rmtree(d, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
