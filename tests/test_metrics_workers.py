"""Per-frame metrics computed apart (worker processes) give what SequenceMetrics computes itself."""
from __future__ import annotations

import json

import numpy as np
import pytest

from denoisebench.metrics.display import DisplayTransform
from denoisebench.metrics.sequence import SequenceMetrics, flip_hdr_every


def _frames(n=4, h=32, w=48, seed=0):
    rng = np.random.default_rng(seed)
    ref = rng.random((h, w, 3), dtype=np.float32)
    return [((ref + rng.normal(0, 0.05, ref.shape)).astype(np.float32).clip(0, None), ref) for _ in range(n)]


def test_flip_hdr_every_by_size():
    assert flip_hdr_every(320, 180) == 1 and flip_hdr_every(640, 360) == 1
    assert flip_hdr_every(1280, 720) == 4


def test_computed_values_match_direct():
    frames = _frames()
    a = SequenceMetrics(DisplayTransform(), warmup=1)
    b = SequenceMetrics(DisplayTransform(), warmup=1)
    for i, (out, ref) in enumerate(frames):
        ra = a.add(i, out, ref)
        rb = b.add(i, out, ref, computed=b.job(i, out, ref)())
        assert ra.values == rb.values
        np.testing.assert_array_equal(ra.flip_map, rb.flip_map)
    assert a.result()["summary"] == b.result()["summary"]


def test_flip_hdr_on_every_kth_frame():
    sm = SequenceMetrics(DisplayTransform(), warmup=0, flip_hdr_every=3)
    for i, (out, ref) in enumerate(_frames(7)):
        rec = sm.add(i, out, ref)
        assert (rec.values["flip_hdr"] is not None) == (i % 3 == 0)
        assert (rec.flip_hdr_map is not None) == (i % 3 == 0)
    r = sm.result()
    assert r["flip_hdr_every"] == 3 and r["summary"]["flip_hdr"]["n"] == 3 and r["summary"]["flip_ldr"]["n"] == 7
    with pytest.raises(Exception, match="positive integer"):
        SequenceMetrics(DisplayTransform(), flip_hdr_every=0)


def test_run_with_worker_processes_matches_in_process(tmp_path):
    from denoisebench.harness.config import RunConfig
    from denoisebench.harness.pipeline import execute
    from denoisebench.harness.synthetic import SyntheticSequence, write_sequence

    seq = write_sequence(SyntheticSequence(40, 24, frames=4, seed=5), tmp_path / "seq")
    outs = {}
    for workers in (1, 2):
        cfg = RunConfig(sequences=[seq], denoisers=["noisy", "accumulate"], out=tmp_path / f"r{workers}",
                        warmup=1, progress=False, reuse=False, metrics_workers=workers)
        outs[workers] = json.loads((execute(cfg) / "metrics.json").read_text())
    for sc, methods in outs[1]["results"].items():
        for m, r in methods.items():
            other = outs[2]["results"][sc][m]["frames"]
            for k, series in r["frames"].items():
                if not k.startswith("time_ms"):
                    assert series == other[k], (sc, m, k)


def test_scoring_on_a_two_worker_local_cluster_matches_in_process(tmp_path):
    """--workers 2: the frames are scored on the Dask cluster's workers (harness.methods.ClusterPool),
    the denoising stays here, and every metric is what one process computes."""
    from denoisebench.harness import methods
    from denoisebench.harness.config import RunConfig
    from denoisebench.harness.pipeline import execute
    from denoisebench.harness.synthetic import SyntheticSequence, write_sequence

    seq = write_sequence(SyntheticSequence(40, 24, frames=4, seed=6), tmp_path / "seq")
    submitted = []
    real = methods.ClusterPool.submit

    def counting(self, fn):
        submitted.append(fn)
        return real(self, fn)

    outs = {}
    for name, kw in (("alone", {"metrics_workers": 1}), ("cluster", {"workers": 2})):
        cfg = RunConfig(sequences=[seq], denoisers=["noisy", "svgf"], out=tmp_path / name, warmup=1,
                        progress=False, reuse=False, **kw)
        methods.ClusterPool.submit = counting
        try:
            outs[name] = json.loads((execute(cfg) / "metrics.json").read_text())
        finally:
            methods.ClusterPool.submit = real
    assert len(submitted) == 2 * 4  # every frame of both methods went to the cluster
    for sc, ms in outs["alone"]["results"].items():
        for m, r in ms.items():
            other = outs["cluster"]["results"][sc][m]["frames"]
            for k, series in r["frames"].items():
                if not k.startswith("time_ms"):
                    assert series == other[k], (sc, m, k)
