"""Scene XML as Mitsuba reads it: clip planes, <include>, <default>; byte-identical files; size limits."""
from __future__ import annotations

import numpy as np
import OpenImageIO as oiio
import pytest

from denoisebench.harness.cli import main as cli
from denoisebench.renderer.api import ensure_sequence
from denoisebench.core.errors import InputError
from denoisebench.renderer.scene_spec import cache_key, resolve_scene
from denoisebench.renderer.settings import Settings
from denoisebench.core.sequence import Sequence, frame_path

TINY = dict(size=(48, 27), frames=1, spp_ref=8, progress=False, seed=4)


def _room(scale: float, sensor_extra: str = "") -> str:
    """A metre-scale room (back wall 4 m from the camera) with every length multiplied by `scale`.

    Area lights only: radiance does not change when the whole scene is scaled.
    """
    k = scale
    return f"""<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="50"/>{sensor_extra}
    <transform name="to_world"><lookat origin="0, {1 * k}, {3 * k}" target="0, {1 * k}, 0" up="0, 1, 0"/></transform>
  </sensor>
  <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.7"/></bsdf>
  <shape type="rectangle">
    <transform name="to_world"><scale value="{2 * k}"/><rotate x="1" angle="-90"/></transform><ref id="white"/>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="{2 * k}"/><translate y="{1 * k}" z="{-1 * k}"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.5, 0.3"/></bsdf>
  </shape>
  <shape type="cube">
    <transform name="to_world"><scale value="{0.3 * k}"/><translate x="{0.4 * k}" y="{0.3 * k}"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.3, 0.2"/></bsdf>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="{0.5 * k}"/><rotate x="1" angle="90"/><translate y="{2.5 * k}"/></transform>
    <emitter type="area"><rgb name="radiance" value="12"/></emitter>
  </shape>
</scene>
"""


def test_millimetre_scene_renders_like_the_metre_scene(tmp_path):
    # The mm version's back wall is 4000 units away: fixed clip planes (1000) dropped it.
    (tmp_path / "m.xml").write_text(_room(1.0))
    (tmp_path / "mm.xml").write_text(_room(1000.0))
    m = Sequence(ensure_sequence(str(tmp_path / "m.xml"), cache_dir=tmp_path / "c", **TINY))
    mm = Sequence(ensure_sequence(str(tmp_path / "mm.xml"), cache_dir=tmp_path / "c", **TINY))
    a, b = m.frame(0, with_reference=True), mm.frame(0, with_reference=True)
    hit_a, hit_b = a.depth > 0, b.depth > 0
    assert hit_a.mean() > 0.95 and np.mean(hit_a != hit_b) < 0.01
    both = hit_a & hit_b
    np.testing.assert_allclose(b.depth[both], 1000 * a.depth[both], rtol=1e-3)
    np.testing.assert_allclose(b.position[both], 1000 * a.position[both], atol=2.0)  # mm: 2 mm in a 4 m room
    assert np.mean(np.abs(b.albedo - a.albedo)) < 1e-3
    assert np.mean(np.abs(b.normal[both] - a.normal[both])) < 1e-3
    # Same seeds: equal within the reference's own noise (the two halves' difference).
    ha, hb = m.reference_halves(0)
    noise = np.mean(np.abs(ha - hb))
    assert np.mean(np.abs(b.reference - a.reference)) < noise
    assert mm.manifest["camera"]["far"] == pytest.approx(1000 * m.manifest["camera"]["far"], rel=1e-6)
    assert m.manifest["camera"]["clip_source"] == "bounding box"


def test_sensor_clip_planes_are_used_and_misses_warned(tmp_path, capfd):
    clip = '\n    <float name="near_clip" value="0.5"/><float name="far_clip" value="2.5"/>'
    (tmp_path / "clipped.xml").write_text(_room(1.0, clip))
    seq = Sequence(ensure_sequence(str(tmp_path / "clipped.xml"), cache_dir=tmp_path / "c", **TINY))
    cam = seq.manifest["camera"]
    assert (cam["near"], cam["far"], cam["clip_source"]) == (0.5, 2.5, "scene sensor")
    f = seq.frame(0)
    assert (f.depth == 0).mean() > 0.5 and f.depth.max() <= 2.5
    err = capfd.readouterr().err
    assert "warning" in err and "of frame 0's pixels miss the scene" in err and "0.5 to 2.5" in err


