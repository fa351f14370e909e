"""BMFR dataset layout: export/import round trip, the authors' header, their reprojection formula."""
from __future__ import annotations

import numpy as np
import pytest

from harness.cli import main as cli
from renderer.api import ensure_sequence
from renderer.bmfr import camera_position, export_bmfr, from_bmfr, import_bmfr, parse_header, to_bmfr
from renderer.errors import InputError
from renderer.exr import read_rgb
from renderer.sequence import Sequence

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def seq():
    return Sequence(ensure_sequence("pillars", size=(48, 27), frames=3, spp_ref=4, progress=False))


def test_bmfr_kernel_formula_lands_on_pixel_index(seq):
    # accumulate_noisy_data in the authors' bmfr.cl: uv = (xyzw·M).xy / w, (uv+1)/2 * size
    # minus (off.x, 1 - off.y) is the integer pixel index of the sample.
    for i in range(len(seq)):
        f = seq.frame(i)
        m, off = to_bmfr(f.world_to_clip, f.jitter)
        assert np.all((off >= 0) & (off <= 1))
        hit = f.depth > 0
        ys, xs = np.nonzero(hit)
        p = np.concatenate([f.position[hit].astype(np.float64), np.ones((len(xs), 1))], axis=1)
        flat = m.reshape(16)
        u = p @ flat[[0, 4, 8, 12]] / (p @ flat[[3, 7, 11, 15]])
        v = p @ flat[[1, 5, 9, 13]] / (p @ flat[[3, 7, 11, 15]])
        px = (u + 1) / 2 * seq.width - off[0]
        py = (v + 1) / 2 * seq.height - (1 - off[1])
        assert np.abs(px - xs).max() < 1e-3 and np.abs(py - ys).max() < 1e-3
        w2c, jit = from_bmfr(m, off)
        np.testing.assert_allclose(w2c, f.world_to_clip, atol=1e-12)
        np.testing.assert_allclose(jit, f.jitter, atol=1e-12)
        np.testing.assert_allclose(camera_position(f.world_to_clip), f.camera_position, atol=1e-9)


def test_export_import_round_trip(seq, tmp_path):
    out = export_bmfr(seq.root, tmp_path / "bmfr")
    for name in ("color", "shading_normal", "world_position", "albedo", "reference"):
        assert (out / f"{name}2.exr").is_file()
    assert read_rgb(out / "albedo1.exr").shape == (27, 48, 3)
    back = Sequence(import_bmfr(out, tmp_path / "cache"))
    assert len(back) == len(seq) and (back.width, back.height) == (seq.width, seq.height)
    for i in range(len(seq)):
        a, b = seq.frame(i, True), back.frame(i, True)
        for k in ("color", "albedo", "normal", "position", "reference"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
        np.testing.assert_allclose(b.depth, a.depth, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(b.world_to_clip, a.world_to_clip, atol=1e-12)
        np.testing.assert_allclose(b.jitter, a.jitter, atol=1e-12)
        np.testing.assert_allclose(b.camera_position, a.camera_position, atol=1e-9)
    # From the C header alone (the form the paper's data ships in): float precision.
    (out / "camera.json").unlink()
    mats, offs = parse_header((out / "camera_matrices.h").read_text())
    assert mats.shape == (3, 4, 4) and offs.shape == (3, 2)
    hdr = Sequence(import_bmfr(out, tmp_path / "cache2"))
    for i in range(len(seq)):
        np.testing.assert_allclose(hdr.camera(i)[0], seq.camera(i)[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(hdr.camera(i)[2], seq.camera(i)[2], atol=1e-7)


def test_header_in_the_authors_form():
    text = """// two frames
    float camera_matrices[2][4][4] = {
      { {1, 0, 0, 0}, {0, -1.5, 0, 0}, {0, 0, 1.0001, 1}, {0.5, -2e-1, -0.01, 3} },
      { {1, 0, 0, 0}, {0, -1.5, 0, 0}, {0, 0, 1.0001, 1}, {0.25, -0.2, -0.01, 3.5f} },
    };
    float pixel_offsets[2][2] = { {0.5f, 0.5f}, {0.25f, 0.666667f} };
    """
    m, o = parse_header(text)
    assert m[0, 3, 1] == -0.2 and m[1, 3, 3] == 3.5 and o[1, 1] == 0.666667
    with pytest.raises(InputError, match="pixel_offsets"):
        parse_header(text.replace("{0.25f, 0.666667f}", "{0.25f}"))


def test_import_errors_exit_2(tmp_path, capsys):
    assert cli(["import-bmfr", str(tmp_path / "nope")]) == 2
    assert cli(["import-bmfr", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "color0.exr" in err[1]
    (tmp_path / "color0.exr").write_bytes(b"junk")
    assert cli(["import-bmfr", str(tmp_path)]) == 2
    assert "camera data" in capsys.readouterr().err
    assert cli(["export-bmfr", str(tmp_path / "nothing"), str(tmp_path / "o")]) == 2
