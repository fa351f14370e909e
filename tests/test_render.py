"""Renderer: projection convention, features, determinism, resume, scenes, XML path."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from denoisebench.renderer import reference, render, scene_spec, settings
from denoisebench.renderer.api import default_scenes, ensure_sequence, scene_names
from denoisebench.core.exr import read_exr
from denoisebench.core.sequence import FRAME_CHANNELS, OPTIONAL, Sequence, frame_path, reference_path

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]
TINY = dict(size=(48, 27), frames=3, spp_ref=4, progress=False)


_ADD = reference.ReferenceState.add


def _after_each_chunk(monkeypatch, hook):
    """Call hook(frame, half, chunk) after each reference chunk is added (and stored, when it is); None: stop."""

    def added(self, h, c, total):
        _ADD(self, h, c, total)
        hook(self.i, h, c)

    monkeypatch.setattr(reference.ReferenceState, "add", _ADD if hook is None else added)


@pytest.fixture(scope="module")
def smoke_sequences():
    # Every procedural built-in scene at the smoke preset (fewer frames to keep the suite quick);
    # the classic glTF scenes have their own test in test_gltf.py.
    from denoisebench.scenes.builtin import SCENES

    return {name: Sequence(ensure_sequence(name, "smoke", frames=2, progress=False)) for name in SCENES}


def _check_projection(seq: Sequence) -> int:
    checked = 0
    for i in range(len(seq)):
        f = seq.frame(i)
        hit = f.depth > 0
        assert np.array_equal(hit, np.any(f.normal != 0, axis=-1))
        ys, xs = np.nonzero(hit)
        p = np.concatenate([f.position[hit].astype(np.float64), np.ones((len(xs), 1))], axis=1)
        clip = p @ f.world_to_clip.T
        ndc = clip[:, :3] / clip[:, 3:]
        px = (ndc[:, 0] * 0.5 + 0.5) * seq.width
        py = (0.5 - ndc[:, 1] * 0.5) * seq.height
        err = np.hypot(px - (xs + 0.5 + f.jitter[0]), py - (ys + 0.5 + f.jitter[1]))
        assert err.max() < 1e-3, f"frame {i}: max reprojection error {err.max():.2e} px"
        # clip.w is the stored view depth; ndc.z in [0, 1].
        np.testing.assert_allclose(clip[:, 3], f.depth[hit], rtol=1e-5, atol=1e-5)
        assert np.all((ndc[:, 2] >= 0) & (ndc[:, 2] <= 1))
        np.testing.assert_allclose(f.camera_position, seq.manifest["frames"][i]["camera_position"])
        checked += len(xs)
    return checked


def test_projection_lands_on_jittered_sample(smoke_sequences):
    for name, seq in smoke_sequences.items():
        assert _check_projection(seq) > 0.3 * seq.width * seq.height * len(seq), name


def test_each_scene_has_finite_buffers_and_every_channel(smoke_sequences):
    assert {"cornell", "room", "pillars"} <= set(scene_names())
    assert set(default_scenes()) <= set(scene_names())
    for name, seq in smoke_sequences.items():
        m = seq.manifest
        assert m["complete"] and m["resolution"] == [128, 72] and m["spp"]["reference"] == 32
        assert m["integrator"] == {"type": "path", "max_depth": 3}
        assert m["mitsuba"]["variant"] in ("llvm_ad_rgb", "scalar_rgb") and m["mitsuba"]["version"]
        for i in range(len(seq)):
            ch = read_exr(frame_path(seq.root, i))
            split = OPTIONAL["emission"] + OPTIONAL["direct"] + OPTIONAL["indirect"]
            assert sorted(ch) == sorted(FRAME_CHANNELS + split)
            for k, v in ch.items():
                assert np.all(np.isfinite(v)), f"{name} frame {i} channel {k}"
            f = seq.frame(i, with_reference=True)
            assert np.all(np.isfinite(f.reference)) and f.reference.mean() > 1e-3, name
            assert f.color.mean() > 1e-3, name
            assert 0 <= f.albedo.min() and f.albedo.max() <= 1
            hit = f.depth > 0
            np.testing.assert_allclose(np.linalg.norm(f.normal[hit], axis=-1), 1, atol=1e-3)
            assert np.all(f.albedo[~hit] == 0) and np.all(f.position[~hit] == 0)
            # Normals face the camera.
            view = f.position[hit] - f.camera_position
            assert np.all(np.sum(view * f.normal[hit], axis=-1) <= 1e-4)
            assert 5 < seq.reference_psnr(i) < 80
            a, b = seq.reference_halves(i)
            np.testing.assert_allclose((a + b) / 2, f.reference, rtol=1e-5, atol=1e-6)
            mse = np.mean((np.clip(a, 0, 1).astype(np.float64) - np.clip(b, 0, 1)) ** 2)
            assert seq.reference_psnr(i) == pytest.approx(10 * np.log10(1 / mse), abs=1e-3)
            assert m["frames"][i]["reference_psnr_estimate"] == pytest.approx(seq.reference_psnr(i) + 6.0206, abs=1e-3)
        jit = [tuple(seq.manifest["frames"][i]["jitter"]) for i in range(len(seq))]
        assert jit[0] == (0.0, pytest.approx(1 / 3 - 0.5)) and len(set(jit)) == len(jit)


def test_reference_is_noise_free_estimate_of_noisy_mean(smoke_sequences):
    # The 1-spp frames average to the reference (same integrator): a sanity check
    # of the radiance scale, loose because 2 frames of 1 spp are noisy.
    seq = smoke_sequences["cornell"]
    f = seq.frame(0, with_reference=True)
    assert f.color.mean() == pytest.approx(f.reference.mean(), rel=0.25)


def test_moving_light_moves(smoke_sequences):
    seq = smoke_sequences["moving-light"]
    a, b = seq.reference(0), seq.reference(1)
    assert seq.manifest["frames"][0]["world_to_clip"] == seq.manifest["frames"][1]["world_to_clip"]
    assert np.abs(a - b).mean() > 1e-3
    p0, p1 = (seq.manifest["frames"][i]["animation"]["light_position"] for i in (0, 1))
    assert p0 != p1 and p0[1] == p1[1]


def _pixels(root: Path) -> bytes:
    out = b""
    for d in ("frames", "reference"):
        for p in sorted((root / d).glob("*.exr")):
            out += b"".join(v.tobytes() for v in read_exr(p).values())
    return out


def test_same_seed_same_bytes_and_frames_independent(tmp_path):
    a = ensure_sequence("cornell", cache_dir=tmp_path / "a", seed=7, **TINY)
    b = ensure_sequence("cornell", cache_dir=tmp_path / "b", seed=7, **TINY)
    c = ensure_sequence("cornell", cache_dir=tmp_path / "c", seed=8, **TINY)
    assert a.name == b.name and a.name != c.name
    assert _pixels(a) == _pixels(b)
    sa, sc = Sequence(a), Sequence(c)
    assert not np.array_equal(sa.frame(0).color, sc.frame(0).color)
    # Same camera, different seed: features are noise-free and agree.
    np.testing.assert_array_equal(sa.frame(0).albedo, sc.frame(0).albedo)
    # Consecutive frames' noise is uncorrelated (the camera barely moves).
    n0 = sa.frame(0).color - sa.reference(0)
    n1 = sa.frame(1).color - sa.reference(1)
    r = np.corrcoef(n0.ravel(), n1.ravel())[0, 1]
    assert abs(r) < 0.2


@pytest.mark.parametrize("throttled", [False, True])
def test_resume_after_interrupt(tmp_path, monkeypatch, throttled):
    kw = dict(TINY, spp_ref=8, seed=3)
    monkeypatch.setattr(settings, "MAX_WAVEFRONT", 48 * 27 * 2)  # 2 spp per chunk: 4 chunks per reference
    if throttled:  # as at 720p: sums stored only on interrupt here
        monkeypatch.setattr(reference, "SAVE_ALWAYS_BYTES", 0)
        monkeypatch.setattr(reference, "SAVE_EVERY_S", 1e9)
    calls = []

    def kill(i, half, chunk):
        calls.append((i, half, chunk))
        if (i, half, chunk) == (1, 0, 1):
            raise KeyboardInterrupt

    _after_each_chunk(monkeypatch, kill)
    with pytest.raises(KeyboardInterrupt):
        ensure_sequence("cornell", cache_dir=tmp_path / "x", **kw)
    root = next((tmp_path / "x").iterdir())
    assert not json.loads((root / "manifest.json").read_text())["complete"]
    assert frame_path(root, 0).is_file() and reference_path(root, 0).is_file()
    assert frame_path(root, 1).is_file() and not reference_path(root, 1).is_file()
    assert (root / "reference" / ".partial" / "0001.npz").is_file()
    assert not list(root.rglob("*.tmp"))
    # A writer killed between temp file and rename leaves only a hidden temp file.
    (root / "frames" / ".0002.dead.exr.tmp").write_bytes(b"partial")
    _after_each_chunk(monkeypatch, lambda *a: calls.append(a))
    n = len(calls)
    ensure_sequence("cornell", cache_dir=tmp_path / "x", **kw)
    # Resumed at frame 1's third chunk: frame 1 has 4 chunks, frame 2 four more.
    assert calls[n:] == [(1, 1, 1), (2, 0, 0), (2, 1, 0), (2, 0, 1), (2, 1, 1)]
    assert not list(root.rglob("*.tmp")) and not (root / "reference" / ".partial").exists()
    _after_each_chunk(monkeypatch, None)
    fresh = ensure_sequence("cornell", cache_dir=tmp_path / "y", **kw)
    assert _pixels(root) == _pixels(fresh)
    assert Sequence(root).manifest["frames"] == Sequence(fresh).manifest["frames"]


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    import denoisebench.core.exr as exr

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(exr.os, "replace", boom)
    with pytest.raises(OSError):
        ensure_sequence("cornell", cache_dir=tmp_path, **dict(TINY, frames=1))
    assert not list(tmp_path.rglob("*.exr")) and not list(tmp_path.rglob("*.tmp"))


def test_second_call_renders_nothing(tmp_path, monkeypatch):
    a = ensure_sequence("cornell", cache_dir=tmp_path, **dict(TINY, frames=1))

    def no(*a, **k):
        raise AssertionError("rendered again")

    monkeypatch.setattr(render, "Renderer", no)
    assert ensure_sequence("cornell", cache_dir=tmp_path, **dict(TINY, frames=1)) == a


def test_xml_scene_with_relative_mesh_and_camera_path(tmp_path, monkeypatch):
    # Copy the shipped scene elsewhere and render from another directory:
    # the mesh path resolves against the XML file.
    d = tmp_path / "s"
    shutil.copytree(REPO / "scenes" / "meshes", d / "meshes")
    shutil.copy(REPO / "scenes" / "gallery.xml", d / "gallery.xml")
    monkeypatch.chdir(tmp_path)
    cpath = REPO / "scenes" / "gallery.camera.toml"
    root = ensure_sequence(str(d / "gallery.xml"), cache_dir=tmp_path / "c", camera_path=cpath, **TINY)
    seq = Sequence(root)
    m = seq.manifest
    assert m["scene"]["kind"] == "xml" and "meshes/icosphere.obj" in m["scene"]["files"]
    assert m["camera_path"]["source"] == str(cpath)
    assert _check_projection(seq) > 0
    f = seq.frame(2)
    assert np.all(np.isfinite(f.color)) and (f.depth > 0).mean() > 0.5
    # The path's first keyframe is frame 0's camera.
    np.testing.assert_allclose(f.camera_position, seq.camera(2)[1])
    np.testing.assert_allclose(seq.camera(0)[1], [-0.6, 1.2, 2.6])
    # Without --camera-path, gallery.camera.toml next to the XML is not there: the XML's sensor is used.
    root2 = ensure_sequence(str(d / "gallery.xml"), cache_dir=tmp_path / "c", **dict(TINY, frames=1))
    np.testing.assert_allclose(Sequence(root2).camera(0)[1], [0, 1.2, 2.6])
    assert Sequence(root2).manifest["frames"][0]["fov_x"] == pytest.approx(55)


def test_resume_after_sigkill_mid_write(tmp_path, monkeypatch):
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import os, signal
        import denoisebench.renderer.settings as R
        R.MAX_WAVEFRONT = 48 * 27 * 2
        real = os.replace
        def replace(src, dst):
            if str(dst).endswith("frames/0001.exr"):
                os.kill(os.getpid(), signal.SIGKILL)  # dies between temp file and rename
            real(src, dst)
        os.replace = replace
        from denoisebench.renderer.api import ensure_sequence
        ensure_sequence("cornell", size=(48, 27), frames=3, spp_ref=8, seed=5, cache_dir={str(tmp_path / "k")!r},
                        progress=False)
    """)
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == -9, r.stderr
    root = next((tmp_path / "k").iterdir())
    assert reference_path(root, 0).is_file() and not frame_path(root, 1).exists()
    assert list((root / "frames").glob(".0001.*.tmp"))
    Sequence(root).frame(0, with_reference=True)  # what is there is complete
    monkeypatch.setattr(settings, "MAX_WAVEFRONT", 48 * 27 * 2)
    kw = dict(size=(48, 27), frames=3, spp_ref=8, seed=5, progress=False)
    assert ensure_sequence("cornell", cache_dir=tmp_path / "k", **kw) == root
    assert not list(root.rglob("*.tmp"))
    assert _pixels(root) == _pixels(ensure_sequence("cornell", cache_dir=tmp_path / "fresh", **kw))


