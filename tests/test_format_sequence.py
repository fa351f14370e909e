"""Sequence format: EXR round trips, corrupt input, manifest, camera paths and jitter."""
from __future__ import annotations

import json

import numpy as np
import pytest

from denoisebench.renderer import camera as cam
from denoisebench.core.errors import InputError
from denoisebench.core.exr import read_exr, read_rgb, write_exr, write_rgb
from denoisebench.core.sequence import (FRAME_CHANNELS, OPTIONAL, Sequence, frame_path, read_frame_exr, write_frame_exr,
                               write_manifest)


def _buffers(h=27, w=48, seed=0):
    rng = np.random.default_rng(seed)
    return {
        "color": rng.gamma(1.0, 1.0, (h, w, 3)).astype(np.float32) * 10,
        "albedo": rng.random((h, w, 3), dtype=np.float32),
        "normal": rng.normal(size=(h, w, 3)).astype(np.float32),
        "position": rng.normal(size=(h, w, 3)).astype(np.float32) * 100,
        "depth": rng.random((h, w), dtype=np.float32) * 50,
    }


def test_frame_exr_round_trip_is_exact(tmp_path):
    b = _buffers()
    write_frame_exr(tmp_path / "f.exr", **b)
    r = read_frame_exr(tmp_path / "f.exr")
    for k in b:
        assert r[k].dtype == np.float32
        np.testing.assert_array_equal(r[k], b[k])
    assert sorted(read_exr(tmp_path / "f.exr")) == sorted(FRAME_CHANNELS)
    write_rgb(tmp_path / "r.exr", b["color"])
    np.testing.assert_array_equal(read_rgb(tmp_path / "r.exr"), b["color"])
    assert not list(tmp_path.glob(".*"))


def test_truncated_corrupt_and_missing_channel_name_the_file(tmp_path):
    b = _buffers()
    p = tmp_path / "f.exr"
    write_frame_exr(p, **b)
    data = p.read_bytes()
    (tmp_path / "t.exr").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="t.exr"):
        read_frame_exr(tmp_path / "t.exr")
    (tmp_path / "c.exr").write_bytes(b"not an exr at all" * 10)
    with pytest.raises(InputError, match="c.exr"):
        read_frame_exr(tmp_path / "c.exr")
    write_exr(tmp_path / "m.exr", {n: b["depth"] for n in FRAME_CHANNELS if n != "normal.Y"})
    with pytest.raises(InputError, match=r"m.exr.*normal\.Y"):
        read_frame_exr(tmp_path / "m.exr")
    with pytest.raises(InputError, match="missing.exr"):
        read_frame_exr(tmp_path / "missing.exr")


def test_sequence_reader_and_manifest_errors(tmp_path):
    with pytest.raises(InputError, match="not a sequence"):
        Sequence(tmp_path)
    (tmp_path / "manifest.json").write_text("{broken")
    with pytest.raises(InputError, match="unreadable manifest"):
        Sequence(tmp_path)
    w2c = cam.world_to_clip(cam.Pose(np.zeros(3), np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), 60), 48, 27)
    write_manifest(tmp_path, {"resolution": [48, 27], "frames": [
        {"world_to_clip": w2c.tolist(), "camera_position": [0, 0, 0], "jitter": [0.25, -0.125],
         "reference_half_psnr": 31.5}]})
    b = _buffers()
    write_frame_exr(frame_path(tmp_path, 0), **b)
    write_rgb(tmp_path / "reference" / "0000.exr", b["albedo"])
    s = Sequence(tmp_path)
    f = s.frame(0, with_reference=True)
    np.testing.assert_array_equal(f.world_to_clip, w2c)
    np.testing.assert_array_equal(f.reference, b["albedo"])
    assert list(f.jitter) == [0.25, -0.125] and s.reference_psnr(0) == 31.5
    assert s.reference_halves(0) is None
    with pytest.raises(InputError, match="out of range"):
        s.frame(1)