def _write_include_scene(d):
    (d / "meshes").mkdir()
    (d / "meshes" / "tri.obj").write_text("v -1 0 -1\nv 1 0 -1\nv 0 2 -1\nf 1 2 3\n")
    (d / "parts").mkdir()
    (d / "parts" / "camera.xml").write_text(
        '<scene version="3.0.0"><sensor type="perspective"><float name="fov" value="$fov"/>'
        '<transform name="to_world"><lookat origin="0, 1, 4" target="0, 1, 0" up="0, 1, 0"/></transform>'
        '</sensor></scene>')
    (d / "parts" / "mat.xml").write_text(
        '<scene version="3.0.0"><bsdf type="diffuse" id="m"><rgb name="reflectance" value="0.5"/></bsdf></scene>')
    (d / "main.xml").write_text(
        '<scene version="3.0.0"><default name="fov" value="35"/><default name="mesh" value="meshes/tri.obj"/>'
        '<default name="fov" value="90"/>'
        '<include filename="parts/camera.xml"/><include filename="parts/mat.xml"/>'
        '<shape type="obj"><string name="filename" value="$mesh"/><ref id="m"/></shape>'
        '<emitter type="constant"><rgb name="radiance" value="1"/></emitter></scene>')


def test_include_and_default_resolve_like_mitsuba(tmp_path):
    _write_include_scene(tmp_path)
    spec = resolve_scene(str(tmp_path / "main.xml"))
    # The sensor inside the include gives the camera; the first <default> of a name wins.
    assert spec.xml_fov == (35.0, None)
    np.testing.assert_allclose(spec.camera.keyframes[0].position, [0, 1, 4])
    assert set(spec.identity["includes"]) == {"parts/camera.xml", "parts/mat.xml"}
    assert set(spec.identity["files"]) == {"meshes/tri.obj"}
    seq = Sequence(ensure_sequence(str(tmp_path / "main.xml"), cache_dir=tmp_path / "c", **TINY))
    assert seq.manifest["frames"][0]["fov_x"] == pytest.approx(35)
    assert (seq.frame(0).depth > 0).any()
    # Editing an included BSDF or the mesh a $parameter names is a new sequence.
    s = Settings(48, 27, 1, 8)
    keys = {cache_key(spec, s, "v", "var")}
    (tmp_path / "parts" / "mat.xml").write_text((tmp_path / "parts" / "mat.xml").read_text().replace("0.5", "0.6"))
    keys.add(cache_key(resolve_scene(str(tmp_path / "main.xml")), s, "v", "var"))
    (tmp_path / "meshes" / "tri.obj").write_text("v -1 0 -1\nv 1 0 -1\nv 0 3 -1\nf 1 2 3\n")
    keys.add(cache_key(resolve_scene(str(tmp_path / "main.xml")), s, "v", "var"))
    assert len(keys) == 3


def test_undefined_parameter_and_missing_include_are_one_line(tmp_path, capsys):
    (tmp_path / "a.xml").write_text('<scene version="3.0.0"><shape type="obj">'
                                    '<string name="filename" value="$nope"/></shape></scene>')
    (tmp_path / "b.xml").write_text('<scene version="3.0.0"><include filename="gone.xml"/></scene>')
    with pytest.raises(InputError, match=r"undefined parameter.*\$nope"):
        resolve_scene(str(tmp_path / "a.xml"))
    assert cli(["render", str(tmp_path / "b.xml"), "--cache", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "included file not found" in err[0] and "gone.xml" in err[0]


def test_identical_inputs_give_identical_exr_bytes(tmp_path):
    a = ensure_sequence("cornell", cache_dir=tmp_path / "a", **TINY)
    b = ensure_sequence("cornell", cache_dir=tmp_path / "b", **TINY)
    assert frame_path(a, 0).read_bytes() == frame_path(b, 0).read_bytes()
    inp = oiio.ImageInput.open(str(frame_path(a, 0)))
    names = [x.name for x in inp.spec().extra_attribs]
    inp.close()
    assert "DateTime" not in names


def test_size_that_cannot_fit_in_memory_is_refused(tmp_path, capsys):
    with pytest.raises(InputError, match=r"needs about .*TB of memory \(\d+ bytes per pixel\)"):
        Settings(100000, 100000, 1, 4).validate()
    Settings(1, 1, 1, 4).validate()
    assert cli(["render", "cornell", "--size", "100000x100000", "--cache", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be rendered here" in err[0]
    assert not any(tmp_path.iterdir())


def test_a_mesh_naming_any_file_loads_as_mitsuba_does_but_prints_none_of_it(tmp_path, capsys):
    # Mitsuba's semantics stay (an absolute mesh path is read), but its error quotes the file's first line:
    # that is withheld, while the names taken from the XML itself remain.
    secret = tmp_path / "elsewhere" / "notes.ply"
    secret.parent.mkdir()
    secret.write_text("root:x:0:0:secret-token\n")
    xml = tmp_path / "s.xml"
    xml.write_text('<scene version="3.0.0"><sensor type="perspective"><transform name="to_world">'
                   '<lookat origin="0,0,3" target="0,0,0" up="0,1,0"/></transform></sensor>'
                   f'<shape type="ply"><string name="filename" value="{secret}"/></shape></scene>')
    assert cli(["render", str(xml), "--cache", str(tmp_path / "c"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "secret-token" not in err[0] and "root:x" not in err[0]
    assert '"ply"' in err[0] and "notes.ply" in err[0] and "(file content withheld)" in err[0]
