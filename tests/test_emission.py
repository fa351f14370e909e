"""Directly visible emitters: the emission is taken out before every filter and added back after it.

The scene is written here: a Cornell box in millimetres (556 mm across) whose ceiling light is in view of
a still camera. Filtering the emission smears it into BMFR's blocks and rings GF; taken out at the pass
boundary, every filter beats temporal accumulation alone and the emitter's pixels are the reference's."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

from denoisebench.harness import cli
from denoisebench.renderer import api
from denoisebench.core.exr import read_rgb
from denoisebench.core.sequence import Sequence

W, H, FRAMES, WARMUP = 192, 108, 10, 4
FILTERS = ("bmfr", "svgf", "gf")
# Measured on this scene (192x108, 10 frames, 64 spp): bmfr +4.49 dB over accumulate, svgf +4.73, gf
# +5.01 with the emission outside the filters; bmfr -9.78 dB with it filtered.
MARGIN_DB = 3.0
# RMS error on the emitter's inner pixels over the reference's own noise there (from its halves);
# measured 0.99 (bmfr), 1.52 (svgf), 1.25 (gf) outside the filters, 35-579 filtered.
EMITTER_NOISE_RATIO = 2.0

BOX = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="60"/>
    <transform name="to_world"><lookat origin="278, 300, -700" target="278, 330, 278" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="36"/></film>
  </sensor>
  <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.73, 0.73, 0.69"/></bsdf>
  <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.63, 0.065, 0.05"/></bsdf>
  <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.14, 0.45, 0.09"/></bsdf>
  <shape type="rectangle"><transform name="to_world"><scale value="278"/><rotate x="1" angle="-90"/>
    <translate value="278, 0, 278"/></transform><ref id="white"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale value="278"/><rotate x="1" angle="90"/>
    <translate value="278, 556, 278"/></transform><ref id="white"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale value="278"/><rotate y="1" angle="180"/>
    <translate value="278, 278, 556"/></transform><ref id="white"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale value="278"/><rotate y="1" angle="-90"/>
    <translate value="556, 278, 278"/></transform><ref id="red"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale value="278"/><rotate y="1" angle="90"/>
    <translate value="0, 278, 278"/></transform><ref id="green"/></shape>
  <shape type="cube"><transform name="to_world"><scale value="80, 160, 80"/><rotate y="1" angle="20"/>
    <translate value="370, 160, 360"/></transform><ref id="white"/></shape>
  <shape type="cube"><transform name="to_world"><scale value="80"/><rotate y="1" angle="-20"/>
    <translate value="180, 80, 200"/></transform><ref id="white"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale value="65, 55, 1"/><rotate x="1" angle="90"/>
    <translate value="278, 555, 278"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.8, 0.8"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="17, 12, 4"/></emitter></shape>
</scene>
"""


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    d = tmp_path_factory.mktemp("emitter")
    xml = d / "box_mm.xml"
    xml.write_text(BOX)
    root = api.ensure_sequence(str(xml), "quick", frames=FRAMES, size=(W, H), progress=False, cache_dir=d / "cache")
    return d, Sequence(root)


def _run(d, seq, name, denoisers, *extra):
    out = d / name
    rc = cli.main(["run", "--sequence", str(seq.root), "--denoisers", ",".join(denoisers), "--warmup", str(WARMUP),
                   "--out", str(out), "--no-progress", "--no-reuse", *extra])
    assert rc == 0
    results = json.loads((out / "results.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())["results"][results["scenes"][0]["dir"]]
    return out / results["scenes"][0]["dir"], results, {m: r["summary"]["psnr"]["mean"] for m, r in metrics.items()}


def _emitter_ratio(seq, folder) -> float:
    """RMS error of the output on the emitter's inner pixels over the reference's own noise there."""
    mask = np.ones((seq.height, seq.width), bool)
    for i in range(len(seq)):
        mask &= seq.frame(i).emission.max(-1) > 0
    mask = binary_erosion(mask)  # the edges alias at 1 spp whatever a method does
    assert mask.sum() >= 20
    err = noise = 0.0
    for i in range(WARMUP, len(seq)):
        ha, hb = seq.reference_halves(i)
        err += float(((read_rgb(folder / "exr" / f"{i:04d}.exr") - seq.reference(i))[mask] ** 2).mean())
        noise += float((((ha - hb) / 2)[mask] ** 2).mean())
    return (err / noise) ** 0.5


def test_visible_emitter_every_filter_beats_accumulation(box):
    d, seq = box
    assert seq.channels == ("emission", "direct", "indirect")
    folder, results, psnr = _run(d, seq, "separate", ("accumulate",) + FILTERS)
    assert results["emission"] == "separate"
    for m in FILTERS:
        assert psnr[m] >= psnr["accumulate"] + MARGIN_DB, (m, psnr)
        assert _emitter_ratio(seq, folder / m) <= EMITTER_NOISE_RATIO, m
    # The published filters' own behaviour stays reachable, and is what the test guards against.
    folder, results, filt = _run(d, seq, "filter", ("accumulate", "bmfr"), "--emission", "filter")
    assert results["emission"] == "filter" and "--emission filter" in results["command"]
    assert filt["bmfr"] < filt["accumulate"] and _emitter_ratio(seq, folder / "bmfr") > 10 * EMITTER_NOISE_RATIO
    md = (folder.parent / "report.md").read_text()
    assert "Emission: filtered with the rest" in md
