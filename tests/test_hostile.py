"""The hostile and careless user's cases, this round's and the last (issues 26 and before), in one place.

Every case asserts the exit status, the one line it prints, and that the sequence cache and an earlier
result are unchanged. The cases: bad arguments, scene files, damaged sequences, reports and names, a full
disk (a small tmpfs, as root), and kills.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from denoisebench.denoisers import registry
from denoisebench.harness import cli
from denoisebench.core.sequence import frame_path, reference_path
from test_gltf import write_scene
from test_run import BoxBlur, write_sequence

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]


def snapshot(*roots: Path) -> dict:
    """(size, mtime) of every file under the roots: what a failed command must not touch."""
    out = {}
    for root in roots:
        for p in sorted(Path(root).rglob("*")):
            if p.is_file():
                st = p.stat()
                out[str(p)] = (st.st_size, st.st_mtime_ns)
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A cache with one sequence in it and an earlier result beside the outputs the cases write."""
    d = tmp_path_factory.mktemp("hostile")
    cache = d / "cache"
    seq = write_sequence(cache / "good", name="good", n=4)
    earlier = d / "earlier"
    assert cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seq), "--denoisers", "noisy",
                     "--warmup", "1", "--out", str(earlier)]) == 0
    return d, cache, seq, earlier


def expect(capsys, world, argv, status: int, *words, out: Path | None = None) -> str:
    """Run `argv`; its status, one line on stderr holding `words`, the cache and the earlier result
    untouched, and (with `out`) nothing at `out`."""
    _, cache, _, earlier = world
    before = snapshot(cache, earlier)
    capsys.readouterr()
    rc = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    if rc != status and out is not None and (out / "results.json").is_file():  # what failed, for the message
        err += json.dumps([r.get("error") for s in json.loads((out / "results.json").read_text())["scenes"]
                           for r in s["runs"].values()])
    assert rc == status, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("denoisebench: warning:")]
    if status == 2:
        assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    assert snapshot(cache, earlier) == before
    if out is not None:
        assert not out.exists() and not list(out.parent.glob(f".{out.name}.partial-*")), sorted(out.parent.iterdir())
    return err


def run_args(world, *extra):
    _, _, seq, _ = world
    return ["run", "--no-progress", "--no-reuse", "--sequence", seq, "--warmup", "1", *extra]


# ------------------------------------------------------------------------------------------- arguments
ARGUMENTS = {
    "workers-1000": (["--workers", "1000", "--denoisers", "noisy"], "room for at most"),
    "sigma-n-1e300": (["--param", "svgf.sigma_n=1e300"], "svgf.sigma_n"),
    "sigma-n-nan": (["--param", "svgf.sigma_n=nan"], "finite"),
    "empty-features": (["--param", "bmfr.features="], "needs at least one of"),
    "empty-guide": (["--param", "gf.guide="], "needs at least one of"),
    "normal-limit-5": (["--param", "bmfr.normal_limit=5"], "above the maximum 4.0"),
    "ratio-unknown": (["--ratio", "nosuch/svgf"], "'nosuch' is not among the denoisers run"),
    "ratio-malformed": (["--ratio", "bmfr"], "is not A/B"),
    "unknown-denoiser": (["--denoisers", "noisy,nosuch"], "unknown denoiser 'nosuch'"),
    "warmup-too-long": (["--warmup", "9", "--denoisers", "noisy"], "leaves no frame"),
    "unknown-param": (["--param", "bmfr.nosuch=1"], "unknown parameter 'nosuch'"),
}


@pytest.mark.parametrize("case", sorted(ARGUMENTS))
def test_bad_arguments(world, capsys, case):
    d = world[0]
    extra, word = ARGUMENTS[case]
    out = d / f"arg-{case}"
    expect(capsys, world, run_args(world, *extra, "--out", out), 2, word, out=out)


def test_report_ratio_unknown(world, capsys):
    expect(capsys, world, ["report", world[3], "--ratio", "nosuch/noisy"], 2, "'nosuch' is not a method")


def test_duplicates_are_warned_not_silently_dropped(world, capsys):
    out = world[0] / "dup"
    err = expect(capsys, world, run_args(world, "--denoisers", "noisy,accumulate,noisy", "--param",
                                        "accumulate.alpha_min=0.3", "--param", "accumulate.alpha_min=0.5",
                                        "--out", out), 0)
    assert "--denoisers names noisy more than once" in err
    assert "--param accumulate.alpha_min given twice: '0.5' is used, '0.3' dropped" in err
    methods = json.loads((out / "results.json").read_text())["methods"]
    assert [m["name"] for m in methods] == ["noisy", "accumulate"] and methods[1]["params"]["alpha_min"] == 0.5


