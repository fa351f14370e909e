"""`denoisebench run` and `report` end to end on small sequences written here (no Mitsuba)."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from denoisebench.denoisers import registry
from denoisebench.denoisers.base import Denoiser, Param
from denoisebench.harness import cli
from denoisebench.core.sequence import frame_path, reference_path, write_frame_exr, write_manifest
from denoisebench.core.exr import write_rgb

W, H, N = 97, 61, 8


def write_sequence(root, name="synthetic", w=W, h=H, n=N, seed=0, moving=True):
    """A small sequence on disk: a smooth reference and a noisy 1-spp-like input around it."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    frames = []
    for i in range(n):
        shift = 2.0 * i if moving else 0.0
        ref = np.stack([0.5 + 0.4 * np.sin((xx + shift) / 9.0), 0.4 + 0.3 * np.cos(yy / 7.0),
                        0.3 + 0.2 * np.sin((xx + yy + shift) / 11.0)], axis=-1).astype(np.float32)
        noisy = (ref * rng.exponential(1.0, size=ref.shape)).astype(np.float32)
        albedo = np.full((h, w, 3), 0.8, np.float32)
        normal = np.zeros((h, w, 3), np.float32)
        normal[..., 2] = 1
        pos = np.stack([xx, yy, np.zeros_like(xx)], axis=-1)
        write_frame_exr(frame_path(root, i), noisy, albedo, normal, pos, np.ones((h, w), np.float32))
        write_rgb(reference_path(root, i), ref)
        frames.append({"index": i, "world_to_clip": np.eye(4).tolist(), "camera_position": [0.0, 0.0, 1.0],
                       "jitter": [0.0, 0.0], "reference_half_psnr": 40.0 + 0.1 * i})
    write_manifest(root, {"format_version": 1, "complete": True, "scene": {"name": name},
                          "resolution": [w, h], "frame_count": n, "spp": {"frame": 1, "reference": 64},
                          "mitsuba": {"version": "test", "variant": "none"}, "frames": frames})
    return root


class _HostTimed(Denoiser):
    """Test denoisers in NumPy; their one stage is timed on the host (no OpenCL here)."""

    host_stage = "filter"
    timed_on = "host"


class BoxBlur(_HostTimed):
    name = "test-box"
    summary = "box filter of the noisy colour (test only)"
    params = (Param("radius", 2, "half width in pixels", minimum=0, maximum=16),)

    def _process(self, frame):
        r = self.p.radius
        c = np.nan_to_num(frame.color)
        pad = np.pad(c, ((r, r), (r, r), (0, 0)), mode="edge")
        acc = np.zeros_like(c)
        for dy in range(2 * r + 1):
            for dx in range(2 * r + 1):
                acc += pad[dy:dy + c.shape[0], dx:dx + c.shape[1]]
        return acc / (2 * r + 1) ** 2


class Crash(_HostTimed):
    name = "test-crash"
    summary = "fails at frame 3 (test only)"
    params = ()

    def reset(self):
        self.n = 0

    def _process(self, frame):
        self.n += 1
        if self.n > 3:
            raise RuntimeError("simulated kernel failure")
        return np.nan_to_num(frame.color)


@pytest.fixture(autouse=True)
def _test_denoisers():
    with registry.registered({"test-box": BoxBlur, "test-crash": Crash}):
        yield


@pytest.fixture(scope="module")
def seqs(tmp_path_factory):
    root = tmp_path_factory.mktemp("seq")
    a = write_sequence(root / "a", name="alpha", seed=1)
    b = write_sequence(root / "b", name="beta", seed=2, moving=False)
    return a, b


def run_cli(*argv):
    # Reuse is tested on its own (test_identical_second_run_reuses_outputs), with its own cache.
    argv = [str(a) for a in argv]
    if "--cache" not in argv:
        argv.append("--no-reuse")
    return cli.main(["run", "--no-progress", *argv])


@pytest.fixture(scope="module")
def result(seqs, tmp_path_factory):
    out = tmp_path_factory.mktemp("res") / "r"
    with registry.registered({"test-box": BoxBlur, "test-crash": Crash}):
        rc = cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seqs[0]), "--sequence", str(seqs[1]),
                       "--denoisers", "test-box,test-crash", "--param", "test-box.radius=3", "--warmup", "2",
                       "--out", str(out)])
    assert rc == 1  # test-crash failed: the report is written and the status says so
    return out


