"""--ref-ceiling, the hd preset and the render time estimate (smoke-size renders)."""
from __future__ import annotations

import json

import pytest

from denoisebench.renderer import api, presets, reference, settings


@pytest.fixture(autouse=True)
def _small_chunks(monkeypatch):
    monkeypatch.setattr(settings, "MAX_WAVEFRONT", 64 * 36 * 2)  # 2 spp per chunk


def _manifest(root):
    return json.loads((root / "manifest.json").read_text())


def test_ref_ceiling_stops_early_and_caps_at_spp(tmp_path):
    kw = dict(cache_dir=tmp_path, frames=1, size=(64, 36), spp_ref=16, progress=False)
    low = api.ensure_sequence("cornell", "smoke", ref_ceiling=10.0, **kw)
    f = _manifest(low)["frames"][0]
    # Reached after the first chunk of each half: with a ceiling a chunk is at most 1/8 of a half
    # (settings.CEILING_CHECKS), 1 spp here, so 1 + 1 of the 16 spp.
    assert f["reference_spp"] == [1, 1] and f["reference_psnr_estimate"] >= 10.0
    high = api.ensure_sequence("cornell", "smoke", ref_ceiling=99.0, **kw)
    g = _manifest(high)["frames"][0]
    assert "reference_spp" not in g and g["reference_psnr_estimate"] < 99.0  # the spp cap
    plain = api.ensure_sequence("cornell", "smoke", **kw)
    assert len({low.name, high.name, plain.name}) == 3  # the ceiling is part of the cache key
    # Not reached, the reference has every sample: the plain one's count, in smaller chunks.
    assert _manifest(high)["spp"]["reference_halves"] == _manifest(plain)["spp"]["reference_halves"] == [8, 8]
    assert _manifest(high)["spp"]["reference_chunk"] == 1 and _manifest(plain)["spp"]["reference_chunk"] == 2


def test_bad_ref_ceiling_is_input_error():
    from denoisebench.core.errors import InputError

    with pytest.raises(InputError, match="reference ceiling"):
        api.settings_for("smoke", ref_ceiling=-3)


def test_estimate_printed_before_a_long_render(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(reference._Estimate, "MIN_S", 0.0)
    api.ensure_sequence("cornell", "smoke", cache_dir=tmp_path, frames=2, size=(64, 36), spp_ref=8, progress=False)
    err = capsys.readouterr().err
    assert err.count("to go") == 1 and "first reference chunk" in err and "for 2 spp" in err


def test_hd_preset():
    p = presets.get("hd")
    assert (p.width, p.height, p.frames, p.spp_ref) == (1280, 720, 30, 64)
