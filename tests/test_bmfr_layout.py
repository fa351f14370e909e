"""BMFR dataset layout: export/import round trip, the authors' header, their reprojection formula."""
from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from denoisebench.core.conventions import DEMOD_EPS, NORMAL_LIMIT
from denoisebench.denoisers.stages import Temporal
from denoisebench.harness.cli import main as cli
from denoisebench.renderer.api import ensure_sequence
from denoisebench.core.bmfr_dataset import (albedo_term, c_float, camera_position, export_bmfr, from_bmfr, header_text, import_bmfr,
                           parse_header, parse_limits, to_bmfr)
from denoisebench.core.errors import InputError
from denoisebench.core.exr import read_rgb
from denoisebench.core.sequence import Sequence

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


def export(seq, out):
    return export_bmfr(seq.root, out)


def test_export_import_round_trip(seq, tmp_path):
    out = export(seq, tmp_path / "bmfr")
    for name in ("color", "shading_normal", "world_position", "albedo", "reference", "radiance", "emission",
                 "direct", "indirect"):
        assert (out / f"{name}2.exr").is_file()
    assert read_rgb(out / "albedo1.exr").shape == (27, 48, 3)
    for i in range(len(seq)):
        # The authors' colour input is demodulated by the denoisers' albedo term.
        f = seq.frame(i)
        term = np.where((f.albedo == 0).all(-1, keepdims=True), 1.0, np.maximum(f.albedo, DEMOD_EPS))
        np.testing.assert_array_equal(albedo_term(f.albedo, DEMOD_EPS), term.astype(np.float32))
        np.testing.assert_array_equal(read_rgb(out / f"color{i}.exr"), (f.color / term.astype(np.float32)))
        np.testing.assert_array_equal(read_rgb(out / f"radiance{i}.exr"), f.color)
    back = Sequence(import_bmfr(out, tmp_path / "cache", albedo_eps=DEMOD_EPS))
    assert len(back) == len(seq) and (back.width, back.height) == (seq.width, seq.height)
    assert back.channels == seq.channels == ("emission", "direct", "indirect")
    for i in range(len(seq)):
        a, b = seq.frame(i, True), back.frame(i, True)
        for k in ("color", "albedo", "normal", "position", "reference", "emission", "direct", "indirect"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
        np.testing.assert_allclose(b.depth, a.depth, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(b.world_to_clip, a.world_to_clip, atol=1e-12)
        np.testing.assert_allclose(b.jitter, a.jitter, atol=1e-12)
        np.testing.assert_allclose(b.camera_position, a.camera_position, atol=1e-9)
    # From the C header and demodulated colour alone (the form the paper's data ships in):
    # float precision (remodulation inverts the demodulation to within 1 ulp).
    (out / "camera.json").unlink()
    for i in range(len(seq)):
        for k in ("radiance", "emission", "direct", "indirect"):
            (out / f"{k}{i}.exr").unlink()
    mats, offs = parse_header((out / "camera_matrices.h").read_text())
    assert mats.shape == (3, 4, 4) and offs.shape == (3, 2)
    hdr = Sequence(import_bmfr(out, tmp_path / "cache2", albedo_eps=DEMOD_EPS))
    assert hdr.channels == () and hdr.frame(0).direct is None
    for i in range(len(seq)):
        np.testing.assert_allclose(hdr.camera(i)[0], seq.camera(i)[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(hdr.camera(i)[2], seq.camera(i)[2], atol=1e-7)
        c, ref = hdr.frame(i).color, seq.frame(i).color
        np.testing.assert_allclose(c, ref, rtol=2.4e-7, atol=0)


def test_cli_round_trip_and_limits(seq, tmp_path, capsys, runtime):
    """The export writes the limits the denoisers' shared reprojection applies to the sequence."""
    out = tmp_path / "bmfr"
    assert cli(["export-bmfr", str(seq.root), str(out)]) == 0
    assert cli(["import-bmfr", str(out), "--cache", str(tmp_path / "cache")]) == 0
    back = Sequence(capsys.readouterr().out.strip().splitlines()[-1])
    for i in range(len(seq)):
        np.testing.assert_array_equal(back.frame(i).color, seq.frame(i).color)
    lim = parse_limits((out / "camera_matrices.h").read_text())
    t = Temporal(runtime, seq.width, seq.height)
    t.load(seq.frame(0))
    assert lim["normal_limit_squared"] == NORMAL_LIMIT == t.normal_limit
    assert lim["position_limit_squared"] == pytest.approx(t.pos_limit, rel=1e-6)
    assert lim["position_limit_squared"] > 0


def test_c_float_literals():
    assert [c_float(v) for v in (0, -0.0, 1, 2.5, 1e-5, 3e38)] == ["0.0f", "-0.0f", "1.0f", "2.5f", "9.99999975e-06f",
                                                                    "3.00000001e+38f"]
    with pytest.raises(ValueError):
        c_float(float("inf"))


@pytest.mark.skipif(not (shutil.which("c++") or shutil.which("g++")), reason="no C++ compiler")
def test_header_compiles_and_holds_the_values(tmp_path):
    rng = np.random.default_rng(3)
    mats = rng.normal(size=(2, 4, 4))
    mats[0, 0, 1] = 0.0  # zeros used to be printed as `0f`, which is not C
    mats[1, 2, 3] = 1.0
    offs = np.array([[0.5, 0.25], [0.0, 1.0]])
    (tmp_path / "camera_matrices.h").write_text(header_text(mats, offs, 0.0016, 0.25))
    (tmp_path / "t.cpp").write_text(
        '#include <cstdio>\n#include "camera_matrices.h"\nint main() {\n'
        '  printf("%.9g %.9g\\n", position_limit_squared, normal_limit_squared);\n'
        '  for (int f = 0; f < 2; ++f) {\n'
        '    for (int i = 0; i < 16; ++i) printf("%.9g\\n", camera_matrices[f][i / 4][i % 4]);\n'
        '    printf("%.9g %.9g\\n", pixel_offsets[f][0], pixel_offsets[f][1]);\n  }\n  return 0;\n}\n')
    cxx = shutil.which("c++") or shutil.which("g++")
    r = subprocess.run([cxx, "-std=c++11", "-Wall", "-Werror", "-o", str(tmp_path / "t"), str(tmp_path / "t.cpp")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    vals = np.array(subprocess.run([str(tmp_path / "t")], capture_output=True, text=True, check=True)
                    .stdout.split(), dtype=np.float64)
    want = [0.0016, 0.25]
    for f in range(2):
        want += list(mats[f].reshape(16)) + list(offs[f])
    np.testing.assert_array_equal(vals.astype(np.float32), np.array(want, np.float32))


def test_header_in_the_authors_form():
    text = """// two frames
    float camera_matrices[2][4][4] = {
      { {1, 0, 0, 0}, {0, -1.5, 0, 0}, {0, 0, 1.0001, 1}, {0.5, -2e-1, -0.01, 3} },
      { {1, 0, 0, 0}, {0, -1.5, 0, 0}, {0, 0, 1.0001, 1}, {0.25, -0.2, -0.01, 3.5f} },
    };
    float pixel_offsets[2][2] = { {0.5f, 0.5f}, {0.25f, 0.666667f} };
    """
    m, o = parse_header(text)
    assert parse_limits(text) == {}
    assert parse_limits("const float position_limit_squared = 0.0016f; float normal_limit_squared=.25;") == {
        "position_limit_squared": 0.0016, "normal_limit_squared": 0.25}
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