def test_optional_channels_round_trip_and_old_sequences_load(tmp_path):
    b = _buffers()
    rng = np.random.default_rng(1)
    opt = {k: rng.random((27, 48, len(names)), dtype=np.float32) for k, names in OPTIONAL.items()}
    write_frame_exr(tmp_path / "f.exr", **b, **opt)
    r = read_frame_exr(tmp_path / "f.exr")
    for k in opt:
        np.testing.assert_array_equal(r[k], opt[k])
    # An incomplete group is not read; a frame without any loads with None for them.
    write_exr(tmp_path / "g.exr", {**{n: b["depth"] for n in FRAME_CHANNELS}, "direct.R": b["depth"]})
    assert "direct" not in read_frame_exr(tmp_path / "g.exr")
    with pytest.raises(ValueError, match="unknown optional"):
        write_frame_exr(tmp_path / "h.exr", **b, glossy=b["color"])
    w2c = np.eye(4).tolist()
    for version, frame_opt, listed, want in ((1, {}, None, ()), (2, {"emission": opt["emission"]}, None, ("emission",)),
                                              (2, opt, ["direct", "indirect"], ("direct", "indirect"))):
        root = tmp_path / f"s{version}{len(frame_opt)}"
        m = {"format_version": version, "resolution": [48, 27],
             "frames": [{"world_to_clip": w2c, "camera_position": [0, 0, 0], "jitter": [0, 0]}]}
        if listed is not None:
            m["channels"] = listed
        write_manifest(root, m)
        write_frame_exr(frame_path(root, 0), **b, **frame_opt)
        seq = Sequence(root)
        assert seq.channels == want
        f = seq.frame(0)
        assert f.channels == tuple(frame_opt) and (f.direct is None) == ("direct" not in frame_opt)
    write_manifest(tmp_path / "new", {"format_version": 99, "resolution": [1, 1], "frames": []})
    with pytest.raises(InputError, match="newer"):
        Sequence(tmp_path / "new")


def test_world_to_clip_convention():
    # Camera at the origin looking down -z, 90 degree horizontal fov, 2:1 film.
    pose = cam.Pose(np.zeros(3), np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), 90.0)
    m = cam.world_to_clip(pose, 200, 100)
    px = cam.project(m, np.array([[0, 0, -1.0], [1, 0, -1.0], [0, 0.5, -1.0], [-1, -0.5, -1.0]]), 200, 100)
    np.testing.assert_allclose(px, [[100, 50], [200, 50], [100, 0], [0, 100]], atol=1e-9)
    clip = m @ np.array([0, 0, -cam.NEAR, 1.0])
    assert clip[3] == pytest.approx(cam.NEAR) and clip[2] / clip[3] == pytest.approx(0)
    clip = m @ np.array([0, 0, -cam.FAR, 1.0])
    assert clip[2] / clip[3] == pytest.approx(1)


def test_halton_jitter():
    js = np.array([cam.jitter(i) for i in range(60)])
    assert np.all(js >= -0.5) and np.all(js < 0.5)
    assert tuple(js[0]) == (0.0, pytest.approx(-1 / 6)) and tuple(js[1]) == (-0.25, pytest.approx(1 / 6))
    assert len({tuple(j) for j in js}) == 60
    assert abs(js.mean(axis=0)).max() < 0.05


def test_camera_path_files(tmp_path):
    toml = tmp_path / "p.toml"
    toml.write_text('fps = 10\nfov = 50\n[[keyframes]]\ntime = 0\nposition = [0, 1, 3]\ntarget = [0, 1, 0]\n'
                    '[[keyframes]]\ntime = 1.0\nposition = [1, 1, 3]\ntarget = [0, 1, 0]\n')
    p = cam.load_camera_path(toml)
    a, mid, end = p.pose(0, 64, 36), p.pose(5, 64, 36), p.pose(20, 64, 36)
    np.testing.assert_allclose(a.position, [0, 1, 3])
    np.testing.assert_allclose(mid.position, [0.5, 1, 3])
    np.testing.assert_allclose(end.position, [1, 1, 3])  # held after the last keyframe
    assert a.fov_x == 50
    js = tmp_path / "p.json"
    js.write_text(json.dumps({"fov": 30, "fov_axis": "y", "keyframes": [
        {"time": 0, "position": [0, 0, 1], "target": [0, 0, 0]}]}))
    q = cam.load_camera_path(js).pose(0, 200, 100)
    assert np.tan(np.radians(q.fov_x) / 2) == pytest.approx(2 * np.tan(np.radians(15)))


@pytest.mark.parametrize("text,match", [
    ("[[keyframes]]\ntime = 0\nposition = [0, 1]\ntarget = [0, 0, 0]\n", "position"),
    ("[[keyframes]]\ntime = 0\nposition = [0, 0, 0]\ntarget = [0, 0, 0]\n", "coincide"),
    ("[[keyframes]]\ntime = 1\nposition = [0, 0, 1]\ntarget = [0, 0, 0]\n"
     "[[keyframes]]\ntime = 0.5\nposition = [0, 0, 2]\ntarget = [0, 0, 0]\n", "increase"),
    ("[[keyframes]]\nposition = [0, 0, 1]\ntarget = [0, 0, 0]\n", "missing 'time'"),
    ("fps = 0\n[[keyframes]]\ntime = 0\nposition = [0, 0, 1]\ntarget = [0, 0, 0]\n", "fps"),
    ("fov = 200\n[[keyframes]]\ntime = 0\nposition = [0, 0, 1]\ntarget = [0, 0, 0]\n", "fov"),
    ("[[keyframes]]\ntime = 0\nposition = [0, 0, 1]\ntarget = [0, 0, 0]\nup = [0, 0, 1]\n", "parallel"),
    ("speed = 3\n", "unknown"),
    ("keyframes = [\n", "malformed"),
    ("", "keyframes"),
])
def test_malformed_camera_paths(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError, match=match):
        cam.load_camera_path(f)


