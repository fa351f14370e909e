"""The optional ColorVideoVDP metric: skipped with the reason when absent; the real path where installed."""
from __future__ import annotations

import json

import numpy as np
import pytest

import denoisebench.metrics.vdp as vdp
from denoisebench.denoisers import registry
from denoisebench.harness import cli
from test_run import BoxBlur, write_sequence

HAVE_VDP = vdp.unavailable() is None


@pytest.fixture(autouse=True)
def _box():
    registry.register("test-box", BoxBlur)
    yield
    registry.unregister("test-box")


def _run(seq, out):
    return cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seq), "--denoisers", "test-box",
                     "--metrics", "+cvvdp", "--warmup", "1", "--out", str(out)])


def test_absent_extra_skips_the_metric_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setattr(vdp, "unavailable", lambda: f"needs the cvvdp package: {vdp.INSTALL_HINT}")
    seq = write_sequence(tmp_path / "seq", name="alpha", w=40, h=24, n=3)
    assert _run(seq, tmp_path / "r") == 0
    res = json.loads((tmp_path / "r" / "results.json").read_text())
    assert "pip install 'denoisebench[vdp]'" in res["skipped_metrics"]["cvvdp"]
    assert res["scenes"][0]["runs"]["test-box"]["status"] == "ok"
    assert "metric cvvdp" in (tmp_path / "r" / "report.md").read_text()


@pytest.mark.skipif(not HAVE_VDP, reason="cvvdp/torch not installed (optional extra [vdp])")
def test_cvvdp_identical_is_10_and_noise_scores_lower():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0.05, 1.0, (3, 36, 64, 3)).astype(np.float32)
    noisy = (ref * rng.exponential(1.0, ref.shape)).astype(np.float32)
    same = vdp.cvvdp_sequence(lambda i: ref[i], lambda i: ref[i], 3, 64, 36)
    worse = vdp.cvvdp_sequence(lambda i: noisy[i], lambda i: ref[i], 3, 64, 36)
    assert same["jod"] == pytest.approx(10.0, abs=1e-3)
    assert worse["jod"] < 9.0
    with pytest.raises(vdp.InputError, match="shape"):
        vdp.cvvdp_sequence(lambda i: ref[i][:10], lambda i: ref[i], 3, 64, 36)


@pytest.mark.skipif(not HAVE_VDP, reason="cvvdp/torch not installed (optional extra [vdp])")
def test_cvvdp_in_a_run(tmp_path):
    seq = write_sequence(tmp_path / "seq", name="alpha", w=40, h=24, n=3)
    assert _run(seq, tmp_path / "r") == 0
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())["results"]["alpha"]["test-box"]
    assert m["summary"]["cvvdp"]["n"] == 2 and 0.0 < m["summary"]["cvvdp"]["mean"] <= 10.0
    assert m["sequence_metrics"]["cvvdp"]["display"]["display"] == "standard_hdr_linear"
    assert "CVVDP (JOD)" in (tmp_path / "r" / "report.md").read_text()
