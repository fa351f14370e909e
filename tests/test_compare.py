"""`denoisebench compare` and `leaderboard` on result folders written here."""
from __future__ import annotations

import json

import pytest

from denoisebench.denoisers import registry
from denoisebench.harness import cli
from test_run import BoxBlur, write_sequence


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    seq = write_sequence(d / "seq", n=8)
    outs = []
    with registry.registered({"test-box": BoxBlur}):
        for radius in (1, 3):
            out = d / f"r{radius}"
            assert cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(seq), "--denoisers",
                             "noisy,test-box", "--param", f"test-box.radius={radius}", "--warmup", "2",
                             "--out", str(out)]) == 0
            outs.append(out)
    return d, outs


def test_compare_gives_the_paired_difference_and_labels_the_change(two_runs, capsys):
    d, (a, b) = two_runs
    assert cli.main(["compare", str(a), str(b), "--out", str(d / "c")]) == 0
    printed = capsys.readouterr().out
    assert "r1 → r3" in printed and "parameters:" in printed
    (c,) = json.loads((d / "c" / "compare.json").read_text())
    rows = {r["method"]: r for r in c["rows"]}
    box, noisy = rows["test-box"]["deltas"]["psnr"], rows["noisy"]["deltas"]["psnr"]
    # The paired difference is the mean of the per-frame differences, inside its CI.
    ma = json.loads((a / "metrics.json").read_text())["results"]["synthetic"]["test-box"]["frames"]["psnr"][2:]
    mb = json.loads((b / "metrics.json").read_text())["results"]["synthetic"]["test-box"]["frames"]["psnr"][2:]
    assert box["mean"] == pytest.approx(sum(y - x for x, y in zip(ma, mb)) / len(ma))
    assert box["lo"] <= box["mean"] <= box["hi"] and not box["lo"] <= 0 <= box["hi"]  # radius 3 blurs more: a change
    assert noisy["mean"] == 0 and noisy["lo"] == noisy["hi"] == 0  # unchanged: ≈
    assert "parameters: radius 1 → 3" in rows["test-box"]["labels"]
    assert "parameters" not in "; ".join(rows["noisy"]["labels"])
    md = (d / "c" / "compare.md").read_text()
    assert "≈ Δ+0.00" in md and "radius 1 → 3" in md
    html = (d / "c" / "compare.html").read_text()
    assert "class='best'" in html or "class='worse'" in html


def test_leaderboard_ranks_every_run(two_runs, capsys):
    _, (a, b) = two_runs
    assert cli.main(["leaderboard", str(a), str(b)]) == 0
    printed = capsys.readouterr().out
    lines = [ln.split() for ln in printed.splitlines() if ln.strip()[:1].isdigit()]
    assert [ln[0] for ln in lines] == ["1", "2", "3", "4"]
    assert sorted(t for ln in lines for t in ln if t in ("r1", "r3")) == ["r1", "r1", "r3", "r3"]
    assert cli.main(["leaderboard", str(a), "--metric", "nosuch"]) == 2


def test_compare_needs_two_folders_and_shared_scenes(two_runs, tmp_path, capsys):
    _, (a, _) = two_runs
    assert cli.main(["compare", str(a)]) == 2
    assert "at least two" in capsys.readouterr().err
    assert cli.main(["compare", str(a), str(tmp_path)]) == 2
    assert "not a denoisebench result directory" in capsys.readouterr().err
