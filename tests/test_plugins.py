"""Plugins: a denoiser registered in-process and one found through a real entry point."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from denoisebench.denoisers import registry

DOC = Path(__file__).resolve().parents[1] / "docs" / "PLUGINS.md"


def doc_block(title: str) -> str:
    """The code block under the line `title`: in docs/PLUGINS.md, so the documented example is what runs."""
    text = DOC.read_text()
    start = text.index(f"`{title}`:\n")
    begin = text.index("\n", text.index("```", start)) + 1
    return text[begin:text.index("\n```", begin) + 1]


PLUGIN_PY = doc_block("denoisebench_box3/__init__.py")
PLUGIN_CL = doc_block("denoisebench_box3/box3.cl")


def make_plugin(root: Path, ep_name: str = "box3") -> Path:
    """An installed-looking distribution: a module, its kernel and a dist-info with entry_points.txt."""
    pkg = root / "denoisebench_box3"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(PLUGIN_PY)
    (pkg / "box3.cl").write_text(PLUGIN_CL)
    info = root / "denoisebench_box3-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: denoisebench-box3\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[denoisebench.denoisers]\n{ep_name} = denoisebench_box3:Box3\n")
    return root


def box_reference(img, passes):
    H, W = img.shape[:2]
    for _ in range(passes):
        p = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
        img = sum(p[dy:dy + H, dx:dx + W] for dy in range(3) for dx in range(3)) / 9.0
    return img


def test_entry_point_plugin_runs_through_the_harness(tmp_path, monkeypatch, runtime, capsys):
    make_plugin(tmp_path / "site")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    assert "box3" in registry.names()
    cls = registry.get("box3")
    assert cls.__module__ == "denoisebench_box3"

    from denoisebench.harness.synthetic import SyntheticSequence

    seq = SyntheticSequence(41, 23, frames=1)
    f = seq[0]
    out = cls(runtime, 41, 23, passes=2).process(f)
    from denoisebench.denoisers.stages import DEMOD_EPS

    a = np.maximum(f.albedo, 0)
    term = np.where((a == 0).all(-1, keepdims=True), 1.0, np.maximum(a, DEMOD_EPS))
    ref = box_reference(np.maximum(f.color, 0) / term, 2) * term
    np.testing.assert_allclose(out, ref, rtol=1e-4, atol=1e-6)

    from denoisebench.harness.cli import main

    js = tmp_path / "bench.json"
    rc = main(["bench", "box3", "noisy", "--size", "48x32", "--frames", "3", "--scaling", "none",
               "--param", "box3.passes=2", "--json", str(js), "--no-progress"])
    assert rc == 0
    data = json.loads(js.read_text())
    assert data["denoisers"]["box3"]["params"] == {"passes": 2}
    assert "box" in data["denoisers"]["box3"]["stages"]
    assert main(["denoisers"]) == 0
    assert "box3: 3x3 box filter" in capsys.readouterr().out


def test_registered_in_process(runtime):
    from denoisebench.denoisers.baselines import Noisy

    class Doubler(Noisy):
        name = "doubler"
        summary = "noisy x 2"

        def _process(self, frame):
            return super()._process(frame) * 2

    registry.register("doubler", Doubler)
    try:
        assert "doubler" in registry.names()
        from denoisebench.harness.bench import bench

        r = bench(["doubler", "noisy"], size=(40, 24), frames=3, scaling=((16, 12),), progress=False)
        assert set(r["denoisers"]) == {"doubler", "noisy"}
        assert r["ratios"]["baseline"] == "doubler"
    finally:
        registry.unregister("doubler")
    assert "doubler" not in registry.names()


def test_cli_subprocess_sees_the_entry_point(tmp_path):
    site = make_plugin(tmp_path / "site")
    env = dict(os.environ, PYTHONPATH=str(site) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    exe = Path(sys.executable).with_name("denoisebench")
    r = subprocess.run([str(exe), "denoisers", "--json"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["box3"]["params"][0]["name"] == "passes"


def test_broken_plugin_is_reported_not_raised(tmp_path, monkeypatch):
    root = tmp_path / "site"
    make_plugin(root, ep_name="broken")
    (root / "denoisebench_box3-0.1.dist-info" / "entry_points.txt").write_text(
        "[denoisebench.denoisers]\nbroken = denoisebench_box3:NoSuchClass\n")
    monkeypatch.syspath_prepend(str(root))
    found = registry.available()
    assert "broken" in found and not isinstance(found["broken"], type)
    with pytest.raises(Exception, match="failed to load"):
        registry.get("broken")
