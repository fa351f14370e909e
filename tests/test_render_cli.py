"""`denoisebench scenes|render`: output, cache reuse, and bad input (one line, exit 2)."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from denoisebench.harness.cli import main as cli

REPO = Path(__file__).resolve().parents[1]


def test_scenes_lists_one_line_each(capsys):
    assert cli(["scenes"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    names = [ln.split(":")[0] for ln in lines]
    assert names[:3] == ["cornell", "room", "pillars"] and len(names) == len(set(names))


@pytest.mark.slow
def test_render_prints_path_and_reuses_cache(tmp_path, capsys):
    args = ["render", "cornell", "--preset", "smoke", "--frames", "2", "--size", "40x24", "--spp-ref", "4",
            "--cache", str(tmp_path), "--quiet"]
    assert cli(args) == 0
    path = Path(capsys.readouterr().out.strip())
    assert (path / "manifest.json").is_file() and path.parent == tmp_path
    stamp = (path / "frames" / "0000.exr").stat().st_mtime_ns
    assert cli(args) == 0
    assert Path(capsys.readouterr().out.strip()) == path
    assert (path / "frames" / "0000.exr").stat().st_mtime_ns == stamp


def _bad(tmp_path):
    bad_path = tmp_path / "bad.json"
    bad_path.write_text('{"keyframes": [{"time": 0, "position": [0, 0], "target": [0, 0, 0]}]}')
    nomesh = tmp_path / "nomesh"
    nomesh.mkdir()
    shutil.copy(REPO / "scenes" / "gallery.xml", nomesh / "gallery.xml")
    broken = tmp_path / "broken.xml"
    broken.write_text("<scene version='3.0.0'><shape type='sphere'>")
    plugin = tmp_path / "plugin.xml"
    plugin.write_text("<scene version='3.0.0'><shape type='nosuchshape'/></scene>")
    return [
        (["nosuchscene"], "unknown scene 'nosuchscene'"),
        ([str(broken), "--camera-path", str(REPO / "scenes" / "gallery.camera.toml")], "malformed XML"),
        ([str(plugin), "--camera-path", str(REPO / "scenes" / "gallery.camera.toml"), "--size", "8x8"],
         "Mitsuba cannot load the scene"),
        ([str(tmp_path / "missing.xml")], "missing.xml: scene file not found"),
        ([str(nomesh / "gallery.xml")], "icosphere.obj"),
        (["cornell", "--camera-path", str(bad_path)], "position"),
        (["cornell", "--camera-path", str(tmp_path / "nope.toml")], "camera path file not found"),
        (["cornell", "--spp-ref", "0"], "reference spp"),
        (["cornell", "--size", "0x10"], "size"),
        (["cornell", "--size", "big"], "size"),
        (["cornell", "--frames", "0"], "frame count"),
        (["cornell", "--max-depth", "0"], "max depth"),
        (["cornell", "--seed", "-1"], "seed"),
    ]


def test_bad_input_one_line_exit_2(tmp_path, capsys):
    for extra, expect in _bad(tmp_path):
        rc = cli(["render", *extra, "--cache", str(tmp_path / "c"), "--quiet"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, extra
        assert len(err) == 1 and expect in err[0] and "Traceback" not in err[0], (extra, err)
    assert not (tmp_path / "c").exists() or not list((tmp_path / "c").rglob("*.exr"))


def test_bad_input_through_the_console_script(tmp_path):
    r = subprocess.run([sys.executable, "-m", "denoisebench.harness", "render", "nosuchscene"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "unknown scene" in r.stderr


@pytest.mark.slow
def test_builtin_scene_with_user_camera_path(tmp_path, capsys):
    f = tmp_path / "path.json"
    f.write_text('{"fps": 24, "keyframes": [{"time": 0, "position": [0, 0.2, 3.0], "target": [0, 0, 0]}]}')
    assert cli(["render", "cornell", "--camera-path", str(f), "--frames", "2", "--size", "16x9", "--spp-ref", "2",
                "--cache", str(tmp_path / "c"), "--quiet"]) == 0
    from denoisebench.core.sequence import Sequence

    seq = Sequence(Path(capsys.readouterr().out.strip()))
    m = seq.manifest
    assert m["camera_path"]["source"] == str(f) and m["camera_path"]["fps"] == 24
    assert m["frames"][1]["time"] == pytest.approx(1 / 24)
    assert m["frames"][0]["fov_x"] == pytest.approx(48.0)  # the scene's own fov
    assert m["frames"][0]["camera_position"] == [0, 0.2, 3.0]