# ------------------------------------------------------------------------------------------ scene files
def _camera(path: Path, up) -> Path:
    path.write_text(json.dumps({"keyframes": [{"time": 0, "position": [0, 0, 3], "target": [0, 0, 0], "up": up}]}))
    return path


def _xml(path: Path, shape: str) -> Path:
    path.write_text('<scene version="3.0.0"><sensor type="perspective"><transform name="to_world">'
                    '<lookat origin="0,0,3" target="0,0,0" up="0,1,0"/></transform></sensor>'
                    f'{shape}<emitter type="constant"/></scene>')
    return path


def _gltf_with(d: Path, edit) -> Path:
    path = write_scene(d)
    g = json.loads(path.read_text())
    edit(g, d)
    path.write_text(json.dumps(g))
    return path


def _outside_buffer(g, d):
    (d.parent / "outside.bin").write_bytes((d / "scene.bin").read_bytes())
    g["buffers"][0]["uri"] = "../outside.bin"


def _passwd_buffer(g, d):
    g["buffers"][0]["uri"] = "../../../../../../../../etc/passwd"


def _outside_image(g, d):
    (d.parent / "outside.png").write_bytes((d / "mask.png").read_bytes())
    g["images"][1]["uri"] = "..%2Foutside.png"


def _no_triangles(g, d):
    g["scenes"][0]["nodes"] = [4, 5]


SCENES = {  # what `run --scenes` (or, for a camera path, `render`) is given
    "camera-up-zero": (lambda d: ["cornell", "--camera-path", _camera(d / "cam.json", [0, 0, 0])], "zero vector"),
    "camera-up-parallel": (lambda d: ["cornell", "--camera-path", _camera(d / "cam.json", [0, 0, -2])], "parallel"),
    "xml-sphere-nan": (lambda d: [_xml(d / "s.xml", '<shape type="sphere"><float name="radius" value="nan"/></shape>')],
                       "non-finite geometry"),
    "xml-no-shapes": (lambda d: [_xml(d / "s.xml", "")], "no shapes"),
    "gltf-buffer-outside": (lambda d: [_gltf_with(d / "g", _outside_buffer)], "outside the glTF file's folder"),
    "gltf-buffer-passwd": (lambda d: [_gltf_with(d / "g", _passwd_buffer)], "outside the glTF file's folder"),
    "gltf-image-outside": (lambda d: [_gltf_with(d / "g", _outside_image)], "outside the glTF file's folder"),
    "gltf-no-triangles": (lambda d: [_gltf_with(d / "g", _no_triangles)], "no triangles"),
}


@pytest.mark.parametrize("case", sorted(SCENES))
def test_bad_scene_files(world, capsys, tmp_path, case):
    make, word = SCENES[case]
    args = make(tmp_path)
    out = tmp_path / "out"
    if "--camera-path" in args:
        argv = ["render", *args, "--preset", "smoke", "--quiet"]
    else:
        argv = ["run", "--no-progress", "--preset", "smoke", "--scenes", *args, "--out", out]
    expect(capsys, world, [*argv, "--cache", tmp_path / "cache"], 2, word, out=out)
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*.exr"))


def test_a_mesh_naming_a_system_file_prints_none_of_it(world, capsys, tmp_path):
    secret = tmp_path / "notes.ply"
    secret.write_text("root:x:0:0:secret-token\n")
    xml = _xml(tmp_path / "s.xml", f'<shape type="ply"><string name="filename" value="{secret}"/></shape>')
    err = expect(capsys, world, ["render", xml, "--cache", tmp_path / "cache", "--quiet"], 2, "(file content withheld)")
    assert "secret-token" not in err


# -------------------------------------------------------------------------------------- damaged sequences
def _damage(root: Path, how: str) -> None:
    f, r = frame_path(root, 2), reference_path(root, 1)
    if how == "deleted-frame":
        f.unlink()
    elif how == "deleted-reference":
        r.unlink()
    elif how == "truncated-frame":
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    elif how == "empty-reference":
        r.write_bytes(b"")
    elif how == "wrong-size-frame":
        shutil.copy(frame_path(write_sequence(root.parent / "small", w=20, h=10, n=3), 0), f)


