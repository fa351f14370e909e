"""The reference side of the metrics shared between the methods of a scene (metrics/shared.py)."""
from __future__ import annotations

import pickle

import numpy as np

from denoisebench.metrics.display import DisplayTransform
from denoisebench.metrics.sequence import SequenceMetrics
from denoisebench.metrics.shared import Shared

from test_temporal import H, W, _pan


def _halves(refs, seed=3):
    rng = np.random.default_rng(seed)
    out = []
    for r in refs:
        a = np.clip(r + 0.03 * rng.standard_normal(r.shape), 0, None).astype(np.float32)
        out.append((a, np.clip(2 * r - a, 0, None).astype(np.float32)))
    return out


def _score(frames, refs, halves, out, shared, transform=None, workers_pickle=False, flip=False):
    sm = SequenceMetrics(transform or DisplayTransform(), warmup=0, flip=flip, shared=shared)
    for i, (fr, _) in enumerate(frames):
        job = sm.job(i, out[i], refs[i], halves[i])
        if workers_pickle:  # as a worker process gets it
            job = pickle.loads(pickle.dumps(job))
        sm.add(i, out[i], refs[i], frame=fr, ref_halves=halves[i], computed=job())
    return sm.result()["frames"]


def test_sharing_changes_no_value_and_later_methods_reuse_every_frame(tmp_path):
    frames = _pan(n=5, step=0.03)
    refs = [r for _, r in frames]
    halves = _halves(refs)
    rng = np.random.default_rng(4)
    methods = [[np.clip(r + s * rng.standard_normal(r.shape), 0, None).astype(np.float32) for r in refs]
               for s in (0.05, 0.01, 0.0)]
    alone = [_score(frames, refs, halves, out, None) for out in methods]
    shared = Shared(tmp_path)
    together = [_score(frames, refs, halves, methods[0], shared)]
    # A reference, an SSIM side, a warp (from frame 1) and a pixel-class entry per frame.
    assert shared.misses == 4 * len(frames) - 1 and shared.hits == 0
    together += [_score(frames, refs, halves, out, shared, workers_pickle=True) for out in methods[1:]]
    assert shared.misses == 4 * len(frames) - 1  # later methods compute nothing of the reference's
    for a, b in zip(alone, together):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == b[k], k  # bit-identical values
    # The three methods differ, so the sharing did not copy one method's own values.
    assert len({round(t["psnr"][2], 9) for t in together}) == 3
    assert together[0]["flicker"][1] > together[2]["flicker"][1]
    assert together[0]["flicker_ref"] == together[2]["flicker_ref"]


def test_flip_reference_sides_are_shared_and_change_no_value(tmp_path):
    frames = _pan(n=3, step=0.03)
    refs = [r * 8 for _, r in frames]  # above 1: HDR-FLIP gets several exposures
    halves = _halves(refs)
    rng = np.random.default_rng(5)
    methods = [[np.clip(r * (1 + s * rng.standard_normal(r.shape)), 0, None).astype(np.float32) for r in refs]
               for s in (0.3, 0.1)]
    alone = [_score(frames, refs, halves, out, None, flip=True) for out in methods]
    shared = Shared(tmp_path)
    together = [_score(frames, refs, halves, methods[0], shared, flip=True)]
    misses = shared.misses
    assert sorted({p.name.split("-")[0] for p in tmp_path.iterdir()}) == ["classes", "fliphdr", "flipldr", "ref",
                                                                           "ssim", "warp"]
    together.append(_score(frames, refs, halves, methods[1], shared, workers_pickle=True, flip=True))
    assert shared.misses == misses
    for a, b in zip(alone, together):
        for k in ("flip_ldr", "flip_hdr", "ssim", "ssim_luma"):
            assert a[k] == b[k] and all(v is not None for v in a[k]), k
    assert together[0]["flip_ldr"] != together[1]["flip_ldr"]


def test_other_display_settings_do_not_share_entries(tmp_path):
    frames = _pan(n=3)
    refs = [r for _, r in frames]
    halves = _halves(refs)
    out = [(r * 1.05).astype(np.float32) for r in refs]
    shared = Shared(tmp_path)
    a = _score(frames, refs, halves, out, shared)
    misses = shared.misses
    b = _score(frames, refs, halves, out, shared, transform=DisplayTransform(exposure=-1.0))
    assert shared.misses == 2 * misses  # all computed again, under another scope
    assert b["psnr"] != a["psnr"] and b["psnr_corrected_bound"] != a["psnr_corrected_bound"]
    assert b == _score(frames, refs, halves, out, None, transform=DisplayTransform(exposure=-1.0))


def test_damaged_entry_is_recomputed(tmp_path):
    frames = _pan(n=3)
    refs = [r for _, r in frames]
    halves = _halves(refs)
    shared = Shared(tmp_path)
    a = _score(frames, refs, halves, refs, shared)
    entries = list(tmp_path.iterdir())
    for d in entries:
        for f in d.iterdir():
            f.write_bytes(b"not an array")
    misses = shared.misses
    assert _score(frames, refs, halves, refs, shared) == a
    assert shared.misses == misses + len(entries)  # each recomputed, and stored again whole
    assert _score(frames, refs, halves, refs, shared) == a and shared.misses == misses + len(entries)
    assert (H, W) == refs[0].shape[:2]
