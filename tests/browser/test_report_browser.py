"""Every kind of report in a real browser: Debian's headless Chromium driven
through the DevTools protocol (Playwright for Python, pointed at that
executable; never a downloaded browser). One browser for the module.

Each page: no console error, no network request, every figure drawn, a
screenshot that is not blank; printed (print media at the A4 text width, the
narrower of A4 and Letter) no element is wider than the page, and the
browser's PDF of it comes out for both paper sizes. With CI set, a missing
Chromium or Playwright fails these tests instead of skipping them."""
import io
import os
import shutil

import pytest
from report_cases import report_cases

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--no-first-run"]
KINDS = ("forward", "calibration", "fleet", "measured-robot", "calibrated-robot", "check")
MM = 96 / 25.4                     # CSS px per mm
A4_TEXT_PX = (210 - 2 * 12) * MM   # the print stylesheet's @page margins: 12 mm each side


def _missing(why):
    if os.environ.get("CI"):
        pytest.fail(f"{why}: CI must run the browser tests (.ci/run installs chromium)")
    pytest.skip(why)


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        _missing("Debian's chromium is not installed")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install '.[test]')")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    return report_cases(tmp_path_factory)


@pytest.mark.parametrize("kind", KINDS)
def test_report_in_chromium(browser, cases, kind, tmp_path):
    case = cases[kind]
    html = case["html"].read_text()
    page = browser.new_page(viewport={"width": 1100, "height": 900})
    errors, requests = [], []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    url = case["html"].as_uri()
    page.on("request", lambda r: requests.append(r.url) if r.url != url else None)
    page.goto(url)
    page.wait_for_load_state("load")
    assert errors == [] and requests == []
    # every figure of the file is in the page and drawn at a visible size
    n_fig = html.count('<figure class="fig"')
    sizes = page.eval_on_selector_all(
        "figure.fig svg", "els => els.map(e => [e.getBoundingClientRect().width, "
                          "e.getBoundingClientRect().height])")
    assert len(sizes) == n_fig and all(w > 100 and h > 50 for w, h in sizes)
    assert page.locator("#verdict .verdict").count() >= 1 and page.locator("#footer").count() == 1
    # sorting a sortable table on data-value reorders it without an error
    col = page.evaluate("""() => {
        for (const [t, table] of [...document.querySelectorAll('table.sortable')].entries()) {
            if (!table.checkVisibility()) continue;          // folded in a <details>
            const row = table.tBodies[0].rows[0];
            for (let c = 0; row && c < row.cells.length; c++)
                if (row.cells[c].hasAttribute('data-value')) return [t, c];
        }
        return null;
    }""")
    if col is not None:
        t, c = col
        page.locator("table.sortable").nth(t).locator("thead th").nth(c).click()
        values = page.locator("table.sortable").nth(t).evaluate(
            f"t => [...t.tBodies[0].rows].map(r => parseFloat(r.cells[{c}].dataset.value))")
        values = [v for v in values if v == v]
        assert values == sorted(values) and errors == []
    shot = page.screenshot(full_page=True)
    from PIL import Image
    import numpy as np
    img = np.asarray(Image.open(io.BytesIO(shot)).convert("L"), dtype=float)
    assert img.shape[0] > 400 and (img < 200).mean() > 0.01 and img.std() > 10   # not blank
    # print: nothing wider than the page
    page.emulate_media(media="print")
    page.set_viewport_size({"width": int(A4_TEXT_PX), "height": 1000})
    too_wide = page.evaluate("""() => {
        const w = document.documentElement.clientWidth;
        const out = [];
        for (const e of document.body.querySelectorAll('*')) {
            if (e.closest('svg') && e.tagName.toLowerCase() !== 'svg') continue;
            const r = e.getBoundingClientRect();
            if (r.width > 0 && (r.right > w + 1 || r.left < -1)) out.push(e.tagName + ' ' + r.right);
        }
        if (document.documentElement.scrollWidth > w + 1) out.push('page ' + document.documentElement.scrollWidth);
        return out;
    }""")
    assert too_wide == []
    for paper in ("A4", "Letter"):
        pdf = page.pdf(format=paper)
        assert pdf.startswith(b"%PDF") and pdf.count(b"/Type /Page") >= 2 or \
            pdf.count(b"/Type/Page") >= 2
    page.close()