DAMAGE = ("deleted-frame", "deleted-reference", "truncated-frame", "empty-reference", "wrong-size-frame")


@pytest.mark.parametrize("how", DAMAGE)
def test_damaged_sequence_leaves_nothing_and_the_retry_needs_no_force(world, capsys, tmp_path, how):
    seq = write_sequence(tmp_path / "seq", n=4)
    pristine = tmp_path / "pristine"
    shutil.copytree(seq, pristine)
    _damage(seq, how)
    out = tmp_path / "out"
    word = {"deleted-frame": "file not found", "deleted-reference": "file not found",
            "truncated-frame": "truncated or corrupt", "empty-reference": "empty file",
            "wrong-size-frame": "does not match the manifest"}[how]
    expect(capsys, world, ["run", "--no-progress", "--no-reuse", "--sequence", seq, "--denoisers", "noisy",
                           "--warmup", "1", "--out", out], 2, word, out=out)
    bmfr_out = tmp_path / "bmfr"
    expect(capsys, world, ["export-bmfr", seq, bmfr_out], 2, word, out=bmfr_out)
    shutil.rmtree(seq)
    shutil.copytree(pristine, seq)  # repaired: the same command now works, without --force
    assert cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seq), "--denoisers", "noisy",
                     "--warmup", "1", "--out", str(out)]) == 0


def test_import_with_one_wrong_size_colour_file_leaves_no_cache_entry(world, capsys, tmp_path):
    seq = write_sequence(tmp_path / "seq", n=3)
    layout = tmp_path / "layout"
    assert cli.main(["export-bmfr", str(seq), str(layout)]) == 0
    small = write_sequence(tmp_path / "small", w=20, h=10, n=1)
    from denoisebench.core.exr import read_rgb, write_rgb

    write_rgb(layout / "color2.exr", read_rgb(frame_path(small, 0)))
    cache = tmp_path / "imported"
    expect(capsys, world, ["import-bmfr", layout, "--cache", cache], 2, "color2.exr", "expected 97x61")
    assert not cache.exists() or not any(p for p in cache.rglob("*") if p.is_file() and ".partial-" not in str(p))


# -------------------------------------------------------------------------------------- reports and names
def test_names_cannot_inject_markdown(world, capsys, tmp_path):
    from markdown_it import MarkdownIt

    folder = tmp_path / "x`<img src=x onerror=alert(1)>`"
    seq = write_sequence(folder, name="nl\n# Injected heading", n=3)

    class Odd(BoxBlur):
        name = "m`<b>bold<b>|[link](javascript:alert(1))"

    class Other(BoxBlur):
        name = "z*w*"

    out = tmp_path / "r"
    with registry.registered({Odd.name: Odd, Other.name: Other}):
        rc = cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seq), "--denoisers",
                       f"{Odd.name},{Other.name}", "--ratio", f"{Odd.name}/{Other.name}", "--warmup", "0",
                       "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    md = (out / "report.md").read_text()
    html = MarkdownIt("commonmark").enable("table").render(md)
    assert "<img" not in html and "<b>bold" not in html and 'href="javascript' not in html
    assert "<h2>nl # Injected heading</h2>" in html  # no heading of its own: the name stays on its line
    assert not re.search(r"<h\d>Injected", html)
    assert html.count("<h1>") == 1 and "<em>" not in html
    summary = html.split("<table>")[1].split("</table>")[0]
    assert summary.count("<tr>") == 1 + 2 + 1  # header, the two methods, the noise ceiling
    assert "median total device time" in md


# ----------------------------------------------------------------------------------------------- disk full
@pytest.fixture
def small_disk(tmp_path):
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a small tmpfs")
    d = tmp_path / "disk"
    d.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(d)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    yield d
    subprocess.run(["umount", str(d)], capture_output=True)


def _no_partial_files(d: Path) -> None:
    left = [p for p in d.rglob("*") if p.is_file() and (p.suffix in (".exr", ".png", ".tmp") or ".partial-" in str(p))]
    assert not left, left


def test_render_into_a_full_disk(world, capsys, small_disk):
    expect(capsys, world, ["render", "cornell", "--preset", "smoke", "--cache", small_disk / "c", "--quiet"], 2,
           "no space left on the device", "free there")
    _no_partial_files(small_disk)


