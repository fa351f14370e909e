"""denoisebench.renderer.atomic: the one atomic writer gives files the mode a plain open() would."""
import os
import stat

from denoisebench.renderer.atomic import write_atomic_bytes


def test_atomic_files_get_the_umask_mode_not_mkstemps(tmp_path):
    old = os.umask(0o022)
    try:
        import importlib

        import denoisebench.renderer.atomic as atomic

        importlib.reload(atomic)  # the mode is taken from the umask at import
        target = tmp_path / "sub" / "out.json"
        atomic.write_atomic_bytes(target, b"{}")
        assert stat.S_IMODE(target.stat().st_mode) == 0o644
        plain = tmp_path / "plain"
        plain.write_bytes(b"")
        assert stat.S_IMODE(plain.stat().st_mode) == stat.S_IMODE(target.stat().st_mode)
        write_atomic_bytes(target, b"[]")  # replacing keeps it readable too
        assert target.read_bytes() == b"[]" and stat.S_IMODE(target.stat().st_mode) == 0o644
        assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]
    finally:
        os.umask(old)