def test_emission_direct_indirect_sum_to_the_colour(smoke_sequences):
    # Same samples as the colour: the three buffers add up to it to float precision, each is >= 0
    # (a misaligned random stream would make L - L2 negative), and every scene has some direct
    # and some indirect light.
    for name, seq in smoke_sequences.items():
        assert seq.channels == ("emission", "direct", "indirect"), name
        for f in seq.frames():
            total = f.emission + f.direct + f.indirect
            np.testing.assert_allclose(total, f.color, rtol=3 * np.finfo(np.float32).eps, atol=1e-30, err_msg=name)
            for part in (f.emission, f.direct, f.indirect):
                assert part.min() >= 0, name
            assert f.direct.max() > 0 and f.indirect.max() > 0, name
            # Emission is deterministic given the ray: no light reaches misses or the camera other than it.
            miss = f.depth == 0
            np.testing.assert_array_equal(f.direct[miss], 0)


def test_split_with_other_depths(tmp_path):
    from denoisebench.renderer.scene_spec import poses, resolve_scene
    from denoisebench.renderer.settings import Settings
    from denoisebench.renderer.tracer import Renderer, split_light

    spec = resolve_scene("pillars")
    for integrator, depth, zero in (("path", 1, ("direct", "indirect")), ("direct", 3, ("indirect",)),
                                    ("path", 5, ())):
        s = Settings(24, 16, 1, 2, integrator=integrator, max_depth=depth)
        r = Renderer(spec, s)
        b = r.render_frame(poses(spec, s)[0], [0.1, -0.2], 7)
        np.testing.assert_allclose(b["emission"] + b["direct"] + b["indirect"], b["color"],
                                   rtol=3 * np.finfo(np.float32).eps, atol=1e-30)
        for k in ("emission", "direct", "indirect"):
            assert b[k].min() >= 0
            assert (b[k].max() == 0) == (k in zero), (integrator, depth, k)
    assert Settings(4, 4, 1, 2, integrator="volpath").split_depths() == (1, 2)  # the Renderer checks the scene
    assert split_light(np.ones((1, 1, 3), np.float32), [])["emission"].max() == 1


