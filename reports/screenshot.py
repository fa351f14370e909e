"""A picture of a report as a browser shows it: `make report-png` regenerates docs/report.png with it.

    python -m denoisebench.reports.screenshot REPORT.html OUT.png [--width 1600] [--height 1900]

Needs Playwright (the dev extra) and a Chromium (Debian: /usr/bin/chromium, or $DENOISEBENCH_CHROMIUM).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

CHROMIUM = os.environ.get("DENOISEBENCH_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]


def screenshot(report: Path, out: Path, width: int = 1600, height: int = 1900) -> Path:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise SystemExit("screenshot: needs playwright (pip install -e '.[dev]')") from None
    if not Path(CHROMIUM).is_file():
        raise SystemExit(f"screenshot: no Chromium at {CHROMIUM} (Debian: apt-get install chromium)")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(Path(report).resolve().as_uri())
        page.wait_for_load_state("load")
        page.wait_for_timeout(300)  # the viewer fits its panels on the next frame
        out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(out), full_page=False)
        browser.close()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m denoisebench.reports.screenshot")
    p.add_argument("report", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=1900)
    a = p.parse_args(argv)
    print(screenshot(a.report, a.out, a.width, a.height))
    return 0


if __name__ == "__main__":
    sys.exit(main())
