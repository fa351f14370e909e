"""report.html in a real headless Chromium (Debian's package, driven by Playwright; no browser download)."""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

from denoisebench.reports import model

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("DENOISEBENCH_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SCREENSHOT = Path(os.environ.get("DENOISEBENCH_SCREENSHOT", Path(__file__).parent / ".." / ".pytest_cache" / "report.png"))


def _need_browser():
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        pytest.skip(f"Chromium not found at {CHROMIUM} (Debian: apt-get install chromium; .ci/run installs it)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("Python playwright is not installed (pip install playwright; no browser download needed)")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    sys.path.insert(0, str(Path(__file__).parent))
    from test_run import BoxBlur, Crash, write_sequence

    from denoisebench.denoisers import registry
    from denoisebench.harness import cli

    registry.register("test-box", BoxBlur)
    registry.register("test-crash", Crash)
    try:
        root = tmp_path_factory.mktemp("browser")
        write_sequence(root / "seq", name="alpha", w=160, h=90, n=10)
        write_sequence(root / "seq2", name="beta", w=160, h=90, n=10, seed=4)  # two scenes: a cross-scene summary
        out = root / "out"
        rc = cli.main(["run", "--no-progress", "--no-reuse", "--sequence", str(root / "seq"), "--sequence",
                       str(root / "seq2"), "--denoisers", "test-box,test-crash,noisy", "--param", "test-box.radius=1",
                       "--warmup", "2", "--out", str(out)])
        assert rc == 1  # test-crash fails on purpose
    finally:
        registry.unregister("test-box")
        registry.unregister("test-crash")
    return out / "report.html"


@pytest.fixture(scope="module")
def page(report):
    _need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1360, "height": 1000})
        errors, requests = [], []
        pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.on("request", lambda r: requests.append(r.url))
        pg.goto(report.as_uri())
        pg.wait_for_load_state("load")
        pg.errors, pg.requests = errors, requests
        yield pg
        browser.close()


def _main_img(pg):
    return pg.locator("#viewer-alpha img.view-main")


def _shot(pg):
    return _main_img(pg).screenshot()


def test_loads_offline_without_console_errors(page):
    assert page.errors == []
    assert all(u.startswith(("file://", "data:")) for u in page.requests), page.requests
    assert page.locator("table.summary").first.is_visible()
    assert page.locator("svg.plot").count() == 2 * len(model.PLOTS) == 12  # two scenes
    assert page.locator("svg.timing").count() == 2
    assert page.evaluate("document.querySelector('#viewer-alpha img.view-main').naturalWidth") == 160


def test_switch_method_and_frame_changes_image(page):
    img = _main_img(page)
    viewer = page.locator("#viewer-alpha")
    viewer.click(position={"x": 5, "y": 5})
    src0, shot0 = img.get_attribute("src"), _shot(page)
    assert img.get_attribute("data-method") == "test-box"
    page.keyboard.press("2")  # the next source: test-crash failed, so the noisy input
    page.wait_for_function("document.querySelector('#viewer-alpha img.view-main').complete")
    src1, shot1 = img.get_attribute("src"), _shot(page)
    assert img.get_attribute("data-method") != "test-box"
    assert src1 != src0 and shot1 != shot0

    page.locator("#viewer-alpha button[data-method='test-box']").click()
    page.locator("#viewer-alpha input.frame-slider").fill("6")
    page.wait_for_function("document.querySelector('#viewer-alpha img.view-main').complete")
    src2, shot2 = img.get_attribute("src"), _shot(page)
    assert src2.endswith("test-box/png/0006.png")
    assert shot2 != shot0
    page.keyboard.press("ArrowRight")
    assert img.get_attribute("src").endswith("0007.png")


def test_ab_exposure_zoom_and_error_maps(page):
    img = _main_img(page)
    page.locator("#viewer-alpha").click(position={"x": 5, "y": 5})
    page.keyboard.press("r")
    assert img.get_attribute("data-method") == "reference"
    page.keyboard.press("r")
    assert img.get_attribute("data-method") == "test-box"
    before = _shot(page)
    page.keyboard.press("+")
    page.keyboard.press("+")
    assert "exposure-alpha" in img.evaluate("e => e.style.filter")
    assert _shot(page) != before
    page.locator("#viewer-alpha button", has_text="0 EV").click()
    # zoom is shared by all three panels
    box = page.locator("#viewer-alpha .pv").first.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.wheel(0, -300)
    transforms = page.evaluate("[...document.querySelectorAll('#viewer-alpha .pv img')].map(e => e.style.transform)")
    assert len(set(transforms)) == 1 and "scale" in transforms[0]
    page.locator("#viewer-alpha select").nth(1).select_option("relmse")
    src = page.locator("#viewer-alpha img.view-err").get_attribute("src")
    assert "/relmse/" in src
    assert page.errors == []


