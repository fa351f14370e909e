"""The host-timed Denoiser interface and the optional OIDN anchor (real path skipped without pyoidn)."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import denoisebench.denoisers.oidn as oidn_mod
from denoisebench.denoisers import registry
from denoisebench.denoisers.base import Denoiser
from denoisebench.denoisers.oidn import OIDN
from denoisebench.harness import cli
from test_run import BoxBlur, write_sequence

REPO = Path(__file__).resolve().parents[1]
HAVE_OIDN = oidn_mod._missing() is None


@pytest.fixture(autouse=True)
def _registered():
    # The entry point is checked below; registering here keeps the tests independent of install metadata.
    with registry.registered({"oidn": OIDN, "test-box": BoxBlur}):
        yield


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return write_sequence(tmp_path_factory.mktemp("seq") / "s", name="alpha", n=4)


def test_entry_point_and_extra_declared():
    doc = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert doc["project"]["entry-points"]["denoisebench.denoisers"]["oidn"] == "denoisebench.denoisers.oidn:OIDN"
    assert any(d.startswith("pyoidn") for d in doc["project"]["optional-dependencies"]["oidn"])


class _Sleepy(Denoiser):
    name = "test-host"
    host_stage = "work"
    timed_on = "host"
    traits = ("single-frame",)

    def _process(self, frame):
        return np.zeros((self.height, self.width, 3), np.float32)


def test_host_timed_method_gets_one_host_stage():
    d = _Sleepy(None, 5, 3)
    d.process(None)
    t = d.last_timing.as_dict()
    assert list(t["stages"]) == ["work"] and t["stages"]["work"] >= 0.0
    assert t["host_ms"] == t["stages"]["work"]
    assert _Sleepy.describe()["marks"] == ["single-frame", "host-timed"]
    assert OIDN.describe()["marks"] == ["offline", "single-frame", "host-timed"]


def test_missing_extra_is_listed_and_skipped(seq, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(oidn_mod, "_missing", lambda: f"needs the pyoidn package: {oidn_mod.INSTALL_HINT}")
    assert cli.main(["denoisers"]) == 0
    listing = capsys.readouterr().out
    assert "oidn:" in listing and "unavailable: needs the pyoidn package: pip install 'denoisebench[oidn]'" in listing
    out = tmp_path / "r"
    assert cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seq), "--denoisers", "oidn,test-box",
                     "--warmup", "1", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    runs = res["scenes"][0]["runs"]
    assert runs["oidn"]["status"] == "skipped" and "pyoidn" in runs["oidn"]["error"]
    assert runs["test-box"]["status"] == "ok"
    md = (out / "report.md").read_text()
    assert "## Skipped" in md and "## Failures" not in md
    html = (out / "report.html").read_text()
    assert "Skipped</h2>" in html and "Failures</h2>" not in html


@pytest.mark.skipif(not HAVE_OIDN, reason="pyoidn not installed (optional extra [oidn])")
def test_oidn_run_marks_it_and_beats_the_input(seq, tmp_path):
    out = tmp_path / "r"
    # test-box with radius 0 is the noisy input itself.
    assert cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seq), "--denoisers", "oidn,test-box",
                     "--param", "test-box.radius=0", "--warmup", "1", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["scenes"][0]["runs"]["oidn"]["status"] == "ok"
    m = json.loads((out / "metrics.json").read_text())["results"]["alpha"]
    assert m["oidn"]["summary"]["psnr"]["mean"] > m["test-box"]["summary"]["psnr"]["mean"] + 3.0
    assert list(m["oidn"]["timing"]["stages"]) == ["oidn"]
    assert "oidn (offline, single-frame, host-timed)" in (out / "report.md").read_text()
    assert "offline, single-frame, host-timed" in (out / "report.html").read_text()


def test_bench_refuses_a_host_timed_method(capsys):
    assert cli.main(["bench", "oidn", "--frames", "2"]) == 2
    assert "host-timed" in capsys.readouterr().err