def test_format_1_cache_lends_its_references(tmp_path):
    # A version-1 cache entry of the same settings: its references are adopted, its frames
    # (without the optional channels) rendered again.
    from denoisebench.renderer.variant import mitsuba, variant

    kw = dict(size=(24, 16), frames=2, spp_ref=2, seed=3, progress=False)
    new = ensure_sequence("pillars", cache_dir=tmp_path / "a", **kw)
    spec = scene_spec.resolve_scene("pillars")
    s = settings.Settings(24, 16, 2, 2, seed=3)
    key1 = scene_spec.cache_key(spec, s, mitsuba().__version__, variant(), format_version=1)
    old = tmp_path / "b" / new.name.replace(new.name.rsplit("-", 1)[1], key1)
    shutil.copytree(new, old)
    m = json.loads((old / "manifest.json").read_text())
    m["format_version"] = 1
    for k in ("channels", "light_split"):
        m.pop(k)
    (old / "manifest.json").write_text(json.dumps(m))
    marker = np.full((16, 24, 3), 0.25, np.float32)
    from denoisebench.core.sequence import write_frame_exr, write_reference_exr

    for i in range(2):
        write_reference_exr(reference_path(old, i), marker, marker, marker)
        f = Sequence(old).frame(i)
        write_frame_exr(frame_path(old, i), f.color, f.albedo, f.normal, f.position, f.depth)
    assert Sequence(old).channels == ()
    got = Sequence(ensure_sequence("pillars", cache_dir=tmp_path / "b", **kw))
    assert got.root.name == new.name and got.channels == ("emission", "direct", "indirect")
    for i in range(2):
        np.testing.assert_array_equal(got.reference(i), marker)
        np.testing.assert_array_equal(got.frame(i).color, Sequence(new).frame(i).color)


