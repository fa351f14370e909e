"""`denoisebench bench`, its JSON, and the synthetic frames it times on."""
from __future__ import annotations

import json

import numpy as np
import pytest

from denoisebench.harness.bench import SIZE_BOUNDS, FrameSource, bench, parse_ratio, parse_size, stats
from denoisebench.harness.cli import main
from denoisebench.harness.synthetic import SyntheticSequence, write_sequence


def test_stats():
    s = stats([1.0, 2.0, 3.0, 4.0, 100.0])
    assert s == {"median": 3.0, "p95": pytest.approx(80.8), "max": 100.0}
    assert stats([])["median"] is None


def test_parse_size():
    assert parse_size("1280x720", **SIZE_BOUNDS) == (1280, 720)
    from denoisebench.core.errors import InputError

    for bad in ("1280", "axb", "0x0", "4x4", "20000x8"):
        with pytest.raises(InputError):
            parse_size(bad, **SIZE_BOUNDS)


def test_bench_json_keys(tmp_path):
    js = tmp_path / "out" / "bench.json"
    rc = main(["bench", "noisy", "accumulate", "--size", "64x36", "--frames", "4", "--scaling", "32x18,64x36",
               "--scaling-frames", "3", "--json", str(js), "--no-progress"])
    assert rc == 0
    r = json.loads(js.read_text())
    assert r["version"] == 2 and r["size"] == [64, 36] and r["frames"] == 4 and r["sequence"] == "synthetic"
    assert {"device", "platform", "compute_units"} <= set(r["device"])
    for name in ("noisy", "accumulate"):
        d = r["denoisers"][name]
        assert d["frames"] == 3
        assert {"params", "setup_ms", "first_frame", "stages", "total", "host", "upload", "download"} <= set(d)
        for key in ("total", "host", "upload", "download", *d["stages"]):
            v = d[key] if key in ("total", "host", "upload", "download") else d["stages"][key]
            assert set(v) == {"median", "p95", "max"}
            assert 0 <= v["median"] <= v["p95"] <= v["max"]
        assert set(d["first_frame"]) == {"stages", "device_ms", "host_ms", "upload_ms", "download_ms"}
        # Stage medians cannot exceed the total's maximum.
        assert sum(s["median"] for s in d["stages"].values()) <= d["total"]["max"] * 1.0001
    assert {"ingest", "resolve"} <= set(r["denoisers"]["accumulate"]["stages"])
    # Roofline: the copy kernel's bandwidth and each stage's traffic against it.
    assert r["copy"]["bytes"] > 0 and r["copy"]["gb_per_s"]["median"] > 0
    roof = r["denoisers"]["accumulate"]["roofline"]
    assert set(roof) - {"upload"} == set(r["denoisers"]["accumulate"]["stages"]) | {"download"}
    n = 64 * 36
    assert roof["download"]["read_bytes"] == 12 * n  # the interleaved RGB image
    # Colour, albedo, normal, position, depth: read by ingest (in place on CPU devices, else uploaded first).
    assert roof["ingest"]["read_bytes"] >= 13 * 4 * n
    d = r["denoisers"]["accumulate"]
    for s, v in roof.items():
        assert v["read_bytes"] > 0 and v["write_bytes"] > 0
        ms = (d["stages"][s] if s in d["stages"] else d[s])["median"]
        if ms:
            assert v["gb_per_s"] == pytest.approx((v["read_bytes"] + v["write_bytes"]) / ms / 1e6)
            assert v["fraction_of_copy"] == pytest.approx(v["gb_per_s"] / r["copy"]["gb_per_s"]["median"])
    assert r["ratio"] is None  # the default pair bmfr/svgf is not in this run
    assert r["ratios"]["baseline"] == "noisy" and r["ratios"]["noisy"]["total"] == pytest.approx(1.0)
    assert r["ratios"]["accumulate"]["total"] > 1.0  # more stages than noisy on the same frames
    assert [s["size"] for s in r["scaling"]] == [[32, 18], [64, 36]]
    s = r["scaling"][1]
    # The main-size entry reuses the main run's numbers.
    assert s["denoisers"]["noisy"]["total_ms"] == r["denoisers"]["noisy"]["total"]["median"]
    nz = s["denoisers"]["noisy"]
    assert nz["ms_per_megapixel"] == pytest.approx(nz["total_ms"] / s["megapixels"])
    assert not list((tmp_path / "out").glob("*.tmp"))