def test_method_against_method_wipe_and_difference(page):
    """Panel B takes any method; A/B swaps it into panel A; the wipe shows B right of its line; |A - B|
    composites the two previews by difference."""
    img, b = _main_img(page), page.locator("#viewer-alpha img.view-b")
    page.locator("#viewer-alpha").click(position={"x": 5, "y": 5})
    page.locator("#viewer-alpha select").nth(0).select_option("input")  # the 1-spp input: not a run here
    assert b.get_attribute("data-method") == "input" and "/input/" in b.get_attribute("src")
    page.keyboard.press("r")
    assert img.get_attribute("data-method") == "input"
    page.keyboard.press("r")
    assert img.get_attribute("data-method") == "test-box"
    before = _shot(page)
    page.locator("#viewer-alpha input.wipe-slider").fill("40")
    over = page.locator("#viewer-alpha .wipe img")
    assert "/input/" in over.get_attribute("src")
    assert page.evaluate("getComputedStyle(document.querySelector('#viewer-alpha .wipe')).clipPath") == \
        "inset(0px 0px 0px 60%)"
    assert _shot(page) != before
    page.locator("#viewer-alpha input.wipe-slider").fill("0")
    assert page.evaluate("getComputedStyle(document.querySelector('#viewer-alpha .wipe')).display") == "none"
    page.locator("#viewer-alpha select").nth(1).select_option("diff")
    top = page.locator("#viewer-alpha img.diff-top")
    assert "/input/" in top.get_attribute("src")
    assert "/test-box/png/" in page.locator("#viewer-alpha img.view-err").get_attribute("src")
    assert page.evaluate("getComputedStyle(document.querySelector('#viewer-alpha img.diff-top')).mixBlendMode") == \
        "difference"
    assert page.errors == []


def test_summary_tables_fit_at_1600_px(page):
    page.set_viewport_size({"width": 1600, "height": 1000})
    wrap = page.locator("#scene-alpha .table-wrap").first
    assert wrap.evaluate("e => e.scrollWidth <= e.clientWidth"), "the per-scene table scrolls at 1600 px"
    assert page.locator("#scene-alpha details.more").count() == 1
    # The summary across scenes: one table per headline metric, methods x (alpha, beta), each fitting.
    tables = page.locator("#overview table.summary")
    assert tables.count() == 6 and page.locator("#overview").is_visible()
    assert all(w.evaluate("e => e.scrollWidth <= e.clientWidth")
               for w in page.locator("#overview .table-wrap").all())
    head = [t.strip() for t in tables.first.locator("th").all_inner_texts()]
    assert head[1:] == ["alpha", "beta", "mean rank"]
    best = tables.first.locator("td.best")
    assert best.count() == 2 and "#1" in best.first.inner_text()  # test-box beats the noisy input on both
    time = page.locator("#overview table.summary").nth(5)
    assert "noisy" in time.inner_text() and time.locator("tr:has(td.m:text-is('noisy')) td.best").count() == 0
    page.set_viewport_size({"width": 1360, "height": 1000})


def test_screenshot(page):
    page.locator("#viewer-alpha button", has_text="Fit").click()
    page.locator("#viewer-alpha select").nth(1).select_option("flip")
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOT), full_page=True)
    assert SCREENSHOT.stat().st_size > 10_000
    assert page.errors == []


def test_legend_hides_a_series_and_points_show_their_values(page):
    groups = "[...document.querySelectorAll('[data-plots=\"alpha\"] g.series-group')]"
    shown = f"{groups}.filter(g => g.dataset.method === 'test-box' && g.style.display !== 'none').length"
    n = page.evaluate(shown)
    assert n == 6  # one per plot
    page.locator(".series-legend[data-legend='alpha'] .toggle[data-method='test-box']").click()
    assert page.evaluate(shown) == 0
    page.locator(".series-legend[data-legend='alpha'] .toggle[data-method='test-box']").click()
    assert page.evaluate(shown) == n
    tip = page.evaluate("document.querySelector('[data-plots=\"alpha\"] circle.pt title').textContent")
    assert tip.startswith("test-box · frame ") and ":" in tip
    assert page.errors == []


def test_embedded_report_alone_in_a_folder(report, page, tmp_path):
    """report --embed: one file, opened from a folder with nothing else, shows its images and loads nothing."""
    import shutil

    from denoisebench.harness import cli

    assert cli.main(["report", str(report.parent), "--embed", "--embed-frames", "2"]) == 0
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(report.parent / "report-embedded.html", alone / "report.html")
    pg = page.context.browser.new_page(viewport={"width": 1360, "height": 1000})  # one Playwright per process
    try:
        errors, requests = [], []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.on("request", lambda r: requests.append(r.url))
        pg.goto((alone / "report.html").as_uri())
        pg.wait_for_load_state("load")
        pg.wait_for_function("[...document.querySelectorAll('#viewer-alpha img')].every(i => !i.src || i.complete)")
        sizes = pg.evaluate("[...document.querySelectorAll('#viewer-alpha .pv img')].filter(i => i.style.display !== "
                            "'none' && i.getAttribute('src')).map(i => [i.src.slice(0, 22), i.naturalWidth])")
        assert sizes and all(src.startswith("data:image/png") and w == 160 for src, w in sizes), sizes
        pg.keyboard.press("ArrowRight")  # the next of the two frames it carries
        assert pg.evaluate("document.querySelector('#viewer-alpha img.view-main').naturalWidth") == 160
        assert errors == [] and all(u.startswith(("file://", "data:")) for u in requests), (errors, requests)
        assert len({u for u in requests if u.startswith("file://")}) == 1  # the page itself, nothing beside it
    finally:
        pg.close()
