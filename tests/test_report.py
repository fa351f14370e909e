"""The reports' tables, significance marks, charts and heat maps on hand-made results."""
from __future__ import annotations

import re

import numpy as np
import pytest

from denoisebench.reports import images, markdown, model, svg

N, WARMUP = 20, 5


def _res(psnr, flicker, time_ms):
    from denoisebench.metrics.stats import summarize

    idx = list(range(N))
    # The reference's own flicker (the target) is 0.001 on every frame.
    frames = {"psnr": list(psnr), "flicker": list(flicker), "flicker_ref": [0.001] * N, "time_ms": list(time_ms)}
    summary = {k: summarize(v[WARMUP:]) for k, v in frames.items()}
    stats = {"median": float(np.median(time_ms[1:])), "p95": float(np.percentile(time_ms[1:], 95)),
             "max": float(np.max(time_ms[1:])), "n": N - 1}
    timing = {"first_frame": {"device_ms": 100.0}, "stages": {"fit": stats}, "total": stats, "host": stats,
              "upload": stats, "download": stats, "frames": N}
    static = [None] + [8 <= i <= 12 for i in idx[1:]]  # camera still over frames 7-12
    return {"index": idx, "frames": frames, "summary": summary, "timing": timing, "static": static,
            "undefined": {"tpsnr_warped": "cannot be warped"}}


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(3)
    base = 30 + rng.normal(0, 1.0, N)
    methods = {
        "bmfr": _res(base + 2.0, rng.normal(0.02, 0.001, N), np.full(N, 5.0)),
        # same as bmfr up to tiny per-frame noise: not a significant difference
        "svgf": _res(base + 2.0 + rng.normal(0, 1e-3, N), rng.normal(-0.01, 0.001, N), np.full(N, 10.0)),
        "noisy": _res(base - 8.0, rng.normal(0.2, 0.01, N), np.full(N, 0.1)),
    }
    runs = {m: {"status": "ok", "error": None, "frames_done": N, "dir": f"s/{m}",
                "outputs": {k: f"s/{m}/{k}" for k in ("exr", "png", "flip", "relmse")}} for m in methods}
    runs["gf"] = {"status": "failed", "error": "RuntimeError: boom", "frames_done": 2, "dir": "s/gf", "outputs": {}}
    results = {"format": "denoisebench-results", "warmup": WARMUP, "created": "2026-01-01T00:00:00+00:00",
               "environment": {"device": {"device": "Test CPU", "platform_version": "OpenCL 3.0 PoCL"}},
               "display": {"text": "exposure +0 EV, clamp"}, "methods": [], "ratio": ["bmfr", "svgf"],
               "ratio_published": {"ratio": 0.56, "note": "device-dependent: published on a GPU"},
               "scenes": [{"name": "scene", "dir": "s", "width": 97, "height": 61, "frames": N,
                           "settings": {"spp": {"frame": 1, "reference": 64}},
                           "reference_noise_psnr": {"mean": 41.5}, "runs": runs,
                           "inputs": {"input": "s/input", "reference": "s/reference"}}]}
    return results, {"results": {"s": methods}}


def test_best_and_significance(data):
    (t,) = model.scene_tables(*data)
    rows = {r.method: r for r in t.rows}
    best = [m for m, r in rows.items() if r.status == "ok" and r.cells["psnr"].best]
    assert len(best) == 1 and best[0] in ("bmfr", "svgf")
    other = "svgf" if best[0] == "bmfr" else "bmfr"
    assert rows[other].cells["psnr"].not_significant
    assert not rows["noisy"].cells["psnr"].not_significant
    # flicker: closest to the reference's own value (0.001) wins: svgf at -0.01 beats bmfr at +0.02
    assert rows["svgf"].cells["flicker"].best and not rows["bmfr"].cells["flicker"].not_significant
    assert t.targets["flicker"] == pytest.approx(0.001) and model.static_runs(t.static) == [(7, 12)]
    assert t.undefined == {"tpsnr_warped": "cannot be warped"}
    assert rows["noisy"].cells["time_ms"].best
    assert rows["gf"].status == "failed" and not rows["gf"].cells


def test_markdown_is_aligned_plain_text(data):
    (t,) = model.scene_tables(*data)
    table = markdown.summary_table(t)
    lines = table.splitlines()
    assert len({len(line) for line in lines}) == 1, table  # columns line up in a terminal
    assert lines[1].startswith("|:") and "≈" in table and "**" in table
    # The ceiling is the half-vs-half PSNR + 10 log10(4).
    assert "reference noise ceiling" in lines[-1] and "47.52" in lines[-1]
    assert lines[-2].startswith("| reference (target)") and "0.0010" in lines[-2]
    assert any(line.startswith("| gf") and "failed" in line for line in lines)
    text = markdown.render(*data)
    assert "bmfr / svgf median total device time: **0.50×**" in text
    # --ratio A/B: another pair, measured in the same run.
    results, metrics = data
    text = markdown.render(dict(results, ratio=["svgf", "bmfr"]), metrics)
    assert "svgf / bmfr median total device time: **2.00×**" in text
    assert "every 4th frame" not in text
    every = {"results": {"s": {m: dict(r, flip_hdr_every=4) for m, r in metrics["results"]["s"].items()}}}
    assert "FLIP (HDR), the slowest metric, was computed on every 4th frame" in markdown.render(results, every)
    assert "RuntimeError: boom" in text


