"""`denoisebench sweep`: grid validation, and a 2x2 sweep at smoke size with its plots and the viewer."""
from __future__ import annotations

import json
import re

import pytest

from denoisebench.denoisers import registry
from denoisebench.denoisers.base import Param
from denoisebench.harness import cli
from test_run import BoxBlur, write_sequence


class Fragile(BoxBlur):
    name = "test-fragile"
    summary = "box filter that fails at frame 2 when asked to (test only)"
    params = BoxBlur.params + (Param("explode", False, "raise at frame 2"),)

    def _process(self, frame):
        if self.p.explode and frame.index == 2:
            raise RuntimeError("simulated failure")
        return super()._process(frame)


@pytest.fixture(autouse=True)
def _box():
    with registry.registered({"test-box": BoxBlur, "test-fragile": Fragile}):
        yield


@pytest.mark.parametrize("spec, words", [
    ("nosuch.radius=1,2", "unknown method 'nosuch'"),
    ("bmfr.nosuch=1,2", "bmfr has no parameter 'nosuch'"),
    ("bmfr.block_size=16,abc", "cannot read 'abc' as int"),
    ("bmfr.block_size=", "empty value list"),
    ("bmfr.block_size=16,,32", "empty value in the list"),
    ("bmfr.block_size=16,48", "48 is not one of"),
    ("bmfr.block_size=16,16", "listed twice"),
    ("bmfr.features=+nosuch", "'nosuch' is not one of"),
    ("bmfr.features=-depth", "not in the default"),
    ("bmfr-block_size=16", "not a grid axis"),
])
def test_bad_grid_one_line_with_the_form_exit_2(spec, words, tmp_path, capsys):
    assert cli.main(["sweep", spec, "--scenes", "room", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and words in err and "form: METHOD.PARAM=V1,V2,..." in err, err
    assert not (tmp_path / "o").exists()


def test_more_than_64_points_needs_yes(tmp_path, capsys):
    values = ",".join(str(r) for r in range(65))
    assert cli.main(["sweep", f"gf.radius={values}", "--scenes", "room", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "65 points" in err and "--yes" in err


def test_bad_size_list(tmp_path, capsys):
    assert cli.main(["sweep", "gf.radius=1,2", "--size", "320x180,", "--out", str(tmp_path / "o")]) == 2
    assert "WxH[,WxH...]" in capsys.readouterr().err


def test_out_of_range_value_is_refused_before_running(tmp_path, capsys):
    seq = write_sequence(tmp_path / "seq", name="alpha", n=4)
    assert cli.main(["sweep", "test-box.radius=1,99", "--sequence", str(seq), "--out", str(tmp_path / "a")]) == 2
    assert "above the maximum 16" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


def test_failed_grid_point_is_reported_and_the_rest_plotted(tmp_path):
    seq = write_sequence(tmp_path / "seq", name="alpha", n=4)
    out = tmp_path / "b"
    assert cli.main(["sweep", "test-fragile.radius=0,2", "test-fragile.explode=false,true", "--sequence", str(seq),
                     "--warmup", "1", "--no-progress", "--no-reuse", "--out", str(out)]) == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert [p["label"] for p in doc["points"]] == [
        "test-fragile[radius=0 explode=false]", "test-fragile[radius=0 explode=true]",
        "test-fragile[radius=2 explode=false]", "test-fragile[radius=2 explode=true]"]
    runs = json.loads((out / "sequences" / "results.json").read_text())["scenes"][0]["runs"]
    assert runs["test-fragile[radius=2 explode=true]"]["status"] == "failed"
    assert runs["test-fragile[radius=2 explode=false]"]["status"] == "ok"
    html = (out / "sweep.html").read_text()
    assert "Failed grid points" in html and "simulated failure" in html
    psnr = (out / "plots" / "test-fragile.radius-psnr.svg").read_text()
    assert "failed: alpha · test-fragile[radius=0 explode=true]" in psnr and psnr.count("<polyline") == 1
    # the resumed sweep (same grid, same folder) goes on without --force
    assert cli.main(["sweep", "test-fragile.radius=0,2", "test-fragile.explode=false,true", "--sequence", str(seq),
                     "--warmup", "1", "--no-progress", "--out", str(out)]) == 0


@pytest.fixture(scope="module")
def smoke_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    out = d / "s"
    import contextlib
    import io

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = cli.main(["sweep", "bmfr.block_size=16,32", "bmfr.taa=true,false", "--scenes", "room", "--preset", "smoke",
                       "--warmup", "2", "--no-progress", "--out", str(out), "--json", str(d / "sweep-summary.json")])
    assert rc == 0
    (d / "printed.txt").write_text(printed.getvalue())
    return out


@pytest.mark.slow
def test_sweep_marks_its_best_points_and_prints_and_writes_its_summary(smoke_sweep):
    printed = (smoke_sweep.parent / "printed.txt").read_text()
    # The terminal gets the table: every grid point, each column's best marked.
    assert "bmfr[block_size=16 taa=false]" in printed and "*: the best grid point" in printed
    table = [ln for ln in printed.splitlines() if ln.startswith("room")]
    assert len(table) == 4 and sum(ln.count("*") for ln in table) == 7  # six metrics and the time, one best each
    md = (smoke_sweep / "sweep.md").read_text()
    assert md.count("**") >= 14 and "best grid point" in md
    assert (smoke_sweep / "sweep.html").read_text().count("class='best' title='the best grid point") == 7
    doc = json.loads((smoke_sweep.parent / "sweep-summary.json").read_text())
    assert doc["format"] == "denoisebench-sweep-summary" and doc["version"] == 1 and len(doc["points"]) == 4
    runs = doc["runs"][0]["scenes"][0]["runs"]
    assert set(runs) == {p["label"] for p in doc["points"]}
    assert all(r["status"] == "ok" and r["metrics"]["psnr"]["mean"] > 10 for r in runs.values())


@pytest.mark.slow
def test_2x2_smoke_sweep_writes_the_plots(smoke_sweep):
    out = smoke_sweep
    doc = json.loads((out / "sweep.json").read_text())
    assert len(doc["points"]) == 4
    plots = sorted(p.name for p in (out / "plots").glob("*.svg"))
    for axis in ("bmfr.block_size", "bmfr.taa"):
        assert f"{axis}-psnr.svg" in plots and f"{axis}-flip_ldr.svg" in plots
        assert any(p.startswith(f"{axis}-time-") for p in plots)
    html = (out / "sweep.html").read_text()
    assert "Failed grid points" not in html
    # one line per scene, with dashed lines for the other axis' values, and CI bars
    psnr = (out / "plots" / "bmfr.block_size-psnr.svg").read_text()
    assert psnr.startswith("<svg xmlns=") and psnr.count("<polyline") == 2 and "95% CI" in psnr
    timing = (out / "plots" / "bmfr.block_size-time-room.svg").read_text()
    assert "fit" in timing and "total" in timing
    md = (out / "sweep.md").read_text()
    assert "](<plots/bmfr.block_size-psnr.svg>)" in md and "bmfr[block_size=16 taa=false]" in md
    res = json.loads((out / "smoke" / "results.json").read_text())
    assert all(r["status"] == "ok" for r in res["scenes"][0]["runs"].values())


@pytest.mark.slow
def test_repeated_sweep_reuses_every_point(smoke_sweep, tmp_path):
    out = tmp_path / "again"
    assert cli.main(["sweep", "bmfr.block_size=16,32", "bmfr.taa=true,false", "--scenes", "room", "--preset", "smoke",
                     "--warmup", "2", "--no-progress", "--out", str(out)]) == 0
    res = json.loads((out / "smoke" / "results.json").read_text())
    assert all(r.get("reused") for r in res["scenes"][0]["runs"].values())


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, None, "1"])
def test_a_sweep_file_of_another_version_is_refused(smoke_sweep, tmp_path, version):
    import shutil

    from denoisebench.core.errors import InputError
    from denoisebench.reports.sweep import write_sweep_reports

    out = tmp_path / "v"
    shutil.copytree(smoke_sweep, out)
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["version"] == 1
    if version is None:
        del doc["version"]
    else:
        doc["version"] = version
    (out / "sweep.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="sweep version") as e:
        write_sweep_reports(out)
    assert "\n" not in str(e.value)


@pytest.mark.slow
def test_the_sweeps_recorded_command_reproduces_it(smoke_sweep, tmp_path):
    import shlex

    argv = shlex.split(json.loads((smoke_sweep / "sweep.json").read_text())["command"])
    assert argv[:4] == ["denoisebench", "sweep", "bmfr.block_size=16,32", "bmfr.taa=true,false"]
    assert {"--scenes", "room", "--preset", "smoke", "--warmup", "2"} <= set(argv)
    out = tmp_path / "again"
    assert cli.main([*argv[1:], "--no-progress", "--out", str(out)]) == 0
    res = json.loads((out / "smoke" / "results.json").read_text())
    assert all(r.get("reused") for r in res["scenes"][0]["runs"].values())


@pytest.mark.slow
@pytest.mark.browser
def test_viewer_works_on_a_grid_point(smoke_sweep):
    from test_report_browser import ARGS, CHROMIUM, _need_browser

    _need_browser()
    from playwright.sync_api import sync_playwright

    label = "bmfr[block_size=16 taa=false]"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1360, "height": 1000})
        errors = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto((smoke_sweep / "smoke" / "report.html").as_uri())
        pg.wait_for_load_state("load")
        img = pg.locator("#viewer-room img.view-main")
        pg.locator(f"#viewer-room button[data-method='{label}']").click()
        pg.locator("#viewer-room input.frame-slider").fill("5")
        pg.wait_for_function("document.querySelector('#viewer-room img.view-main').complete")
        src = img.get_attribute("src")
        assert img.get_attribute("data-method") == label
        assert re.search(r"room/bmfr-block_size-16-taa-false/png/0005\.png$", src), src
        assert pg.evaluate("document.querySelector('#viewer-room img.view-main').naturalWidth") == 128
        browser.close()
    assert errors == []


def test_unknown_optional_metric(tmp_path, capsys):
    assert cli.main(["run", "--metrics", "+nosuch", "--scenes", "room", "--out", str(tmp_path / "o")]) == 2
    assert "valid: +cvvdp" in capsys.readouterr().err
