"""References on Dask: the same pixels as in-process, whatever the workers do. Smoke-size renders."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from denoisebench.harness import cli  # noqa: E402
from denoisebench.renderer import api, reference, settings  # noqa: E402
from denoisebench.core.exr import read_exr  # noqa: E402

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]
SCENE, FRAMES, SIZE, SPP = "moving-light", 2, (64, 36), 8  # animated: workers must set each frame's time


@pytest.fixture(autouse=True)
def _small_chunks(monkeypatch):
    # 2 spp per chunk: two chunks per half, so the combination order matters.
    monkeypatch.setattr(settings, "MAX_WAVEFRONT", SIZE[0] * SIZE[1] * 2)


def _render(cache: Path, executor=None) -> Path:
    return api.ensure_sequence(SCENE, "smoke", cache_dir=cache, frames=FRAMES, size=SIZE, spp_ref=SPP,
                               progress=False, executor=executor)


def _pixels(root: Path) -> list[dict]:
    return [read_exr(root / "reference" / f"{i:04d}.exr") for i in range(FRAMES)]


def _assert_same(a: Path, b: Path) -> None:
    assert a.name == b.name  # same cache key
    for ea, eb in zip(_pixels(a), _pixels(b)):
        assert set(ea) == set(eb)
        for k in ea:
            np.testing.assert_array_equal(ea[k], eb[k], err_msg=k)


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setattr(settings, "MAX_WAVEFRONT", SIZE[0] * SIZE[1] * 2)
    try:
        return _render(tmp_path_factory.mktemp("here"))
    finally:
        mp.undo()


@pytest.fixture(scope="module")
def cluster():
    with api.executor(workers=2) as ex:
        ex.ensure()
        yield ex


def test_two_single_thread_workers_match_in_process(in_process, cluster, tmp_path):
    assert cluster.ensure().n_workers == 2
    _assert_same(in_process, _render(tmp_path, cluster))
    # The plan had two chunks per half.
    assert reference.reference_plan(settings.Settings(*SIZE, FRAMES, SPP)) == [(0, 0, 2), (1, 0, 2), (0, 1, 2), (1, 1, 2)]


def test_killed_worker_gives_identical_references(in_process, cluster, tmp_path, monkeypatch):
    killed = []
    combine = reference.ReferenceState.add

    def add_then_kill_one(state, h, c, total):  # the client has combined a chunk: kill a worker mid-run
        combine(state, h, c, total)
        if not killed:
            pid = sorted(cluster.ensure().worker_pids().values())[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    monkeypatch.setattr(reference.ReferenceState, "add", add_then_kill_one)
    _assert_same(in_process, _render(tmp_path, cluster))
    assert killed


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args, env=None):
    exe = Path(sys.executable).with_name("dask")
    return subprocess.Popen([str(exe), *args], cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_scheduler_on_localhost_one_worker(in_process, tmp_path, capsys):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", env=env)]
    try:
        procs.append(_dask("worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", env=env))
        argv = ["render", SCENE, "--preset", "smoke", "--frames", str(FRAMES), "--size", "x".join(map(str, SIZE)),
                "--spp-ref", str(SPP), "--quiet", "--scheduler", addr, "--scheduler-timeout", "60"]
        assert cli.main(argv + ["--cache", str(tmp_path / "one")]) == 0
        _assert_same(in_process, Path(capsys.readouterr().out.strip()))
        # A worker without the project (no nanny: its own process is the one that cannot import it):
        # one line naming it and what it lacks, exit 2.
        bad = [sys.executable, "-c", "import sys; sys.modules['denoisebench'] = None; "
               "from distributed.cli.dask_worker import main; sys.argv[0] = 'dask-worker'; main()",
               addr, "--nthreads", "1", "--no-dashboard", "--no-nanny", "--name", "no-project"]
        procs.append(subprocess.Popen(bad, cwd="/", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"}))
        from distributed import Client

        with Client(addr, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        assert cli.main(argv + ["--cache", str(tmp_path / "two")]) == 2
        err = capsys.readouterr().err.strip()
        assert "cannot import denoisebench" in err and "worker tcp://" in err and len(err.splitlines()) == 1
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    addr = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    rc = cli.main(["render", SCENE, "--preset", "smoke", "--frames", "1", "--quiet", "--cache", str(tmp_path),
                   "--scheduler", addr, "--scheduler-timeout", "2"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and addr in err and "no scheduler answered" in err
    assert time.monotonic() - t0 < 60
    assert not any(tmp_path.iterdir())  # nothing rendered