def test_html_summary_marks(data):
    from denoisebench.reports import html

    page = html.render(*data)
    assert page.count("class='best'") >= 3 and "class='ns'" in page
    assert "reference noise ceiling" in page and "0.50×" in page and "reference (target)" in page
    assert 'class="still"' in page and "camera still over frames 7-12" in page  # shaded in the plots
    assert "stroke-dasharray" in page  # the reference's flicker drawn beside the methods
    assert "<script src" not in page and "http://" not in page.replace("http://www.w3.org/2000/svg", "")


def test_line_plot_gaps_and_empty():
    s = svg.line_plot("PSNR", [("a", "#000", [0, 1, 2, 3], [1.0, None, 2.0, 3.0])], warmup=1)
    # the gap splits the series: one line, a lone point; every value a hover target with its value
    assert s.count("<polyline") == 1 and s.count('<circle cx') == 1 and s.count('class="pt"') == 3
    assert "a · frame 2: 2" in s
    assert "no data" in svg.line_plot("PSNR", [], warmup=0)


def test_baselines_do_not_set_the_plot_range():
    series = [("noisy", "#111", [0, 1, 2], [5.0, 6.0, 5.5]), ("bmfr", "#222", [0, 1, 2], [30.0, 31.0, 32.0])]
    s = svg.line_plot("PSNR", series, warmup=0, plot_id="p", clipped={"noisy"})
    assert "noisy: beyond the range (dashed)" in s and 'clip-path="url(#p-clip)"' in s
    y_ticks = [float(t) for t in re.findall(r'class="tick" x="[\d.]+" y="[\d.]+" text-anchor="end">([\d.]+)<', s)]
    assert y_ticks and min(y_ticks) >= 29  # the range is bmfr's, not stretched down to noisy
    assert "beyond the range" not in svg.line_plot("PSNR", series, warmup=0, plot_id="p")


def test_colormap_and_scales():
    ends = images.colormap(np.array([0.0, 1.0]))
    np.testing.assert_allclose(ends, images.MAGMA[[0, -1]])
    r = images.relmse_heatmap(np.array([[1e-6, 1e-4, 1e-2, 1.0, 10.0]]))
    np.testing.assert_allclose(r[0, 0], images.MAGMA[0])
    np.testing.assert_allclose(r[0, 1], images.MAGMA[0])
    np.testing.assert_allclose(r[0, 2], images.colormap(np.array(0.5)))
    np.testing.assert_allclose(r[0, 3], images.MAGMA[-1])
    np.testing.assert_allclose(r[0, 4], images.MAGMA[-1])


def test_png_roundtrip(tmp_path):
    img = np.random.default_rng(0).random((61, 97, 3))
    images.write_png(tmp_path / "x.png", img)
    assert np.array_equal(images.read_png(tmp_path / "x.png"), images.to_u8(img))
    assert [p.name for p in tmp_path.iterdir()] == ["x.png"]  # no temporary left behind


def test_tuned_parameters_are_marked_with_their_tuning_set(data):
    from denoisebench.denoisers.gf import GuidedFilter
    from denoisebench.reports import html

    results = dict(data[0])
    results["methods"] = [{"name": "gf", "params": GuidedFilter.resolve({}), "describe": GuidedFilter.describe()}]
    md = markdown.render(results, data[1])
    assert "`radius` = `3` (default tuned on moving-light, scenes/gallery.xml)" in md
    assert "`border` = `truncate`\n" in md  # published, not marked
    assert html.render(results, data[1]).count("<b>tuned on moving-light, scenes/gallery.xml</b>") == 4  # radius, eps, guide, split


def test_timing_bars_are_the_median_total_split_by_stage():
    """A sum of stage medians is not the median of the totals: the bar is the median total, its stages
    drawn as shares of it, and the label is that same median."""
    import re

    from denoisebench.reports.svg import timing_chart

    rows = [{"method": "a", "stages": {"x": 10.0, "y": 16.0}, "total": {"median": 43.3, "p95": 60.0}},
            {"method": "b", "stages": {"x": 5.0}, "total": {"median": 5.0, "p95": 5.5}}]
    svg = timing_chart(rows, width=860)
    rects = [(float(x), float(w)) for x, w in re.findall(r'<rect x="([\d.]+)" y="10" width="([\d.]+)"', svg)]
    ml, pw = 110, 860 - 110 - 150
    ticks_max = max(float(t) for t in re.findall(r'class="tick"[^>]*>([\d.]+)<', svg))
    vmax = max(60.0, ticks_max)
    assert len(rects) == 2 and rects[0][0] == pytest.approx(ml)
    assert sum(w for _, w in rects) == pytest.approx(43.3 / vmax * pw, abs=0.05)  # not (10 + 16) / vmax * pw
    assert rects[1][1] / rects[0][1] == pytest.approx(16 / 10, rel=1e-3)
    assert "43.30 ms (p95 60.00)" in svg and "median 16.000 ms" in svg