def test_bench_text_output(capsys):
    rc = main(["bench", "noisy", "--size", "40x24", "--frames", "3", "--scaling", "none", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    for word in ("noisy:", "ingest", "copy kernel", "GB/s", "of copy", "device total", "host", "upload", "download", "median", "p95", "max"):
        assert word in out


def test_bench_on_a_sequence(tmp_path, capsys):
    root = write_sequence(SyntheticSequence(32, 18, frames=3), tmp_path / "seq")
    r = bench(["accumulate"], sequence=root, frames=10, scaling=(), progress=False)
    assert r["size"] == [32, 18] and r["frames"] == 3
    assert r["sequence"].startswith("sequence synthetic")
    # Without the optional channels svgf's defaults fall back to one chain on the colour, and say so;
    # an explicit split cannot run: one line before any work.
    old = tmp_path / "old"
    seq = SyntheticSequence(32, 18, frames=2)
    root = write_sequence(seq, old)
    from denoisebench.core.sequence import frame_path, write_frame_exr

    for f in seq:
        write_frame_exr(frame_path(root, f.index), f.color, f.albedo, f.normal, f.position, f.depth)
    assert main(["bench", "svgf", "--sequence", str(root), "--no-progress", "--scaling", "none",
                 "--frames", "2"]) == 0
    assert ("svgf falls back: split=false: the sequence lacks direct, indirect; emission=false: the sequence "
            "lacks emission") in capsys.readouterr().out
    assert main(["bench", "svgf", "--sequence", str(root), "--no-progress", "--scaling", "none",
                 "--param", "svgf.split=true"]) == 2
    assert "svgf needs indirect; the sequence lacks it" in capsys.readouterr().err


def test_ratio_option(capsys):
    assert parse_ratio("gf/accumulate") == ("gf", "accumulate")
    rc = main(["bench", "noisy", "accumulate", "--size", "40x24", "--frames", "3", "--scaling", "none",
               "--no-progress", "--ratio", "accumulate/noisy"])
    out = capsys.readouterr().out
    assert rc == 0 and "accumulate/noisy device time:" in out and "published" not in out


def test_runtime_counts_buffer_traffic(runtime):
    from denoisebench.denoisers.cl import CopyProbe

    p = CopyProbe(runtime, 1 << 20)
    runtime.begin_frame()
    runtime.launch("copy", p.k, (p.n // p.CHUNK,), None, chunk=p.CHUNK, src=p.src, dst=p.dst)
    runtime.launch("same", p.k, (p.n // p.CHUNK,), None, chunk=p.CHUNK, src=p.src, dst=p.src)  # one buffer, written
    t = runtime.end_frame()
    assert t.traffic["copy"] == [p.nbytes, p.nbytes]
    assert t.traffic["same"] == [0, p.nbytes]


@pytest.mark.parametrize("argv, needle", [
    (["bench", "noisy", "--ratio", "noisy"], "is not A/B"),
    (["bench", "noisy", "--ratio", "noisy/bmfr"], "not being benchmarked"),
    (["bench", "nope"], "unknown denoiser"),
    (["bench", "noisy", "--frames", "1"], "at least 2"),
    (["bench", "noisy", "--param", "noisy.zz=1"], "no parameter"),
    (["bench", "noisy", "--param", "accumulate.taa=1"], "not being benchmarked"),
    (["bench", "noisy", "--param", "garbage"], "DENOISER.NAME=VALUE"),
    (["bench", "noisy", "--device", "no-such-device-xyz"], "unknown OpenCL device"),
    (["bench", "noisy", "--sequence", "/nonexistent/seq"], "not a sequence"),
])
def test_bench_bad_input_is_one_line(argv, needle, capsys):
    rc = main(argv + ["--no-progress", "--size", "32x18", "--scaling", "none"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and needle in err


def test_frame_source_plays_forward_and_back():
    src = FrameSource(24, 16)
    w0 = src.frame(0).world_to_clip
    assert np.array_equal(src.frame(14).world_to_clip, w0)  # period 2 * (8 - 1)
    assert np.array_equal(src.frame(8).world_to_clip, src.frame(6).world_to_clip)
    assert src.frame(9).index == 9


@pytest.mark.parametrize("scale", [1.0, 1000.0])
def test_synthetic_gbuffer_is_consistent_with_the_camera(scale):
    seq = SyntheticSequence(61, 37, frames=2, scale=scale)
    f = seq[1]
    hit = f.depth > 0
    assert 0.3 < hit.mean() < 0.95  # geometry and sky both present
    p = np.concatenate([f.position.astype(np.float64), np.ones(f.depth.shape + (1,))], axis=-1)
    clip = p @ f.world_to_clip.T
    px = (clip[..., 0] / clip[..., 3] * 0.5 + 0.5) * 61
    py = (0.5 - clip[..., 1] / clip[..., 3] * 0.5) * 37
    ys, xs = np.mgrid[0:37, 0:61]
    # Pixel (x, y) was sampled at (x + 0.5 + jitter) in the unjittered projection.
    np.testing.assert_allclose(px[hit], (xs + 0.5 + f.jitter[0])[hit], atol=2e-3)
    np.testing.assert_allclose(py[hit], (ys + 0.5 + f.jitter[1])[hit], atol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(f.normal[hit], axis=-1), 1.0, atol=1e-6)
    assert (f.albedo[~hit] == 0).all() and (f.position[~hit] == 0).all() and (f.normal[~hit] == 0).all()
    d = np.linalg.norm(f.position - f.camera_position, axis=-1)
    assert (f.depth[hit] <= d[hit] * (1 + 1e-5)).all()
    assert np.all(np.abs(f.jitter) <= 0.5)


def test_synthetic_options():
    assert np.isnan(SyntheticSequence(32, 18, frames=1, nan_fraction=0.1)[0].color).any()
    st = SyntheticSequence(32, 18, frames=3, static=True, jitter=False)
    assert np.array_equal(st[0].world_to_clip, st[2].world_to_clip) and not st[2].jitter.any()
    cut = SyntheticSequence(32, 18, frames=3, cut_at=2)
    assert np.abs(cut[2].camera_position - cut[1].camera_position).max() > 10
    clean = SyntheticSequence(32, 18, frames=1, noise=False)[0]
    np.testing.assert_array_equal(clean.color, clean.reference)


def test_bench_prints_the_bmfr_over_svgf_ratio(capsys):
    rc = main(["bench", "bmfr", "svgf", "--size", "40x24", "--frames", "3", "--scaling", "none", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    line = next(l for l in out.splitlines() if "bmfr/svgf device time" in l)
    assert float(line.split(":")[1].split("x")[0]) > 0
    assert "published: 0.56x" in line