def test_outputs_written(result):
    res = json.loads((result / "results.json").read_text())
    assert [s["name"] for s in res["scenes"]] == ["alpha", "beta"]
    for s in res["scenes"]:
        box = s["runs"]["test-box"]
        assert box["status"] == "ok" and box["frames_done"] == N
        for k in ("exr", "png", "flip", "relmse"):
            assert sorted(os.listdir(result / box["outputs"][k])) == [f"{i:04d}.{'exr' if k == 'exr' else 'png'}"
                                                                        for i in range(N)]
        assert len(os.listdir(result / s["inputs"]["input"])) == N
        assert len(os.listdir(result / s["inputs"]["reference"])) == N
    assert res["methods"][0]["params"] == {"radius": 3}
    assert res["environment"]["device"]["device"]
    for f in ("metrics.json", "metrics.csv", "report.html", "report.md"):
        assert (result / f).is_file()


def test_exr_output_is_the_denoised_frame(result, seqs):
    from denoisebench.core.exr import read_rgb
    from denoisebench.core.sequence import Sequence

    seq = Sequence(seqs[0])
    want = BoxBlur(None, W, H, radius=3)._process(seq.frame(4))
    got = read_rgb(result / "alpha" / "test-box" / "exr" / "0004.exr")
    # Half floats (the default): the output rounded to float16, bit for bit.
    np.testing.assert_array_equal(got, want.astype(np.float16).astype(np.float32))


def test_exr_float_and_no_exr(seqs, tmp_path):
    from denoisebench.core.exr import read_rgb
    from denoisebench.core.sequence import Sequence

    assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--warmup", "2", "--out", tmp_path / "f",
                   "--exr", "float") == 0
    want = BoxBlur(None, W, H)._process(Sequence(seqs[0]).frame(4))
    np.testing.assert_array_equal(read_rgb(tmp_path / "f" / "alpha" / "test-box" / "exr" / "0004.exr"), want)
    assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--warmup", "2", "--out", tmp_path / "n",
                   "--no-exr") == 0
    run = json.loads((tmp_path / "n" / "results.json").read_text())["scenes"][0]["runs"]["test-box"]
    assert "exr" not in run["outputs"] and not (tmp_path / "n" / "alpha" / "test-box" / "exr").exists()
    assert sorted(os.listdir(tmp_path / "n" / "alpha" / "test-box")) == ["flip", "png", "relmse"]
    # The metrics are the same whatever the EXRs are written as.
    mf, mn = (json.loads((tmp_path / d / "metrics.json").read_text())["results"]["alpha"]["test-box"]["frames"]
              for d in ("f", "n"))
    assert {k: v for k, v in mf.items() if not k.startswith("time")} == \
        {k: v for k, v in mn.items() if not k.startswith("time")}
    assert "[EXR]" not in (tmp_path / "n" / "report.md").read_text()


def test_failure_mid_run_is_recorded_and_others_kept(result):
    res = json.loads((result / "results.json").read_text())
    crash = res["scenes"][0]["runs"]["test-crash"]
    assert crash["status"] == "failed"
    assert "simulated kernel failure" in crash["error"] and crash["frames_done"] == 3
    md = (result / "report.md").read_text()
    assert "test-crash" in md and "simulated kernel failure" in md
    assert "failed" in (result / "report.html").read_text()
    m = json.loads((result / "metrics.json").read_text())
    assert set(m["results"]["alpha"]) == {"test-box"}
    assert "simulated kernel failure" in (result / "run.log").read_text()


def test_summary_printed(seqs, tmp_path, capsys):
    out = tmp_path / "p"
    assert run_cli("--sequence", seqs[1], "--denoisers", "test-box", "--warmup", "1", "--out", out) == 0
    text = capsys.readouterr().out
    # A terminal table, not Markdown: no pipes or bold markers; then the report and a final line.
    assert "method" in text and "test-box" in text and "PSNR" in text and "| method" not in text and "**" not in text
    assert f"report: {(out / 'report.html').resolve()}" in text
    assert "denoisebench: done in " in text and "1 of 1 method runs succeeded" in text