def test_equal_keyframes_hold_the_camera_exactly():
    keys = [{"time": 0.0, "position": [0, 1, 3], "target": [0, 1, 0]},
            {"time": 0.2, "position": [1, 1, 3], "target": [0, 1, 0]},
            {"time": 0.5, "position": [1, 1, 3], "target": [0, 1, 0]},
            {"time": 1.0, "position": [2, 1, 2], "target": [0, 1, 0]}]
    p = cam.camera_path_from_dict({"fps": 10, "keyframes": keys}, "test")
    xs = [p.pose(i, 64, 36).position[0] for i in range(11)]
    assert xs[2:6] == [1.0] * 4  # exactly, not within rounding
    # Zero tangents at the hold's ends: no overshoot past the held value on either side.
    assert all(x <= 1.0 for x in xs[:2]) and all(x >= 1.0 for x in xs[6:])
    assert all(b >= a for a, b in zip(xs, xs[1:]))


def test_with_hold_inserts_a_static_stretch_and_shifts_later_keys():
    p = cam.camera_path_from_dict({"fps": 30, "keyframes": [
        {"time": 0.0, "position": [0, 1, 3], "target": [0, 1, 0]},
        {"time": 1.0, "position": [3, 1, 3], "target": [0, 1, 0]}]}, "test")
    h = p.with_hold(4, 8)
    pos = [h.pose(i, 64, 36).position for i in range(40)]
    same = [np.array_equal(a, b) for a, b in zip(pos, pos[1:])]
    assert same[3:11] == [False] + [True] * 7 and not same[11]  # frames 4..11 equal, 3 and 12 differ
    np.testing.assert_allclose(pos[4], p._interp(4 / 30, "position"))
    np.testing.assert_allclose(h.pose(37, 64, 36).position, p.pose(30, 64, 36).position)


def test_every_builtin_moving_path_holds_for_8_frames_inside_smoke_and_quick():
    from denoisebench.renderer.presets import PRESETS
    from denoisebench.scenes.builtin import SCENES

    for name, s in SCENES.items():
        n = PRESETS["quick"].frames
        pos = [s.camera.pose(i, 64, 36) for i in range(n)]
        still = [np.array_equal(a.position, b.position) and np.array_equal(a.target, b.target)
                 for a, b in zip(pos, pos[1:])]
        run, best, start = 0, 0, None
        for i, st in enumerate(still):
            run = run + 1 if st else 0
            if run + 1 > best:
                best, start = run + 1, i + 1 - run
        assert best >= 8, f"{name}: longest static stretch {best} frames"
        assert start < PRESETS["smoke"].frames - 1, f"{name}: hold starts at frame {start}, after smoke's frames"


def test_kept_decoded_buffers_are_read_back_mapped_and_a_damaged_copy_is_decoded_again(tmp_path, monkeypatch):
    from denoisebench.core import sequence as core_seq
    from denoisebench.harness.synthetic import SyntheticSequence, write_sequence

    seq = Sequence(write_sequence(SyntheticSequence(37, 21, frames=2, seed=3), tmp_path / "s"))
    want_frame, want_ref, want_halves = seq.frame(1), seq.reference(1), seq.reference_halves(1)
    seq.keep_decoded(tmp_path / "decoded")
    decodes = []
    real = core_seq.read_exr_groups
    monkeypatch.setattr(core_seq, "read_exr_groups", lambda *a, **k: decodes.append(a[0]) or real(*a, **k))
    for _ in range(2):
        f, r, h = seq.frame(1), seq.reference(1), seq.reference_halves(1)
        assert np.array_equal(f.color, want_frame.color) and np.array_equal(f.normal, want_frame.normal)
        assert np.array_equal(r, want_ref) and (h is None) == (want_halves is None)
        assert h is None or all(np.array_equal(a, b) for a, b in zip(h, want_halves))
    assert len(decodes) == 2  # the frame and the reference file, once each
    assert isinstance(seq.reference(1), np.memmap)
    for p in (tmp_path / "decoded" / "reference-00001").iterdir():
        p.write_bytes(b"not an array")
    assert np.array_equal(seq.reference(1), want_ref) and len(decodes) == 3
    assert isinstance(seq.reference(1), np.memmap) and len(decodes) == 3  # stored again
