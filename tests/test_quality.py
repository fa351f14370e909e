"""Quality thresholds of every denoiser, in one place, from one smoke-preset run of the real pipeline.

The run goes through harness.pipeline.execute, the code path of `denoisebench run`,
on two built-in scenes (smoke preset: 128x72, 8 frames, 32-spp references; the
summaries leave out the first 5 frames as warm-up). Each threshold is
"mean PSNR after warm-up >= baseline's + margin", per scene.
"""
from __future__ import annotations

import json

import pytest

from harness.pipeline import RunConfig, execute

pytestmark = pytest.mark.slow

SCENES = ("cornell", "room")
BASELINES = ("noisy", "accumulate")

# method: {baseline: margin in dB}: mean PSNR after warm-up must be >= the baseline's + margin on every
# scene. Measured (PoCL CPU, smoke preset, 2026-12-15 04:50 UTC; camera still over frames 4-7, so
# the summarised frames 5-7 are a static hold; svgf with its direct/indirect split, gf with the
# defaults tuned on moving-light + gallery), mean PSNR after warm-up in dB:
#              cornell   room
#   noisy       21.32    20.23
#   accumulate  27.36    22.20
#   bmfr        33.16    25.32   -> +11.84 / +5.09 over noisy, +5.80 / +3.12 over accumulate
#   svgf        34.22    29.20   -> +12.90 / +8.97 over noisy, +6.87 / +7.00 over accumulate
#   gf          34.42    28.69   -> +13.10 / +8.47 over noisy, +7.06 / +6.50 over accumulate
# Each margin is the smaller measured one less about 0.8 dB.
THRESHOLDS = {
    "bmfr": {"noisy": 4.3, "accumulate": 2.3},
    "svgf": {"noisy": 8.2, "accumulate": 6.1},
    "gf": {"noisy": 7.7, "accumulate": 5.7},
}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("quality") / "run"
    methods = list(BASELINES) + list(THRESHOLDS)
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
@pytest.mark.parametrize("method, baseline", [(m, b) for m, t in THRESHOLDS.items() for b in t if t[b] is not None])
def test_psnr_beats_baseline(smoke, scene, method, baseline):
    metrics = smoke[1]
    margin = THRESHOLDS[method][baseline]
    got, base = _psnr(metrics, scene, method), _psnr(metrics, scene, baseline)
    assert got >= base + margin, f"{method} on {scene}: {got:.2f} dB, {baseline} {base:.2f} dB, need +{margin} dB"


def test_both_reports_written(smoke):
    results, metrics = smoke[0], smoke[1]
    assert set(metrics) == {s["dir"] for s in results["scenes"]}
    out = smoke[2]
    assert (out / "report.html").is_file() and (out / "report.md").is_file()