def test_markdown_values_match_metrics(result):
    m = json.loads((result / "metrics.json").read_text())
    psnr = m["results"]["alpha"]["test-box"]["summary"]["psnr"]["mean"]
    md = (result / "report.md").read_text()
    assert f"{psnr:.2f}" in md
    assert "reference noise ceiling" in md


def test_report_regenerates_without_recomputing(result, capsys):
    html = result / "report.html"
    before = html.read_text()
    html.unlink()
    (result / "report.md").unlink()
    mtime = (result / "metrics.json").stat().st_mtime_ns
    assert cli.main(["report", str(result)]) == 0
    assert html.read_text() == before
    assert (result / "metrics.json").stat().st_mtime_ns == mtime
    assert "report:" in capsys.readouterr().out


def test_existing_result_is_not_overwritten(result, seqs, capsys):
    before = (result / "results.json").read_bytes()
    assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--out", result) == 2
    err = capsys.readouterr().err
    assert "--force" in err and err.count("\n") == 1
    assert (result / "results.json").read_bytes() == before


def test_force_replaces(seqs, tmp_path):
    out = tmp_path / "f"
    assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--out", out) == 0
    assert run_cli("--sequence", seqs[1], "--denoisers", "test-box", "--out", out, "--force") == 0
    res = json.loads((out / "results.json").read_text())
    assert [s["name"] for s in res["scenes"]] == ["beta"]
    assert not (out / "alpha").exists()