def test_run_into_a_full_disk_refused_early_and_mid_run(world, capsys, small_disk, tmp_path):
    big = write_sequence(tmp_path / "big", w=400, h=300, n=3)
    out = small_disk / "r"
    expect(capsys, world, ["run", "--no-progress", "--sequence", big, "--warmup", "1", "--out", out], 2,
           "needs at least about", "is free there", out=out)
    # Within the estimate but more than fits: found mid-run, one line, nothing half-written left.
    # Leave just above the estimate for three methods on the 97x61x4 sequence (harness/plan.py OUTPUT_BYTES):
    # the metrics' shared reference side alone needs more than that.
    from denoisebench.harness.plan import OUTPUT_BYTES

    estimate = 97 * 61 * 4 * (3 * OUTPUT_BYTES["method"] + OUTPUT_BYTES["scene"])
    (small_disk / "filler").write_bytes(b"\0" * (shutil.disk_usage(small_disk).free - int(1.1 * estimate)))
    out = small_disk / "r2"
    expect(capsys, world, ["run", "--no-progress", "--no-reuse", "--sequence", world[2], "--denoisers",
                           "noisy,accumulate,test-box", "--warmup", "1", "--out", out], 2,
           "no space left on the device", out=out)
    _no_partial_files(small_disk)


@pytest.fixture(autouse=True)
def _box():
    with registry.registered({"test-box": BoxBlur}):
        yield


# ---------------------------------------------------------------------------------------------------- kills
def _tagged(tag: str) -> list[int]:
    pids = []
    for p in Path("/proc").glob("[0-9]*"):
        try:
            if tag.encode() in (p / "environ").read_bytes():
                pids.append(int(p.name))
        except OSError:
            continue
    return pids


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the worker processes")
def test_kill_during_the_metrics_leaves_nothing_and_no_orphans(world, tmp_path):
    seq = write_sequence(tmp_path / "seq", w=320, h=180, n=12)
    out = tmp_path / "out"
    tag = f"DENOISEBENCH_TEST_TAG={os.getpid()}-{time.time_ns()}"
    env = {**os.environ, tag.split("=")[0]: tag.split("=")[1], "PYTHONPATH": str(REPO.parent)}
    cmd = [sys.executable, "-m", "denoisebench.harness", "run", "--no-progress", "--no-reuse", "--sequence", str(seq),
           "--denoisers", "noisy", "--warmup", "1", "--out", str(out)]
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    # Killed once the metrics have started: a preview of the output is on disk in the staging folder.
    while time.time() < deadline and not list(tmp_path.glob(".out.partial-*/*/noisy/png/*.png")):
        assert p.poll() is None, "the run ended before it could be killed"
        time.sleep(0.05)
    assert list(tmp_path.glob(".out.partial-*")), "no staging folder seen"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.time() + 10
    while _tagged(tag) and time.time() < deadline:
        time.sleep(0.2)
    assert not _tagged(tag), "metric workers outlived their parent"
    assert not out.exists()
    # The next run beside it clears the dead one's staging folder and needs no --force.
    assert cli.main(cmd[3:]) == 0 and (out / "results.json").is_file()
    assert not list(tmp_path.glob(".out.partial-*"))


def test_a_cluster_that_does_not_start_is_one_line(world, capsys, monkeypatch, tmp_path):
    # Workers that cannot reach their scheduler within the connect timeout make LocalCluster raise; that is
    # one line naming --workers, not a hang or a traceback (the timeout itself is distributed's config).
    import distributed

    def stuck(*a, **k):
        raise TimeoutError("Worker failed to start within 20s")

    monkeypatch.setattr(distributed, "LocalCluster", stuck)
    expect(capsys, world, ["render", "cornell", "--preset", "smoke", "--workers", "2", "--quiet", "--cache",
                           tmp_path / "c"], 2, "--workers 2: the local Dask cluster did not start",
           "failed to start within 20s")


def test_every_help_prints(capsys):
    """`denoisebench --help` and each command's --help (a bare % in one command's summary once made the
    top-level help a traceback)."""
    from denoisebench.harness import cli

    parser = cli.build_parser()
    commands = [c.dest for a in parser._actions if hasattr(a, "_choices_actions") for c in a._choices_actions]
    assert "compare" in commands and "run" in commands
    for argv in [["--help"]] + [[c, "--help"] for c in commands]:
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 0, argv
        assert "usage:" in capsys.readouterr().out, argv