def test_a_static_hold_renders_one_reference_and_its_frames_share_it(tmp_path, monkeypatch):
    """The builtin paths hold still for frames 4-11: those frames' references are one file, rendered
    once; the moving frames and the animated moving-light scene (its light moves under a still camera)
    keep their own."""
    chunks = []
    real = reference.chunk_sum

    def counting(r, pose, s, i, *a, **kw):
        chunks.append(i)
        return real(r, pose, s, i, *a, **kw)

    monkeypatch.setattr(reference, "chunk_sum", counting)
    root = Path(ensure_sequence("cornell", cache_dir=tmp_path, size=(32, 18), frames=13, spp_ref=4, progress=False))
    m = json.loads((root / "manifest.json").read_text())
    shared = {f["index"]: f["reference_of"] for f in m["frames"] if "reference_of" in f}
    assert shared == {i: 4 for i in range(5, 12)}
    assert sorted(set(chunks)) == [i for i in range(13) if i not in shared]
    for i in shared:
        assert reference_path(root, i).samefile(reference_path(root, 4))
        assert m["frames"][i]["reference_half_psnr"] == m["frames"][4]["reference_half_psnr"]
    seq = Sequence(root)
    assert not np.array_equal(seq.reference(3), seq.reference(4))  # moving: rendered apart
    # Interrupted before the sharing: the next call links what is missing and renders nothing.
    for i in shared:
        reference_path(root, i).unlink()
    m["complete"] = False
    (root / "manifest.json").write_text(json.dumps(m))
    chunks.clear()
    ensure_sequence("cornell", cache_dir=tmp_path, size=(32, 18), frames=13, spp_ref=4, progress=False)
    assert chunks == [] and all(reference_path(root, i).is_file() for i in shared)

    light = render.manifest_for(scene_spec.resolve_scene("moving-light"), settings.Settings(32, 18, 13, 4), "k",
                                "v", "llvm_ad_rgb")
    assert not any("reference_of" in f for f in light["frames"])


def test_ref_ceiling_can_stop_a_small_image_early():
    """At 320x180 a half fits one wavefront: without smaller chunks the ceiling could only be checked
    when the cap is reached."""
    assert settings.Settings(320, 180, 30, 64).chunk_spp() == 32
    assert settings.Settings(320, 180, 30, 64, ref_ceiling=30.0).chunk_spp() == 4
    assert settings.Settings(1280, 720, 30, 64, ref_ceiling=30.0).chunk_spp() == 4
    assert settings.Settings(64, 36, 13, 4, ref_ceiling=30.0).chunk_spp() == 1