def test_default_out_is_new_timestamped_folder(seqs, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli("--sequence", seqs[1], "--denoisers", "test-box") == 0
    assert run_cli("--sequence", seqs[1], "--denoisers", "test-box") == 0
    dirs = sorted(os.listdir(tmp_path / "results"))
    assert len(dirs) == 2 and all((tmp_path / "results" / d / "report.html").is_file() for d in dirs)


@pytest.mark.parametrize("args, words", [
    (["--denoisers", "nope"], ["unknown denoiser 'nope'", "test-box"]),
    (["--denoisers", "test-box", "--param", "test-box.size=3"], ["unknown parameter 'size'", "radius"]),
    (["--denoisers", "test-box", "--param", "test-box.radius=big"], ["radius", "int"]),
    (["--denoisers", "test-box", "--param", "test-box.radius=99"], ["maximum"]),
    (["--denoisers", "test-box", "--param", "radius=2"], ["METHOD.NAME=VALUE"]),
    (["--denoisers", "test-box", "--param", "gf.radius=2"], ["not among the denoisers run"]),
    (["--denoisers", "test-box", "--scenes", "atlantis"], ["unknown scene 'atlantis'", "valid"]),
    (["--denoisers", "test-box", "--preset", "huge"], ["unknown preset", "quick"]),
    (["--denoisers", "test-box", "--device", "no-such-device"], ["unknown OpenCL device", "valid"]),
    (["--denoisers", "test-box", "--tonemap", "filmic"], ["tonemap", "reinhard"]),
])
def test_bad_input_one_line_exit_2(seqs, tmp_path, capsys, args, words):
    out = tmp_path / "bad"
    argv = list(args)
    if "--scenes" not in argv:
        argv += ["--sequence", str(seqs[0])]
    assert run_cli(*argv, "--out", out) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    assert not out.exists()


def test_unwritable_out_dir(seqs, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--out", ro / "x") == 2
        err = capsys.readouterr().err
        assert "not writable" in err and err.count("\n") == 1
    finally:
        ro.chmod(0o700)


def test_out_dir_under_a_file(seqs, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--out", tmp_path / "file" / "x") == 2
    err = capsys.readouterr().err
    assert "not writable" in err and err.count("\n") == 1


def test_missing_sequence(tmp_path, capsys):
    assert run_cli("--sequence", tmp_path / "none", "--denoisers", "test-box", "--out", tmp_path / "o") == 2
    assert "not a sequence" in capsys.readouterr().err


def test_denoiser_that_fails_to_load_is_recorded(seqs, tmp_path, monkeypatch):
    def broken(name):
        if name == "test-crash":
            from denoisebench.core.errors import InputError

            raise InputError("denoiser 'test-crash' failed to load from x:y: ImportError: boom")
        return real(name)

    real = registry.get
    monkeypatch.setattr(registry, "get", broken)
    out = tmp_path / "l"
    assert run_cli("--sequence", seqs[1], "--denoisers", "test-box,test-crash", "--out", out) == 1
    res = json.loads((out / "results.json").read_text())
    run = res["scenes"][0]["runs"]["test-crash"]
    assert run["status"] == "failed" and "boom" in run["error"]
    assert res["scenes"][0]["runs"]["test-box"]["status"] == "ok"


class NeedsDirect(_HostTimed):
    name = "test-direct"
    summary = "returns the direct channel (test only)"
    inputs = ("direct",)

    def _process(self, frame):
        return frame.direct


def test_denoiser_needing_a_channel_the_sequence_lacks(seqs, tmp_path, capsys):
    # The version-1 test sequences have no optional channels: one line, before any frame is run.
    out = tmp_path / "d"
    with registry.registered({"test-direct": NeedsDirect}):
        assert run_cli("--sequence", seqs[1], "--denoisers", "test-box,test-direct", "--out", out) == 1  # a failed method: exit 1, report written
    res = json.loads((out / "results.json").read_text())
    run = res["scenes"][0]["runs"]["test-direct"]
    assert run["status"] == "failed" and run["frames_done"] == 0
    assert run["error"] == "test-direct needs direct; the sequence lacks it"
    assert res["scenes"][0]["runs"]["test-box"]["status"] == "ok"
    assert next(m for m in res["methods"] if m["name"] == "test-direct")["inputs"] == ["direct"]


def test_report_on_non_result(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "not a denoisebench result" in capsys.readouterr().err


def test_identical_second_run_reuses_outputs(seqs, tmp_path):
    from denoisebench.core.exr import read_rgb

    cache = tmp_path / "cache"
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    common = ["--sequence", seqs[0], "--denoisers", "test-box", "--cache", cache]
    assert run_cli(*common, "--out", a) == 0
    assert run_cli(*common, "--out", b) == 0
    assert run_cli(*common, "--out", c, "--param", "test-box.radius=1") == 0
    ra, rb, rc = (json.loads((d / "results.json").read_text())["scenes"][0]["runs"]["test-box"] for d in (a, b, c))
    assert "reused" not in ra and rb["reused"]["measured"] and "reused" not in rc
    np.testing.assert_array_equal(read_rgb(a / "alpha/test-box/exr/0005.exr"), read_rgb(b / "alpha/test-box/exr/0005.exr"))
    ma, mb = (json.loads((d / "metrics.json").read_text())["results"]["alpha"]["test-box"] for d in (a, b))
    assert ma["summary"] == mb["summary"] and ma["timing"]["total"] == mb["timing"]["total"]
    assert "reused from an identical earlier run" in (b / "report.md").read_text()
    for f in ("alpha/input/0003.png", "alpha/reference/0003.png", "alpha/test-box/flip/0003.png"):
        assert os.stat(a / f).st_ino == os.stat(b / f).st_ino  # linked, not copied or recomputed
    d = tmp_path / "d"
    assert run_cli(*common, "--out", d, "--no-reuse") == 0
    assert "reused" not in json.loads((d / "results.json").read_text())["scenes"][0]["runs"]["test-box"]


# A non-default value for every recorded option of run (harness/options.py); the test below fails for an
# option that is added without one, so the recorded command cannot silently drop it.
OPTION_SAMPLES = {
    "--denoisers": ["test-box,noisy"], "--scenes": ["cornell,room"], "--scene-dir": ["/tmp/scenes dir"],
    "--preset": ["smoke"], "--param": ["test-box.radius=1", "--param", "noisy.x=2"], "--device": ["cpu"],
    "--cache": ["/tmp/c"], "--sequence": ["/tmp/s 1", "--sequence", "/tmp/s2"], "--frames": ["7"],
    "--size": ["96x54"], "--exposure": ["1.5"], "--tonemap": ["aces"], "--warmup": ["2"], "--no-reuse": [],
    "--ratio": ["test-box/noisy"], "--columns": ["psnr,ssim"], "--exr": ["float"], "--no-exr": [],
    "--emission": ["filter"], "--block-grid": ["none"], "--metrics": ["+cvvdp"], "--ref-ceiling": ["40"],
    "--workers": ["2"], "--scheduler": ["tcp://h:1"], "--scheduler-timeout": ["3"],
}
EXCLUSIVE = {"--no-exr": "--exr", "--scheduler": "--workers"}


def test_the_recorded_command_reproduces_every_option():
    """argparse, RunConfig and the recorded command come from one declaration: a config made from every
    option set to a non-default value survives command -> parse -> config unchanged."""
    import argparse
    import shlex

    from denoisebench.harness.options import add_arguments, command_line, config, run_options

    recorded = [o for o in run_options("run") if o.record]
    assert sorted(o.flag for o in recorded) == sorted(OPTION_SAMPLES)
    parser = argparse.ArgumentParser()
    add_arguments(parser, run_options("run"))
    for drop in (set(EXCLUSIVE), set(EXCLUSIVE.values())):  # each side of the exclusive pairs once
        argv = [t for flag, vals in OPTION_SAMPLES.items() if flag not in drop for t in (flag, *vals)]
        cfg = config(parser.parse_args(argv))
        line = command_line(cfg)
        again = config(parser.parse_args(shlex.split(line)[2:]))
        assert again == cfg, line
        assert all(flag in line for flag in OPTION_SAMPLES if flag not in drop), line
    assert command_line(config(parser.parse_args([]))) == "denoisebench run --denoisers " + \
        ",".join(config(parser.parse_args([])).denoisers) + " --preset quick"


def test_rerunning_the_recorded_command_reuses_every_method(seqs, tmp_path):
    """The recorded command is equivalent: run again, it finds the same reuse key for every method."""
    import shlex

    cache = tmp_path / "cache"
    a = tmp_path / "a"
    assert run_cli("--sequence", seqs[0], "--denoisers", "test-box,noisy", "--cache", cache, "--warmup", "2",
                   "--param", "test-box.radius=1", "--exposure", "0.5", "--tonemap", "reinhard", "--no-exr",
                   "--block-grid", "none", "--emission", "filter", "--out", a) == 0
    command = json.loads((a / "results.json").read_text())["command"]
    argv = shlex.split(command)
    assert argv[:2] == ["denoisebench", "run"]
    b = tmp_path / "b"
    assert cli.main([*argv[1:], "--no-progress", "--out", str(b)]) == 0
    runs = json.loads((b / "results.json").read_text())["scenes"][0]["runs"]
    assert set(runs) == {"test-box", "noisy"} and all("reused" in r for r in runs.values()), runs


def test_reference_ceiling_uses_the_metrics_display_encoding(tmp_path):
    from denoisebench.harness.previews import reference_noise_psnr
    from denoisebench.metrics.display import DisplayTransform
    from denoisebench.metrics.image import psnr
    from denoisebench.core.exr import write_exr
    from denoisebench.core.sequence import COLOR, HALF_A, HALF_B, Sequence

    root = write_sequence(tmp_path / "halves", n=2)
    rng = np.random.default_rng(3)
    expected = []
    t = DisplayTransform()
    for i in range(2):
        a = rng.uniform(0, 2, (H, W, 3)).astype(np.float32)
        b = (a + rng.normal(0, 0.05, a.shape)).clip(0).astype(np.float32)
        planes = {}
        for names, img in ((COLOR, (a + b) / 2), (HALF_A, a), (HALF_B, b)):
            planes.update({n: img[..., c] for c, n in enumerate(names)})
        write_exr(reference_path(root, i), planes)
        expected.append(psnr(t.encode(a), t.encode(b)))
    got = reference_noise_psnr(Sequence(root), t)
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    # Not the manifest's linear-domain value (40.0, 40.1).
    assert abs(got[0] - 40.0) > 0.5


def test_psnr_corrected_in_csv_and_reports(tmp_path):
    """A sequence whose references carry their two halves gets psnr_corrected rows and report cells."""
    from denoisebench.metrics.io import read_metrics_csv
    from denoisebench.core.sequence import write_reference_exr

    root = write_sequence(tmp_path / "halves", name="halves", n=3, moving=False)
    rng = np.random.default_rng(4)
    for i in range(3):
        from denoisebench.core.sequence import Sequence

        ref = Sequence(root).reference(i)
        a, b = (ref + rng.normal(0, 0.002, ref.shape).astype(np.float32) for _ in range(2))
        write_reference_exr(reference_path(root, i), (a + b) / 2, a, b)
    out = tmp_path / "r"
    assert run_cli("--sequence", root, "--denoisers", "test-box", "--warmup", "0", "--out", out) == 0
    rows = [r for r in read_metrics_csv(out) if r["metric"] == "psnr_corrected"]
    assert [r["frame"] for r in rows] == [0, 1, 2]
    psnr = {r["frame"]: r["value"] for r in read_metrics_csv(out) if r["metric"] == "psnr"}
    assert all(r["value"] > psnr[r["frame"]] for r in rows)
    m = json.loads((out / "metrics.json").read_text())
    mean = m["results"]["halves"]["test-box"]["summary"]["psnr_corrected"]["mean"]
    for name in ("report.md", "report.html"):
        text = (out / name).read_text()
        assert "PSNR corrected" in text and f"{mean:.2f}" in text
    assert "need no correction" in (out / "report.md").read_text()


class _Tiles(BoxBlur):
    """A method on 16-pixel tiles that never move: it declares its own grid."""

    name = "test-tiles"

    class Grid:
        bs = 16

        def origin(self, frame):
            return (-3, -5)

        def describe(self):
            return {"block_size": 16, "offsets": False, "source": "test"}

    @classmethod
    def block_grid(cls, values, width, height):
        return cls.Grid()


def test_block_grid_is_the_methods_own_or_the_one_named(seqs, tmp_path, capsys):
    """A method that declares a grid is scored on it; the others on --block-grid's method's grid (BMFR's
    by default, with this run's parameters for it), or on none."""
    from denoisebench.denoisers.bmfr import BlockGrid

    def origins(out, method):
        m = json.loads((out / "metrics.json").read_text())["results"]
        return next(iter(m.values()))[method]["block_grid"]

    with registry.registered({"test-tiles": _Tiles}):
        a = tmp_path / "a"
        assert run_cli("--sequence", seqs[0], "--denoisers", "test-box,test-tiles", "--warmup", "1",
                       "--out", a) == 0
        grid = BlockGrid(W, H, 32)
        assert origins(a, "test-box")["origins"] == [list(grid.origin(i)) for i in range(N)]
        assert origins(a, "test-tiles") == {"block_size": 16, "origins": [[-3, -5]] * N}
        sc = json.loads((a / "results.json").read_text())["scenes"][0]
        assert sc["block_grid"]["method"] == "bmfr" and sc["block_grid"]["block_size"] == 32

        b = tmp_path / "b"
        assert run_cli("--sequence", seqs[0], "--denoisers", "test-box,test-tiles", "--warmup", "1",
                       "--block-grid", "none", "--out", b) == 0
        assert origins(b, "test-box") is None and origins(b, "test-tiles")["block_size"] == 16
        res = json.loads((b / "results.json").read_text())
        assert res["scenes"][0]["block_grid"] is None and "--block-grid none" in res["command"]

        c = tmp_path / "c"
        assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--warmup", "1",
                       "--block-grid", "test-tiles", "--out", c) == 0
        assert origins(c, "test-box") == {"block_size": 16, "origins": [[-3, -5]] * N}
        capsys.readouterr()
        for bad, why in (("svgf", "works on no block grid"), ("no-such", "unknown denoiser")):
            assert run_cli("--sequence", seqs[0], "--denoisers", "test-box", "--block-grid", bad,
                           "--out", tmp_path / bad) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and why in err[0], err


def test_every_metric_computed_is_in_the_one_metric_table(result):
    """What the metrics compute and what the reports label come from metrics/table.py: every per-frame key
    in metrics.json is declared there, and every declared image, temporal and block metric is computed."""
    from denoisebench.metrics import table
    from denoisebench.reports import model
    from denoisebench.reports.format import fmt

    m = json.loads((result / "metrics.json").read_text())["results"]
    r = next(iter(m.values()))["test-box"]
    computed = {k for kind in ("image", "temporal", "block") for k in table.keys(kind)}
    assert computed - {"psnr_corrected"} <= set(r["frames"])  # this sequence's references have no halves
    # The rest are parts of a declared metric (outliers_negative, time_ms_<stage>) or the error by class.
    rest = {k for k in set(r["frames"]) - set(table.BY_KEY)
            if not k.startswith("class_") and not any(k.startswith(d + "_") for d in table.BY_KEY)}
    assert not rest, rest
    assert {k for k, *_ in model.METRICS} == {x.key for x in table.METRICS if x.label}
    assert fmt(31.23456, "psnr") == "31.23" and fmt(0.912345, "ssim") == "0.9123"


def test_temporal_and_block_metrics_in_every_frame(result):
    from denoisebench.denoisers.bmfr import BlockGrid
    from denoisebench.metrics.io import read_metrics_csv

    res = json.loads((result / "results.json").read_text())
    m = json.loads((result / "metrics.json").read_text())["results"]
    rows = read_metrics_csv(result)
    for s in res["scenes"]:
        r = m[s["dir"]]["test-box"]
        grid = BlockGrid(s["width"], s["height"], 32)
        assert s["block_grid"]["block_size"] == 32 and s["block_grid"]["offsets"] is True
        assert r["block_grid"]["origins"] == [list(grid.origin(i)) for i in range(N)]
        # Flicker and tPSNR warped on every frame after the first, moving camera or not.
        assert r["frames"]["flicker"][0] is None and None not in r["frames"]["flicker"][1:]
        assert None not in r["frames"]["tpsnr_warped"][1:] and None not in r["frames"]["trmae"][1:]
        assert r["summary"]["flicker"]["mean"] is not None and set(r["undefined"]) == {"flicker_ref"}  # no halves
        got = {(x["metric"], x["frame"]) for x in rows if x["scene"] == s["dir"] and x["method"] == "test-box"}
        for k in ("flicker", "tpsnr_warped", "trmae"):
            assert {f for name, f in got if name == k} == set(range(1, N))
        assert {f for name, f in got if name == "blockiness"} == set(range(N))
    # Both write one camera for every frame (alpha moves its content, not the camera).
    assert all(m[s["dir"]]["test-box"]["static"] == [None] + [True] * (N - 1) for s in res["scenes"])


def test_every_frame_is_denoised_before_any_is_scored(seqs, tmp_path, monkeypatch):
    """The device is the method's alone while it is timed: no frame is scored until the last one is
    denoised (in-process scoring here, so the order can be watched; the pool runs the same code)."""
    from denoisebench.harness.config import RunConfig
    from denoisebench.harness.pipeline import execute
    from denoisebench.metrics import sequence as metrics_sequence

    events = []
    score = metrics_sequence.frame_values
    monkeypatch.setattr(metrics_sequence, "frame_values", lambda *a, **k: (events.append("score"), score(*a, **k))[1])

    class Watched(BoxBlur):
        name = "test-watched"

        def _process(self, frame):
            events.append("denoise")
            return super()._process(frame)

    with registry.registered({"test-watched": Watched}):
        execute(RunConfig(sequences=[seqs[0]], denoisers=["test-watched", "test-watched"], out=tmp_path / "r",
                          warmup=1, progress=False, reuse=False, metrics_workers=1))
    assert events == ["denoise"] * N + ["score"] * N
    assert not list((tmp_path / "r").glob(".shared-*"))  # the denoised frames' scratch is gone


def test_json_summary_for_a_ci_and_the_version(seqs, tmp_path, capsys):
    out, summary = tmp_path / "r", tmp_path / "summary.json"
    assert run_cli("--sequence", seqs[0], "--denoisers", "test-box,test-crash", "--warmup", "2", "--out", out,
                   "--json", summary) == 1  # test-crash fails: exit status 1, the summary says so too
    doc = json.loads(summary.read_text())
    assert doc["format"] == "denoisebench-summary" and doc["version"] == 1 and doc["exit_status"] == 1
    (scene,) = doc["scenes"]
    box = scene["runs"]["test-box"]
    assert box["status"] == "ok" and box["metrics"]["psnr"]["rank"] == 1 and box["metrics"]["psnr"]["best"]
    m = json.loads((out / "metrics.json").read_text())["results"][scene["dir"]]["test-box"]["summary"]["psnr"]
    assert box["metrics"]["psnr"]["mean"] == m["mean"] and box["metrics"]["psnr"]["ci_low"] == m["ci_low"]
    assert scene["runs"]["test-crash"]["status"] == "failed" and doc["failed"][0]["method"] == "test-crash"
    assert doc["metrics"]["psnr"] == {"label": "PSNR", "better": "high", "unit": "dB"}
    assert f"summary: {summary.resolve()}" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("denoisebench ")
