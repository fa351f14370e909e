"""denoisebench.core.atomic: the one atomic writer gives files the mode a plain open() would."""
import os
import stat
import subprocess
import sys

from denoisebench.core.atomic import write_atomic_bytes


def test_atomic_files_get_the_umask_mode_not_mkstemps(tmp_path):
    # The mode is taken from the umask at import: a fresh interpreter under umask 022 (a reload here
    # would leave the other modules holding the old module's classes).
    target = tmp_path / "sub" / "out.json"
    code = ("import os; os.umask(0o022); from denoisebench.core.atomic import write_atomic_bytes; "
            f"write_atomic_bytes({str(target)!r}, b'{{}}')")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert stat.S_IMODE(target.stat().st_mode) == 0o644
    old = os.umask(0o022)
    try:
        plain = tmp_path / "plain"
        plain.write_bytes(b"")
        assert stat.S_IMODE(plain.stat().st_mode) == stat.S_IMODE(target.stat().st_mode)
    finally:
        os.umask(old)
    write_atomic_bytes(target, b"[]")  # replacing keeps it readable too
    assert target.read_bytes() == b"[]" and stat.S_IMODE(target.stat().st_mode) == 0o644
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]
