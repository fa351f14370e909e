"""The installed package: one top-level name, `denoisebench`, and nothing else."""
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "-w", str(out), str(REPO)], capture_output=True, text=True, timeout=300, cwd=out)
    assert r.returncode == 0, r.stderr
    (whl,) = out.glob("denoisebench-*.whl")
    return whl


def test_wheel_installs_only_denoisebench(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        tops = {n.split("/")[0] for n in names}
        entry = z.read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert {t for t in tops if not t.endswith(".dist-info")} == {"denoisebench"}, tops
    assert "denoisebench/denoisers/kernels/stages.cl" in names and "denoisebench/LICENSE" not in names
    values = [line.split("=", 1)[1].strip() for line in entry.splitlines() if "=" in line]
    assert values and all(v.startswith("denoisebench.") for v in values), values


def test_installed_copy_imports_as_denoisebench_only(wheel, tmp_path):
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    deps = sysconfig.get_paths()["purelib"]
    # -S: no site processing, so neither the checkout's editable finder nor the working folder is seen.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), deps])}
    code = ("import os, denoisebench, denoisebench.harness.cli as c, importlib.util as u; "
            "from denoisebench.renderer.api import default_cache_dir; from denoisebench.harness.provenance import _git; "
            "os.environ.pop('DENOISEBENCH_CACHE', None); "
            "print(denoisebench.source_checkout(), u.find_spec('harness'), c.__file__, _git('rev-parse', 'HEAD'), "
            "default_cache_dir())")
    r = subprocess.run([sys.executable, "-S", "-P", "-c", code], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    checkout, harness_spec, cli, commit, cache = r.stdout.split()
    assert checkout == "None" and harness_spec == "None" and cli.startswith(str(site))
    # Installed: no commit (the enclosing folder's repository is not ours), the user's cache folder.
    assert commit == "None" and cache != "cache" and "denoisebench" in cache


def test_checkout_records_its_commit_and_keeps_cache_here(monkeypatch):
    import denoisebench
    from denoisebench.harness.provenance import _git
    from denoisebench.renderer.api import default_cache_dir

    assert denoisebench.source_checkout() == REPO
    monkeypatch.delenv("DENOISEBENCH_CACHE")
    assert default_cache_dir() == Path("cache")
    assert _git("rev-parse", "HEAD") == subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"],
                                                       capture_output=True, text=True).stdout.strip()
