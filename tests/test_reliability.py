"""What a hostile or careless user does to `run`, `report`, `bench` and `export-bmfr`: one line, right status."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from denoisebench.denoisers.base import Param
from denoisebench.core.errors import InputError
from denoisebench.harness import cli
from test_run import write_sequence

pytestmark = pytest.mark.slow


def run(*argv):
    return cli.main(["run", "--no-progress", "--no-reuse", *[str(a) for a in argv]])


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("size", [1, 2])
def test_tiny_images_run_every_method_and_explain_missing_ssim(tmp_path, size):
    seq = write_sequence(tmp_path / "s", name="tiny", w=size, h=size, n=3)
    out = tmp_path / "r"
    # The synthetic sequence has no light-split channels: SVGF filters the colour alone.
    assert run("--sequence", seq, "--warmup", "0", "--param", "svgf.split=false", "--param", "svgf.emission=false",
               "--out", out) == 0
    res = json.loads((out / "results.json").read_text())
    assert {m: r["status"] for m, r in res["scenes"][0]["runs"].items()} == dict.fromkeys(
        ("noisy", "accumulate", "bmfr", "svgf", "gf"), "ok")
    m = json.loads((out / "metrics.json").read_text())["results"]["tiny"]["bmfr"]
    assert m["summary"]["ssim"]["mean"] is None and m["summary"]["psnr"]["mean"] is not None
    assert "11x11" in m["undefined"]["ssim"]
    md = (out / "report.md").read_text()
    assert "–" in md and "11x11" in md
    assert "11x11" in (out / "report.html").read_text()


def test_failed_method_exits_1_with_the_report(tmp_path, capsys):
    seq = write_sequence(tmp_path / "s", n=3)
    out = tmp_path / "r"
    # A parameter the method accepts but that makes it fail at run time: a plugin that does not load.
    assert run("--sequence", seq, "--denoisers", "noisy,no-such-plugin-x", "--out", out) == 2  # unknown: input error
    assert run("--sequence", seq, "--denoisers", "noisy", "--warmup", "0", "--out", out) == 0
    from denoisebench.denoisers import registry

    class Broken:
        name = "broken"
        params = ()

        def __init__(self, *a, **k):
            raise RuntimeError("cannot build")

        @classmethod
        def resolve(cls, values):
            return {}

        @classmethod
        def describe(cls):
            return {"name": "broken", "params": []}

    registry.register("broken", Broken)
    try:
        out2 = tmp_path / "r2"
        assert run("--sequence", seq, "--denoisers", "broken", "--warmup", "0", "--out", out2) == 1
        assert (out2 / "report.html").is_file() and "broken on synthetic" in capsys.readouterr().err
    finally:
        registry.unregister("broken")


def test_warmup_at_or_above_frame_count_is_one_line(tmp_path, capsys):
    seq = write_sequence(tmp_path / "s", n=3)
    assert run("--sequence", seq, "--denoisers", "noisy", "--warmup", "3", "--out", tmp_path / "r") == 2
    assert "--warmup 3 leaves no frame" in one_line(capsys)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("text", ["nan", "inf", "-inf"])
def test_non_finite_float_parameters_are_rejected(text, tmp_path, capsys):
    p = Param("alpha_min", 0.2, "doc", minimum=0.0, maximum=1.0)
    with pytest.raises(InputError, match="finite"):
        p.validate(p.parse(text), "accumulate")
    seq = write_sequence(tmp_path / "s", n=3)
    assert run("--sequence", seq, "--denoisers", "accumulate", "--param", f"accumulate.alpha_min={text}",
               "--out", tmp_path / "r") == 2
    assert "finite" in one_line(capsys)


def test_undecodable_names_are_one_line(tmp_path, capsys):
    bad = os.fsdecode(b"sc\xffene.xml")
    assert cli.main(["render", str(tmp_path / bad)]) == 2
    assert "not valid UTF-8" in one_line(capsys)
    seq = write_sequence(tmp_path / "s", n=3)
    assert run("--sequence", seq, "--denoisers", "noisy", "--out", tmp_path / os.fsdecode(b"out\xfe")) == 2
    err = one_line(capsys)
    assert "--out" in err and "not valid UTF-8" in err
    assert not any(p.name.startswith("out") for p in tmp_path.iterdir())


def test_output_paths_under_a_file_fail_before_any_work(tmp_path, capsys, monkeypatch):
    seq = write_sequence(tmp_path / "s", n=2)
    (tmp_path / "file").write_text("")
    assert cli.main(["export-bmfr", str(seq), str(tmp_path / "file" / "x")]) == 2
    assert "not writable" in one_line(capsys)
    import denoisebench.harness.bench as bench

    def no(*a, **k):
        raise AssertionError("benchmark ran")

    monkeypatch.setattr(bench, "bench", no)
    assert cli.main(["bench", "noisy", "--json", str(tmp_path / "file" / "b.json"), "--no-progress"]) == 2
    assert "--json" in one_line(capsys)
    assert cli.main(["bench", "noisy", "--json", str(tmp_path), "--no-progress"]) == 2
    assert "is a directory" in one_line(capsys)


@pytest.fixture(scope="module")
def small_result(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    seq = write_sequence(d / "s", name="alpha", n=3)
    out = d / "r"
    assert run("--sequence", seq, "--denoisers", "noisy,accumulate", "--warmup", "0", "--out", out) == 0
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_report_on_a_damaged_folder_warns_and_marks(small_result, tmp_path, capsys):
    import shutil

    out = _copy(small_result, tmp_path / "damaged")
    shutil.rmtree(out / "alpha" / "accumulate" / "exr")
    (out / "alpha" / "accumulate" / "png" / "0001.png").unlink()
    assert cli.main(["report", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "accumulate" in err and "exr 3 of 3 frames" in err and "png 1 of 3" in err
    page = (out / "report.html").read_text()
    assert "Missing outputs" in page and "outputs missing" in page
    assert "Missing outputs" in (out / "report.md").read_text()
    data = json.loads(page.split("id='report-data'>")[1].split("</script>")[0])
    acc = next(m for m in data["scenes"][0]["methods"] if m["name"] == "accumulate")
    assert acc["ok"] is False and "outputs missing" in acc["error"]


@pytest.mark.parametrize("path, value", [
    (("results", "alpha", "noisy", "summary", "psnr", "mean"), "12.5"),
    (("results", "alpha", "noisy", "summary", "psnr", "mean"), [1, 2]),
    (("results", "alpha", "noisy", "frames", "psnr"), "x"),
    (("results", "alpha", "noisy", "timing", "total", "median"), {"a": 1}),
])
def test_wrong_types_in_metrics_json_are_one_line(small_result, tmp_path, capsys, path, value):
    out = _copy(small_result, tmp_path / "typed")
    doc = json.loads((out / "metrics.json").read_text())
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    (out / "metrics.json").write_text(json.dumps(doc))
    assert cli.main(["report", str(out)]) == 2
    err = one_line(capsys)
    assert ".".join(path) in err and "expected" in err


def test_wrong_types_in_results_json_are_one_line(small_result, tmp_path, capsys):
    out = _copy(small_result, tmp_path / "typed")
    doc = json.loads((out / "results.json").read_text())
    doc["scenes"][0]["width"] = "wide"
    (out / "results.json").write_text(json.dumps(doc))
    assert cli.main(["report", str(out)]) == 2
    assert "scenes[0].width" in one_line(capsys)


@pytest.mark.parametrize("version", [2, 0, "1", None])
def test_unknown_results_version_is_one_line(small_result, tmp_path, capsys, version):
    from denoisebench.reports.schema import RESULTS_VERSION

    out = _copy(small_result, tmp_path / "versioned")
    doc = json.loads((out / "results.json").read_text())
    if version is None:
        del doc["version"]
    else:
        doc["version"] = RESULTS_VERSION + 1 if version == 2 else version
    (out / "results.json").write_text(json.dumps(doc))
    assert cli.main(["report", str(out)]) == 2
    err = one_line(capsys)
    assert str(out / "results.json") in err and f"reads version {RESULTS_VERSION}" in err
    if version == 2:
        assert f"version {RESULTS_VERSION + 1} is newer" in err
    else:
        assert ("missing" if version is None else repr(version)) in err


def test_results_round_trip_at_the_current_version(small_result, tmp_path):
    from denoisebench.reports.schema import RESULTS_FORMAT, RESULTS_VERSION, read_results, write_results

    doc = read_results(small_result)
    assert (doc["format"], doc["version"]) == (RESULTS_FORMAT, RESULTS_VERSION)
    assert list(doc)[:2] == ["format", "version"]
    out = tmp_path / "again"
    out.mkdir()
    write_results(out, {k: v for k, v in doc.items() if k not in ("format", "version")})
    assert read_results(out) == doc
    assert (out / "results.json").read_bytes() == (small_result / "results.json").read_bytes()


def test_results_with_the_earlier_input_key_still_show_the_input(small_result, tmp_path):
    """Results written when the input preview's key was the input method's name are read with it as `input`."""
    import shutil

    from denoisebench.reports import markdown
    from denoisebench.reports.model import load
    from denoisebench.reports.schema import read_results

    out = tmp_path / "old"
    shutil.copytree(small_result, out)
    doc = json.loads((out / "results.json").read_text())
    for sc in doc["scenes"]:
        sc["inputs"] = {"noisy": sc["inputs"].pop("input"), "reference": sc["inputs"]["reference"]}
    (out / "results.json").write_text(json.dumps(doc))
    read = read_results(out)
    assert [sc["inputs"] for sc in read["scenes"]] == [sc["inputs"] for sc in read_results(small_result)["scenes"]]
    results, metrics = load(out)
    assert "[input](<" in markdown.render(results, metrics)


def test_names_cannot_break_the_html_or_markdown(tmp_path):
    name = "<!--<script>x</script>&<b>"
    seq = write_sequence(tmp_path / "s", name=name, n=3)
    out = tmp_path / "r"
    assert run("--sequence", seq, "--denoisers", "noisy", "--warmup", "0", "--out", out) == 0
    page = (out / "report.html").read_text()
    raw = page.split("id='report-data'>")[1].split("</script>")[0]
    assert "<" not in raw and ">" not in raw and "&" not in raw and "\\u003c!--\\u003cscript\\u003e" in raw
    assert json.loads(raw)["scenes"][0]["name"] == name
    assert name not in page and "&lt;!--&lt;script&gt;" in page
    import re

    md = (out / "report.md").read_text()
    assert name not in re.sub(r"`[^`]*`", "", md) and "&lt;!--&lt;script&gt;x&lt;/script&gt;&amp;&lt;b&gt;" in md


def test_reuse_key_holds_every_dependency_version(tmp_path, monkeypatch):
    from denoisebench.harness import reuse
    from denoisebench.core.sequence import Sequence

    seq = Sequence(write_sequence(tmp_path / "s", n=2))
    assert {"numpy", "scipy", "scikit-image", "colour-science", "numba", "mitsuba",
            "pyopencl"} <= set(reuse.DEPENDENCIES)
    from denoisebench.denoisers.baselines import Noisy

    key = reuse.run_key(seq, "noisy", Noisy, {}, {"device": "x"}, {"text": "d"}, 0)
    for dep in ("scikit-image", "numba", "colour-science", "scipy", "numpy"):
        real = reuse.dependency_versions()
        monkeypatch.setattr(reuse, "dependency_versions", lambda dep=dep, real=real: {**real, dep: "0.0-other"})
        assert reuse.run_key(seq, "noisy", Noisy, {}, {"device": "x"}, {"text": "d"}, 0) != key, dep
        monkeypatch.undo()


def test_reuse_key_covers_every_module_the_run_imports(tmp_path, monkeypatch):
    """The key hashes the import closure of the code that writes a stored run, not a kept list:
    core/exr.py (which writes the outputs) and lazily imported modules are in it, and a change to any
    of them gives a new key."""
    from denoisebench.denoisers.baselines import Noisy
    from denoisebench.harness import reuse
    from denoisebench.core.sequence import Sequence

    mods = reuse.code_modules((*reuse.RUN_ROOTS, Noisy.__module__))
    assert {"denoisebench.core.exr", "denoisebench.reports.images", "denoisebench.metrics.vdp",
            "denoisebench.metrics.classes", "denoisebench.denoisers.baselines", "denoisebench.denoisers.stages",
            "denoisebench.harness.methods"} <= set(mods)
    assert all(n.startswith("denoisebench") for n in mods)
    plugin = tmp_path / "plug_mod.py"
    plugin.write_text("def f():\n    from denoisebench.metrics import warp\n    from . import nothing\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"plug_mod", "denoisebench.metrics.warp"} <= set(reuse.code_modules(("plug_mod",)))

    seq = Sequence(write_sequence(tmp_path / "s", n=2))
    key = reuse.run_key(seq, "noisy", Noisy, {}, {"device": "x"}, {"text": "d"}, 0)
    exr = mods["denoisebench.core.exr"]
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda p: real(p) + (b"# edit" if p == exr else b""))
    assert reuse.run_key(seq, "noisy", Noisy, {}, {"device": "x"}, {"text": "d"}, 0) != key
    monkeypatch.undo()
    assert reuse.run_key(seq, "noisy", Noisy, {}, {"device": "x"}, {"text": "d"}, 0) == key


def test_reused_timings_are_labelled_and_the_ratio_needs_one_run():
    from denoisebench.reports import markdown, model
    from test_report import data as data_fixture

    results, metrics = data_fixture.__wrapped__()
    (t,) = model.scene_tables(results, metrics)
    assert model.ratio(t, ("bmfr", "svgf")) == pytest.approx(0.5)
    results["scenes"][0]["runs"]["svgf"]["reused"] = {"measured": "2025-12-31T09:00:00+00:00", "key": "k"}
    (t,) = model.scene_tables(results, metrics)
    assert model.ratio(t, ("bmfr", "svgf")) is None
    text = markdown.render(results, metrics)
    assert "BMFR / SVGF" not in text
    assert "2025-12-31T09:00:00+00:00 (reused)" in text and "2026-01-01T00:00:00+00:00 (this run)" in text
    from denoisebench.reports import html

    page = html.render(results, metrics)
    assert "BMFR / SVGF" not in page and "svgf at 2025-12-31T09:00:00+00:00" in page
    # Both reused from the same earlier run: one run's timings, so the ratio is shown.
    results["scenes"][0]["runs"]["bmfr"]["reused"] = {"measured": "2025-12-31T09:00:00+00:00", "key": "j"}
    (t,) = model.scene_tables(results, metrics)
    assert model.ratio(t, ("bmfr", "svgf")) == pytest.approx(0.5)


def test_non_finite_imported_buffers_are_counted_and_warned_once(tmp_path, capsys):
    from denoisebench.core.exr import read_rgb, write_rgb
    from denoisebench.core.sequence import Sequence, frame_path, read_frame_exr, write_frame_exr

    from denoisebench.renderer import camera

    seq = write_sequence(tmp_path / "s", n=3)
    m = json.loads((seq / "manifest.json").read_text())
    pose = camera.Pose(np.array([0.0, 0.0, 5.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]), 40.0)
    for fm in m["frames"]:
        fm["world_to_clip"] = camera.world_to_clip(pose, 97, 61).tolist()  # export needs an invertible camera
    (seq / "manifest.json").write_text(json.dumps(m))
    assert cli.main(["export-bmfr", str(seq), str(tmp_path / "b")]) == 0
    alb = read_rgb(tmp_path / "b" / "albedo1.exr")
    alb[0, :4, 0] = np.nan
    alb[5, 5, 1] = np.inf
    write_rgb(tmp_path / "b" / "albedo1.exr", alb)
    capsys.readouterr()
    assert cli.main(["import-bmfr", str(tmp_path / "b"), "--cache", str(tmp_path / "c")]) == 0
    io = capsys.readouterr()
    assert "non-finite" in io.err and "albedo 5" in io.err
    s = Sequence(io.out.strip())
    for i in range(len(s)):
        s.frame(i)
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "albedo 5" in err
    # A sequence without counts in its manifest: counted as frames load, still one warning.
    f = read_frame_exr(frame_path(seq, 2))
    f["normal"][1, 1] = np.nan
    write_frame_exr(frame_path(seq, 2), **f)
    s = Sequence(seq)
    for _ in range(2):
        for i in range(len(s)):
            s.frame(i)
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "frame 2" in err and "normal 3" in err
