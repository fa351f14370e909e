"""Quality thresholds of every denoiser, in one place, from one smoke-preset run of the real pipeline.

The run goes through harness.pipeline.execute, the code path of `denoisebench run`,
on two built-in scenes (smoke preset: 128x72, 13 frames, 32-spp references; the
summaries leave out the first 5 frames as warm-up, so 8 are scored). Each denoiser has its own threshold per
scene on PSNR, SSIM and tPSNR: the measured mean after warm-up less a small margin.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from denoisebench.harness.config import RunConfig
from denoisebench.harness.pipeline import execute

pytestmark = pytest.mark.slow

SCENES = ("cornell", "room")
BASELINES = ("noisy", "accumulate")
METRICS = ("psnr", "ssim", "tpsnr")

# Measured (PoCL CPU, smoke preset of 13 frames, 2026-12-18 14:37 UTC, camera still over frames 4-11,
# SVGF/GF with the direct/indirect split and GF's tuned defaults, emission outside the filters), means
# after warm-up:
#                      cornell                      room
#                PSNR    SSIM    tPSNR       PSNR    SSIM    tPSNR
#   noisy       21.33   0.4005   18.64      20.51   0.3563   17.37
#   accumulate  27.75   0.6607   27.53      22.73   0.4579   20.14
#   bmfr        33.29   0.8587   32.39      25.49   0.7066   27.69
#   svgf        34.27   0.8716   32.38      29.39   0.7727   27.70
#   gf          34.48   0.8736   32.37      29.00   0.7640   27.69
MEASURED = {
    "cornell": {"bmfr": (33.2897, 0.8587, 32.3872), "svgf": (34.2708, 0.8716, 32.3786),
                "gf": (34.4802, 0.8736, 32.3665)},
    "room": {"bmfr": (25.4878, 0.7066, 27.6864), "svgf": (29.3895, 0.7727, 27.7018),
             "gf": (29.0042, 0.7640, 27.6895)},
}
# Small margins below the measurement: the run is deterministic (fixed seeds, one device), so a
# method that loses more than this on one scene and metric has changed.
MARGIN = {"psnr": 0.3, "ssim": 0.005, "tpsnr": 0.3}
THRESHOLDS = {scene: {m: {k: v - MARGIN[k] for k, v in zip(METRICS, vals)} for m, vals in ms.items()}
              for scene, ms in MEASURED.items()}
# And every denoiser beats both baselines' PSNR on every scene by at least this (the smallest measured
# lead is bmfr's +2.76 dB over accumulate on room).
BASELINE_LEAD_DB = 2.0


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("quality") / "run"
    methods = list(BASELINES) + list(MEASURED["cornell"])
    execute(RunConfig(scenes=list(SCENES), denoisers=methods, preset="smoke", out=out, progress=False, reuse=False))
    results = json.loads((out / "results.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())["results"]
    return results, metrics, out


def _psnr(metrics, scene, method):
    return metrics[scene][method]["summary"]["psnr"]["mean"]


def test_every_method_ran(smoke):
    results = smoke[0]
    for scene in results["scenes"]:
        bad = {m: r["error"] for m, r in scene["runs"].items() if r["status"] != "ok"}
        assert not bad, f"{scene['name']}: {bad}"


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("method", list(MEASURED["cornell"]))
def test_quality_per_scene(smoke, scene, method, metric):
    got = smoke[1][scene][method]["summary"][metric]["mean"]
    need = THRESHOLDS[scene][method][metric]
    assert got >= need, f"{method} on {scene}: {metric} {got:.4f}, threshold {need:.4f} (measured minus {MARGIN[metric]})"


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("method", list(MEASURED["cornell"]))
def test_psnr_beats_baselines(smoke, scene, method):
    got = _psnr(smoke[1], scene, method)
    for b in BASELINES:
        base = _psnr(smoke[1], scene, b)
        assert got >= base + BASELINE_LEAD_DB, f"{method} on {scene}: {got:.2f} dB, {b} {base:.2f} dB"


def test_both_reports_written(smoke):
    results, metrics = smoke[0], smoke[1]
    assert set(metrics) == {s["dir"] for s in results["scenes"]}
    out = smoke[2]
    assert (out / "report.html").is_file() and (out / "report.md").is_file()


RECORDED = json.loads((Path(__file__).parent / "data" / "smoke_values.json").read_text())
# Relative tolerance of the comparison with the recorded values. On the machine that recorded them the
# values are reproduced exactly (the run is deterministic); another CPU model compiles the kernels for
# other vector units, which may round differently.
RECORDED_RTOL = 1e-3


def test_every_metric_equals_the_values_recorded_before_the_pass_rewrite(smoke):
    """Every summary metric of every method on both scenes is what the code gave before the denoisers were
    rebuilt from declared passes (tests/data/smoke_values.json, its commit in `recorded`)."""
    metrics = smoke[1]
    diffs = []
    for scene, methods in RECORDED["values"].items():
        for method, values in methods.items():
            for key, want in values.items():
                got = metrics[scene][method]["summary"].get(key, {}).get("mean")
                if got is None or abs(got - want) > RECORDED_RTOL * max(abs(want), 1e-3):
                    diffs.append(f"{scene} {method} {key}: {got} (recorded {want})")
    assert not diffs, "\n".join(diffs)
