"""glTF 2.0 import: a file the test writes itself, the classic scenes, and every kind of bad input."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from denoisebench.harness.cli import main as cli
from denoisebench.renderer.api import ensure_sequence
from denoisebench.renderer.camera import project
from denoisebench.core.sequence import Sequence
from denoisebench.scenes.classic import CLASSIC, scene_dir
from test_render import _check_projection

pytestmark = pytest.mark.slow
TINY = dict(size=(128, 72), frames=2, spp_ref=8, progress=False)
# Texels (sRGB bytes) of the 2x2 textured quad, rows top to bottom as stored.
CHECKER = np.array([[[200, 40, 40, 255], [40, 200, 40, 255]], [[40, 40, 200, 255], [220, 200, 30, 255]]], np.uint8)
MASK_RGB = (230, 30, 230)
CAMERA_Z, YFOV = 3.0, 0.8
EMISSION = 5.0
# Quads: (x0, x1, y0, y1, z).
TEXTURED, MASKED, EMITTER, WALL = (-1.6, -0.2, -0.9, 0.3, 0.0), (0.2, 1.6, -0.9, 0.3, 0.5), \
    (-0.5, 0.5, 0.5, 0.9, 1.0), (-4.0, 4.0, -3.0, 3.0, -1.0)


def srgb_to_linear(c):
    c = np.asarray(c, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _quad(q):
    x0, x1, y0, y1, z = q
    pos = np.array([[x0, y1, z], [x1, y1, z], [x1, y0, z], [x0, y0, z]], np.float32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)  # glTF: v = 0 at the image's top
    return pos, uv, np.array([0, 2, 1, 0, 3, 2], np.uint16)  # counter-clockwise seen from +z


def _png(path: Path, rgba: np.ndarray) -> None:
    from denoisebench.renderer.variant import mitsuba

    mi = mitsuba()
    mi.Bitmap(np.ascontiguousarray(rgba), mi.Bitmap.PixelFormat.RGBA).write(str(path))


def write_scene(d: Path, **change) -> Path:
    """Textured quad, mask quad (left column opaque, right column alpha 0.2), emissive quad, back wall, camera,
    and a point light (the emissive quad faces the camera, away from the rest)."""
    d.mkdir(parents=True, exist_ok=True)
    _png(d / "checker.png", CHECKER)
    mask = np.zeros((2, 2, 4), np.uint8)
    mask[..., :3] = MASK_RGB
    mask[:, 0, 3], mask[:, 1, 3] = 255, 51
    _png(d / "mask.png", mask)
    # A constant tangent-space normal tilted 35 degrees toward +u, for the textured quad.
    _png(d / "normal.png", np.array([[[155, 128, 232, 255]]], np.uint8))
    blob, views, accessors, meshes = bytearray(), [], [], []
    for mat, q in enumerate((TEXTURED, MASKED, EMITTER, WALL)):
        pos, uv, idx = _quad(q)
        attrs = {}
        for name, arr, kind, ctype in (("POSITION", pos, "VEC3", 5126), ("TEXCOORD_0", uv, "VEC2", 5126),
                                       ("NORMAL", np.tile([0, 0, 1], (4, 1)).astype(np.float32), "VEC3", 5126),
                                       (None, idx, "SCALAR", 5123)):
            while len(blob) % 4:
                blob.append(0)
            views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": arr.nbytes})
            blob += arr.tobytes()
            acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": len(arr), "type": kind}
            if name == "POSITION":
                acc.update(min=pos.min(0).tolist(), max=pos.max(0).tolist())
            accessors.append(acc)
            if name:
                attrs[name] = len(accessors) - 1
        meshes.append({"primitives": [{"attributes": attrs, "indices": len(accessors) - 1, "material": mat}]})
    (d / "scene.bin").write_bytes(bytes(blob))
    g = {
        "asset": {"version": "2.0", "copyright": "test scene"},
        "scene": 0, "scenes": [{"nodes": [0, 1, 2, 3, 4, 5]}],
        "nodes": [{"mesh": i} for i in range(4)] + [{"camera": 0, "translation": [0, 0, CAMERA_Z]},
                                                     {"translation": [0, 0, 2], "extensions": {"KHR_lights_punctual": {"light": 0}}}],
        "extensions": {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 3.0}]}},
        "cameras": [{"type": "perspective", "perspective": {"yfov": YFOV, "aspectRatio": 16 / 9, "znear": 0.01}}],
        "meshes": meshes,
        "materials": [
            {"name": "checker", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0},
             "normalTexture": {"index": 2}},
            {"name": "cutout", "alphaMode": "MASK", "alphaCutoff": 0.5, "doubleSided": True,
             "pbrMetallicRoughness": {"baseColorTexture": {"index": 1}, "metallicFactor": 0.0}},
            {"name": "light", "emissiveFactor": [1.0, 1.0, 1.0],
             "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": EMISSION}},
             "pbrMetallicRoughness": {"baseColorFactor": [0, 0, 0, 1], "metallicFactor": 0.0}},
            {"name": "wall", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1], "metallicFactor": 0.0}},
        ],
        "textures": [{"source": 0, "sampler": 0}, {"source": 1, "sampler": 0}, {"source": 2, "sampler": 0}],
        "images": [{"uri": "checker.png"}, {"uri": "mask.png"}, {"uri": "normal.png"}],
        "samplers": [{"magFilter": 9728, "minFilter": 9728, "wrapS": 33071, "wrapT": 33071}],
        "buffers": [{"uri": "scene.bin", "byteLength": len(blob)}],
        "accessors": accessors, "bufferViews": views,
        "extensionsUsed": ["KHR_materials_emissive_strength", "KHR_lights_punctual"],
    }
    for k, v in change.items():
        g[k] = v
    (d / "scene.gltf").write_text(json.dumps(g))
    return d / "scene.gltf"


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    d = tmp_path_factory.mktemp("gltf")
    path = write_scene(d)
    return Sequence(ensure_sequence(str(path), "smoke", cache_dir=d / "cache", **TINY))


def _pixel(seq, i, point):
    f = seq.frame(i)
    px = project(f.world_to_clip, np.asarray(point, float)[None], seq.width, seq.height)[0]
    return f, int(px[1]), int(px[0])


def test_camera_pose_is_the_files_first_camera(synthetic):
    m = synthetic.manifest["frames"][0]
    np.testing.assert_allclose(m["camera_position"], [0, 0, CAMERA_Z], atol=1e-12)
    np.testing.assert_allclose(m["camera_forward"], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(m["camera_up"], [0, 1, 0], atol=1e-12)
    # glTF's yfov is vertical; the sequence stores the horizontal angle for its own aspect ratio.
    fov_x = 2 * math.degrees(math.atan(math.tan(YFOV / 2) * synthetic.width / synthetic.height))
    assert m["fov_x"] == pytest.approx(fov_x, abs=1e-9)


def test_projection_holds(synthetic):
    assert _check_projection(synthetic) > 0.9 * synthetic.width * synthetic.height


def test_albedo_is_the_texture_at_the_projected_pixel(synthetic):
    x0, x1, y0, y1, z = TEXTURED
    for row in range(2):
        for col in range(2):
            centre = (x0 + (col + 0.5) / 2 * (x1 - x0), y1 - (row + 0.5) / 2 * (y1 - y0), z)
            for i in range(len(synthetic)):
                f, y, x = _pixel(synthetic, i, centre)
                np.testing.assert_allclose(f.albedo[y, x], srgb_to_linear(CHECKER[row, col, :3]), atol=2e-3)


def test_normal_feature_is_the_vertex_normal_under_a_normal_map(synthetic):
    x0, x1, y0, y1, z = TEXTURED
    f, y, x = _pixel(synthetic, 0, (0.5 * (x0 + x1), 0.5 * (y0 + y1), z))
    np.testing.assert_allclose(f.normal[y, x], [0, 0, 1], atol=1e-6)


def test_mask_cuts_out_below_the_cutoff(synthetic):
    x0, x1, y0, y1, z = MASKED
    ym = 0.5 * (y0 + y1)
    f, y, x = _pixel(synthetic, 0, (x0 + 0.25 * (x1 - x0), ym, z))  # alpha 1: the quad
    np.testing.assert_allclose(f.albedo[y, x], srgb_to_linear(MASK_RGB), atol=2e-3)
    assert f.position[y, x, 2] == pytest.approx(z, abs=1e-4)
    ref = synthetic.reference(0)[y, x]
    assert ref[0] > 2 * ref[1] and ref[2] > 2 * ref[1]  # magenta
    f, y, x = _pixel(synthetic, 0, (x0 + 0.75 * (x1 - x0), ym, z))  # alpha 0.2: the wall behind shows
    np.testing.assert_allclose(f.albedo[y, x], 0.5, atol=2e-3)
    assert f.position[y, x, 2] == pytest.approx(WALL[4], abs=1e-4)
    ref = synthetic.reference(0)[y, x]
    assert ref.max() - ref.min() < 0.05 * ref.mean() + 1e-4 and ref.mean() > 0  # grey


def test_emitter_is_visible(synthetic):
    x0, x1, y0, y1, z = EMITTER
    for i in range(len(synthetic)):
        f, y, x = _pixel(synthetic, i, (0.5 * (x0 + x1), 0.5 * (y0 + y1), z))
        # The emitted radiance, plus the little the black base colour's 4 % specular reflects.
        for img in (synthetic.reference(i), f.color):
            assert np.all(img[y, x] >= EMISSION) and np.all(img[y, x] < EMISSION * 1.02), img[y, x]


def test_masked_scene_with_sky_has_light_paths_and_every_default_method_runs(tmp_path):
    # A MASK material renders with volpath; without media its depth-limited runs split the colour
    # too. Wide enough to see the sky past the wall, whose visible part is emission.
    write_scene(tmp_path)
    spec = tmp_path / "sky.toml"
    spec.write_text('gltf = "scene.gltf"\n[camera]\nfov = 110.0\n[[camera.keyframes]]\ntime = 0.0\n'
                    'position = [0.0, 0.0, 3.0]\ntarget = [0.0, 0.0, -1.0]\n'
                    '[[lights]]\ntype = "constant"\nradiance = [0.3, 0.5, 0.9]\n')
    seq = Sequence(ensure_sequence(str(spec), "smoke", cache_dir=tmp_path / "cache", size=(64, 36), frames=8,
                                   spp_ref=8, progress=False))
    assert seq.manifest["integrator"]["type"] == "volpath"
    assert seq.channels == ("emission", "direct", "indirect")
    for f in seq.frames():
        np.testing.assert_allclose(f.emission + f.direct + f.indirect, f.color,
                                   rtol=3 * np.finfo(np.float32).eps, atol=1e-30)
        for part in (f.emission, f.direct, f.indirect):
            assert part.min() >= 0  # a misaligned random stream would make a difference negative
        sky = f.depth == 0
        assert sky.mean() > 0.05
        np.testing.assert_array_equal(f.emission[sky], f.color[sky])  # the sky seen is all emission
        np.testing.assert_allclose(f.emission[sky], np.broadcast_to([0.3, 0.5, 0.9], f.emission[sky].shape),
                                   rtol=1e-6)
        assert f.direct.max() > 0 and (f.emission.max(-1) >= EMISSION).sum() > 0  # the area light in view
    assert max(f.indirect.max() for f in seq.frames()) > 0
    out = tmp_path / "out"
    assert cli(["run", "--sequence", str(seq.root), "--out", str(out), "--no-progress", "--warmup", "2"]) == 0
    runs = json.loads((out / "results.json").read_text())["scenes"][0]["runs"]
    assert set(runs) == {"noisy", "accumulate", "bmfr", "svgf", "gf"}
    assert all(r["status"] == "ok" and "fallbacks" not in r for r in runs.values()), runs


def test_blend_scene_has_no_split_and_the_defaults_fall_back(tmp_path):
    # Fractional opacity: volpath's depth-limited runs would not stay aligned, so no light-path channels;
    # every default method still runs, on its unsplit form, and the reports say so.
    path = write_scene(tmp_path)
    g = json.loads(path.read_text())
    g["materials"][1]["alphaMode"] = "BLEND"
    path.write_text(json.dumps(g))
    seq = Sequence(ensure_sequence(str(path), "smoke", cache_dir=tmp_path / "cache", size=(32, 18), frames=4,
                                   spp_ref=4, progress=False))
    assert seq.manifest["integrator"]["type"] == "volpath" and seq.channels == ()
    out = tmp_path / "out"
    assert cli(["run", "--sequence", str(seq.root), "--out", str(out), "--no-progress", "--warmup", "1"]) == 0
    runs = json.loads((out / "results.json").read_text())["scenes"][0]["runs"]
    assert all(r["status"] == "ok" for r in runs.values()), runs
    assert runs["svgf"]["fallbacks"] == ["split=false: the sequence lacks direct, indirect",
                                         "emission=false: the sequence lacks emission"]
    assert runs["bmfr"]["fallbacks"] == runs["gf"]["fallbacks"][-1:] == ["emission=false: the sequence lacks emission"]
    assert "fallbacks" not in runs["noisy"] and "fallbacks" not in runs["accumulate"]
    md = (out / "report.md").read_text()
    assert "svgf ran with split=false: the sequence lacks direct, indirect; emission=false" in md
    assert "svgf ran with split=false" in (out / "report.html").read_text()


def test_editing_a_texture_changes_the_cache_key(tmp_path):
    from denoisebench.renderer.scene_spec import cache_key, resolve_scene
    from denoisebench.renderer.settings import Settings

    path = write_scene(tmp_path)
    s = Settings(8, 8, 1, 2)
    before = cache_key(resolve_scene(str(path)), s, "m", "v")
    _png(tmp_path / "checker.png", CHECKER[::-1].copy())
    assert cache_key(resolve_scene(str(path)), s, "m", "v") != before


@pytest.mark.parametrize("name", sorted(CLASSIC))
def test_classic_scene_renders_and_credits_its_authors(name, tmp_path):
    if scene_dir() is None or not (scene_dir() / CLASSIC[name].folder).is_dir():
        pytest.skip(f"{name}: classic scene assets not found (docs/SCENES.md)")
    seq = Sequence(ensure_sequence(name, "smoke", cache_dir=tmp_path, size=(48, 27), frames=2, spp_ref=2,
                                   progress=False))
    f = seq.frame(1)
    assert np.isfinite(f.color).all() and f.color.mean() > 0 and (f.depth > 0).mean() > 0.9
    assert f.albedo.std() > 0.01  # texture and material detail reaches the features
    from denoisebench.renderer.scene_spec import resolve_scene
    from denoisebench.scenes.builtin import HOLD_FRAMES, HOLD_START

    path = resolve_scene(name).camera  # the built-ins' static hold, then motion again
    pos = [path.pose(i, 48, 27).position for i in range(30)]
    assert all(np.array_equal(pos[HOLD_START], pos[i]) for i in range(HOLD_START, HOLD_START + HOLD_FRAMES))
    assert not np.array_equal(pos[0], pos[HOLD_START]) and not np.array_equal(pos[-1], pos[HOLD_START])
    a = seq.manifest["attribution"]
    assert a["licence"] == "CC BY 3.0" and a["author"] and a["licence_url"] and a["title"]
    _check_projection(seq)


# ---------------------------------------------------------------- bad input
def _fails(capsys, scene: Path, *names: str) -> None:
    rc = cli(["render", str(scene), "--preset", "smoke", "--quiet", "--cache", str(scene.parent / "cache")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in names:
        assert n in err, err


def test_missing_buffer(tmp_path, capsys):
    path = write_scene(tmp_path)
    (tmp_path / "scene.bin").unlink()
    _fails(capsys, path, "scene.bin")


def test_missing_texture(tmp_path, capsys):
    path = write_scene(tmp_path)
    (tmp_path / "mask.png").unlink()
    _fails(capsys, path, "mask.png")


@pytest.mark.parametrize("kind, uri", [("buffer", "../outside.bin"), ("buffer", "%2E%2E%2Foutside.bin"),
                                       ("buffer", "..%2Foutside.bin"), ("buffer", "ABS"),
                                       ("buffer", "../../../../etc/passwd"), ("buffer", "file:///etc/passwd"),
                                       ("image", "../outside.png"), ("image", "sub/../../outside.png")])
def test_uri_outside_the_folder_is_refused(tmp_path, capsys, kind, uri):
    # A URI must stay inside the glTF file's folder: the file there exists and would be read otherwise.
    d = tmp_path / "scene"
    path = write_scene(d)
    (tmp_path / "outside.bin").write_bytes((d / "scene.bin").read_bytes())
    (tmp_path / "outside.png").write_bytes((d / "mask.png").read_bytes())
    uri = str(tmp_path / "outside.bin") if uri == "ABS" else uri
    g = json.loads(path.read_text())
    (g["buffers"] if kind == "buffer" else g["images"])[-1 if kind == "buffer" else 1]["uri"] = uri
    path.write_text(json.dumps(g))
    _fails(capsys, path, f"{kind} ", repr(uri), "outside the glTF file's folder")


def test_uri_in_a_subfolder_is_read(tmp_path):
    path = write_scene(tmp_path)
    (tmp_path / "tex").mkdir()
    (tmp_path / "mask.png").rename(tmp_path / "tex" / "mask.png")
    g = json.loads(path.read_text())
    g["images"][1]["uri"] = "tex/./mask.png"
    path.write_text(json.dumps(g))
    from denoisebench.renderer.gltf import Document

    assert tmp_path / "tex" / "mask.png" in Document(path).files


def test_a_material_mitsuba_rejects_names_the_reason(tmp_path, capsys, monkeypatch):
    # Mitsuba nests its reasons, each level prefixed with its source location: the whole reason, on one
    # line and without the locations, is given (it used to be cut after "...plugin of type "principled":").
    from denoisebench.renderer.messages import reason
    from denoisebench.renderer.variant import mitsuba

    nested = ('[parser.cpp:1718] At dictionary node "bsdf": failed to instantiate bsdf plugin of type "principled": '
              '[principled.cpp:220] Principled BSDF: parameter "eta" must be > 1,\n  got 0.5')
    assert reason(RuntimeError(nested)) == ('At dictionary node "bsdf": failed to instantiate bsdf plugin of type '
                                            '"principled": Principled BSDF: parameter "eta" must be > 1, got 0.5')
    path = write_scene(tmp_path)
    mi = mitsuba()
    load = mi.load_dict

    def refuse_materials(d, *a, **k):
        if isinstance(d, dict) and d.get("type") in ("principled", "twosided", "normalmap", "mask"):
            raise RuntimeError(nested)
        return load(d, *a, **k)

    monkeypatch.setattr(mi, "load_dict", refuse_materials)
    _fails(capsys, path, "material", 'parameter "eta" must be > 1, got 0.5')


@pytest.mark.parametrize("how", ["one", "all"])
def test_non_finite_vertex_positions(tmp_path, capsys, how):
    path = write_scene(tmp_path)
    blob = bytearray((tmp_path / "scene.bin").read_bytes())
    g = json.loads(path.read_text())
    acc = g["accessors"][g["meshes"][1]["primitives"][0]["attributes"]["POSITION"]]
    off = g["bufferViews"][acc["bufferView"]]["byteOffset"]
    pos = np.frombuffer(bytes(blob[off:off + 48]), np.float32).copy()
    pos[: 1 if how == "one" else None] = np.nan
    blob[off:off + 48] = pos.tobytes()
    (tmp_path / "scene.bin").write_bytes(bytes(blob))
    _fails(capsys, path, "scene.gltf", f"{1 if how == 'one' else 4} of 4 vertex positions are not finite")


def test_no_triangles(tmp_path, capsys):
    path = write_scene(tmp_path)
    g = json.loads(path.read_text())
    g["scenes"][0]["nodes"] = [4, 5]  # the camera and the point light only
    path.write_text(json.dumps(g))
    _fails(capsys, path, "scene.gltf", "no triangles")


@pytest.mark.parametrize("ext", ["KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_texture_basisu"])
def test_unsupported_required_extension(tmp_path, capsys, ext):
    path = write_scene(tmp_path, extensionsUsed=[ext], extensionsRequired=[ext])
    _fails(capsys, path, "scene.gltf", ext)


def test_non_triangle_primitive(tmp_path, capsys):
    path = write_scene(tmp_path)
    g = json.loads(path.read_text())
    g["meshes"][1]["primitives"][0]["mode"] = 1
    path.write_text(json.dumps(g))
    _fails(capsys, path, "scene.gltf", "LINES")


@pytest.mark.parametrize("content", [b"solid cube\nendsolid\n", b"glTF\x02\x00\x00\x00garbage", b'{"meshes": []}',
                                     b"{not json"])
def test_not_gltf(tmp_path, capsys, content):
    suffix = ".glb" if content.startswith(b"glTF") else ".gltf"
    path = tmp_path / f"thing{suffix}"
    path.write_bytes(content)
    _fails(capsys, path, path.name)


def test_unknown_material_override(tmp_path, capsys):
    write_scene(tmp_path)
    spec = tmp_path / "scene.toml"
    spec.write_text('gltf = "scene.gltf"\n[materials.nonexistent]\nroughness = 0.5\n')
    _fails(capsys, spec, "scene.toml", "nonexistent")


def test_without_assets_scenes_says_where_to_get_them(tmp_path, capsys):
    assert cli(["scenes", "--scene-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "assets not found" in out and "Bitterli" in out and "https://benedikt-bitterli.me/resources/" in out
    out_dir = tmp_path / "result"
    assert cli(["run", "--scenes", "wooden-staircase", "--scene-dir", str(tmp_path), "--preset", "smoke",
                "--out", str(out_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "wooden-staircase" in err and "Bitterli" in err
    assert not out_dir.exists()  # refused before anything was written


def test_scene_spec_camera_lights_and_material_override(tmp_path):
    write_scene(tmp_path)
    spec = tmp_path / "scene.toml"
    spec.write_text('''gltf = "scene.gltf"
file_lights = false
[camera]
fov = 50.0
[[camera.keyframes]]
time = 0.0
position = [0.5, 0.2, 2.5]
target = [0.5, 0.2, -1.0]
[[lights]]
type = "directional"
direction = [0.0, 0.0, -1.0]
irradiance = [2.0, 2.0, 2.0]
[materials.wall]
base_color = [0.2, 0.6, 0.3]
''')
    seq = Sequence(ensure_sequence(str(spec), "smoke", cache_dir=tmp_path / "cache", size=(32, 18), frames=1,
                                   spp_ref=32, progress=False))
    m = seq.manifest["frames"][0]
    assert m["camera_position"] == [0.5, 0.2, 2.5] and m["fov_x"] == pytest.approx(50.0)
    f, y, x = _pixel(seq, 0, (1.9, 0.9, WALL[4]))  # wall, clear of the quads
    np.testing.assert_allclose(f.albedo[y, x], [0.2, 0.6, 0.3], atol=1e-6)
    # Lit by the spec's sun (the file's point light is dropped): about albedo * E / pi. Next-event
    # estimation picks the sun or the emissive quad per sample, hence the 3x3 mean of 32 spp.
    g = seq.reference(0)[y - 1:y + 2, x - 1:x + 2, 1].mean()
    assert 0.85 < g / (0.6 * 2 / math.pi) < 1.15, g
