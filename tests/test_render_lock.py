"""Two processes on one cache: the second waits for the first and uses its sequence."""
from __future__ import annotations

import fcntl
import json
import threading
import time

import pytest

from denoisebench.harness import cli
from denoisebench.renderer import render
from denoisebench.renderer.api import ensure_sequence, settings_for
from denoisebench.core.errors import InputError
from denoisebench.renderer.render import sequence_root
from denoisebench.renderer.scene_spec import resolve_scene
from denoisebench.renderer.variant import mitsuba, variant

pytestmark = pytest.mark.slow
KW = dict(size=(48, 27), frames=1, spp_ref=4)


def _hold(root, seconds, then=None):
    """Hold the sequence lock as a renderer in another process would, for `seconds`."""
    root.mkdir(parents=True, exist_ok=True)
    f = open(root / ".lock", "w")
    fcntl.flock(f, fcntl.LOCK_EX)

    def release():
        time.sleep(seconds)
        if then:
            then()
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()

    t = threading.Thread(target=release)
    t.start()
    return t


def test_second_renderer_waits_then_uses_the_finished_sequence(tmp_path, monkeypatch, capfd):
    root = ensure_sequence("cornell", cache_dir=tmp_path, progress=False, **KW)
    mpath = root / "manifest.json"
    done = mpath.read_text()
    mpath.write_text(done.replace('"complete": true', '"complete": false'))  # the first one is still at work
    t = _hold(root, 1.0, then=lambda: mpath.write_text(done))

    def no(*a, **k):
        raise AssertionError("rendered again")

    monkeypatch.setattr(render, "Renderer", lambda spec, s: None)
    monkeypatch.setattr(render, "_render_reference", no)
    t0 = time.monotonic()
    assert ensure_sequence("cornell", cache_dir=tmp_path, progress=False, **KW) == root
    t.join()
    assert time.monotonic() - t0 >= 0.9
    assert "another process is rendering" in capfd.readouterr().err and json.loads(mpath.read_text())["complete"]


def test_lock_timeout_is_one_line_and_leaves_no_result_folder(tmp_path, monkeypatch, capsys):
    s = settings_for("smoke", frames=1, size=(48, 27))
    root, _ = sequence_root(resolve_scene("cornell"), s, tmp_path / "cache", mitsuba().__version__, variant())
    t = _hold(root, 2.0)
    try:
        with pytest.raises(InputError, match="still rendering"):
            ensure_sequence("cornell", "smoke", cache_dir=tmp_path / "cache", progress=False, frames=1,
                            size=(48, 27), lock_timeout=0.3)
        out = tmp_path / "res"
        rc = cli.main(["run", "--no-progress", "--no-reuse", "--scenes", "cornell", "--preset", "smoke", "--frames", "1",
                       "--size", "48x27", "--warmup", "0", "--denoisers", "noisy", "--cache", str(tmp_path / "cache"),
                       "--lock-timeout", "0.3", "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and "still rendering" in err and "--lock-timeout" in err
        assert not out.exists()
    finally:
        t.join()
