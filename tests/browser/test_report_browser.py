"""Every kind of report in a real browser: Debian's headless Chromium driven
through the DevTools protocol (Playwright for Python, pointed at that
executable; never a downloaded browser). One browser for the module.

Each page: no console error, no network request, every figure drawn, a
screenshot that is not blank. Printed on A4 and on Letter: under print media
at that paper's text width no element is wider than the page, and the PDF
the browser prints (read back with pypdf) has that paper's MediaBox, a page
for the verdict and one more at least for each major section, every section
title, every word the page shows (what falls beyond the page is not
printed), and no text placed beyond the page's margins; from the same PDFs,
no figure split across pages, a long table's header row on every page it is
on and each major section's title at the top of a page (each check shown to
fail with the stylesheet's rule undone). With CI set, a missing
Chromium or Playwright fails these tests instead of skipping them."""
import bisect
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
PT = 72 / 25.4                     # PDF points per mm
PAPERS = {"A4": (210.0, 297.0), "Letter": (215.9, 279.4)}     # mm, ISO 216 and ANSI A
MARGIN_MM = 12                     # the print stylesheet's @page margin left and right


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
    page.close()


def _too_wide(page) -> list:
    """Elements (outside the figures' insides) reaching past the viewport's width."""
    return page.evaluate("""() => {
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


def _pdf_pages(pdf: bytes) -> list:
    """Each page of a PDF: (width, height) of its MediaBox [pt], its text, and
    the origin (x, y) [pt] of every piece of text on it, in page space."""
    import pypdf
    out = []
    for pg in pypdf.PdfReader(io.BytesIO(pdf)).pages:
        box = pg.mediabox
        origins = []

        def visit(text, cm, tm, font, size):
            if text.strip():          # the text matrix's origin through the current matrix
                origins.append((tm[4] * cm[0] + tm[5] * cm[2] + cm[4],
                                tm[4] * cm[1] + tm[5] * cm[3] + cm[5]))
        text = pg.extract_text(visitor_text=visit)
        out.append((float(box.width), float(box.height), text, origins))
    return out


def _outside(pages, paper) -> list:
    """Text origins beyond the paper's left or right margin (1 mm of slack) or
    off the page."""
    w_mm, _ = PAPERS[paper]
    lo, hi = (MARGIN_MM - 1) * PT, (w_mm - MARGIN_MM + 1) * PT
    return [(k, round(x), round(y)) for k, (w, h, _, pts) in enumerate(pages)
            for x, y in pts if not (lo <= x <= hi and 0 <= y <= h)]


def _print(page, paper):
    """The page under print media at the paper's text width: the elements too
    wide, the PDF's pages, and the words the page shows that the PDF lacks (the
    browser leaves out what falls beyond the page: a cut column's words)."""
    import unicodedata
    w_mm, _ = PAPERS[paper]
    page.emulate_media(media="print")
    page.set_viewport_size({"width": int((w_mm - 2 * MARGIN_MM) * MM), "height": 1000})
    too_wide = _too_wide(page)
    shown = page.evaluate("""() => {          // the words of every text node drawn
        const out = [], walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
        for (let n = walk.nextNode(); n; n = walk.nextNode()) {
            const e = n.parentElement;
            if (e.closest('script, style') || !e.checkVisibility()) continue;
            const r = document.createRange();
            r.selectNodeContents(n);
            if (r.getClientRects().length) out.push(n.textContent);
        }
        return out.join(' ');
    }""").split()
    pages = _pdf_pages(page.pdf(format=paper))
    printed = "".join(unicodedata.normalize("NFKC", t) for _, _, t, _ in pages)
    printed = "".join(printed.split()).casefold()  # words broken over lines join again;
    # a badge's words are printed in capitals (text-transform)
    missing = sorted({w for w in shown if unicodedata.normalize("NFKC", w).casefold() not in printed})
    return too_wide, pages, missing


def _sections(html):
    import re
    return re.findall(r'<section id="[\w-]+"( class="major")?>\s*<h2>([^<]+)</h2>', html)


# what each printed page is made of, read from the DOM under print media: every
# printed figure (its caption and every text its SVG draws), every printed
# table (caption, header cells, each row's first cell) and each major section's title
_LAYOUT = """() => {
    const text = e => e.textContent;
    return {
      figures: [...document.querySelectorAll('figure.fig')].filter(f => f.checkVisibility())
        .map(f => ({caption: text(f.querySelector('figcaption')),
                    texts: [...f.querySelectorAll('svg text')].map(text)})),
      tables: [...document.querySelectorAll('table')].filter(t => t.checkVisibility())
        .map(t => ({caption: t.caption ? t.caption.firstChild.textContent : '',
                    header: [...t.tHead.rows[0].cells].map(text),
                    rows: [...t.tBodies[0].rows].map(r => text(r.cells[0]))})),
      majors: [...document.querySelectorAll('section.major > h2')].map(text),
    };
}"""


@pytest.fixture(scope="module")
def printed(browser, cases):
    """(kind, paper) → the report printed once for the module: the elements too
    wide, the PDF's pages, the words missing from it, the screen-only listings
    and the layout read from the DOM (`_LAYOUT`)."""
    done = {}

    def get(kind, paper):
        if (kind, paper) not in done:
            page = browser.new_page()
            page.goto(cases[kind]["html"].as_uri())
            page.wait_for_load_state("load")
            # long listings folded for the screen only: their summary is printed, not their tables
            screen_only = page.eval_on_selector_all(
                "details.screen-only", "ds => ds.map(d => [d.querySelector('summary').textContent, "
                "[...d.querySelectorAll('caption')].map(c => c.firstChild.textContent)])")
            too_wide, pages, missing = _print(page, paper)
            done[kind, paper] = {"too_wide": too_wide, "pages": pages, "missing": missing,
                                 "screen_only": screen_only, "layout": page.evaluate(_LAYOUT)}
            page.close()
        return done[kind, paper]
    return get


@pytest.mark.parametrize("paper", PAPERS)
@pytest.mark.parametrize("kind", KINDS)
def test_report_printed_to_pdf(printed, cases, kind, paper):
    import html as htmllib
    case = cases[kind]
    html = case["html"].read_text()
    out = printed(kind, paper)
    too_wide, pages, missing, screen_only = (out[k] for k in ("too_wide", "pages", "missing",
                                                              "screen_only"))
    assert too_wide == [] and missing == []
    squeezed = "".join("".join(t.split()) for _, _, t, _ in pages)
    assert bool(screen_only) == (kind == "fleet")       # the robots' identified parameters
    for summary, captions in screen_only:
        assert "".join(summary.split()) in squeezed.replace("ﬁ", "fi")
        assert captions and not any("".join(c.split()) in squeezed for c in captions)
    w_mm, h_mm = PAPERS[paper]
    assert len(pages) >= 1
    for w, h, _, _ in pages:          # Chromium rounds the paper to 1/100 in: within 1 mm
        assert w == pytest.approx(w_mm * PT, abs=PT) and h == pytest.approx(h_mm * PT, abs=PT)
    sections = _sections(html)
    majors = sum(1 for major, _ in sections if major)
    assert len(pages) >= 1 + majors          # each major section starts a page
    page_text = " ".join(" ".join(t.split()) for _, _, t, _ in pages)
    for _, title in sections:                # every section is printed (ligatures aside)
        words = [x for x in htmllib.unescape(title).split() if x.isalpha() and "f" not in x]
        assert all(x in page_text for x in words), title
    assert sum(len(pts) for *_, pts in pages) > 50
    assert _outside(pages, paper) == []


def _squeeze(text: str) -> str:
    """Text as compared with the PDF's: ligatures and µ unfolded (NFKC), no
    white space (a line broken anywhere joins again), no case (the badges')."""
    import unicodedata
    return "".join(unicodedata.normalize("NFKC", text).split()).casefold()


def _page_of(pages, needle, start=0):
    """The first page from `start` on whose text holds `needle` (squeezed), or None."""
    return next((k for k in range(start, len(pages)) if needle in _squeeze(pages[k][2])), None)


def _split_figures(pages, layout) -> list:
    """The figures not printed whole: each figure's page is the one that holds
    the start of its caption (searched in the document's order); every text its
    SVG draws must be on that page too. [(caption, texts not on it)]"""
    out, at = [], 0
    for f in layout["figures"]:
        k = _page_of(pages, _squeeze(f["caption"])[:40], at)
        assert k is not None, f["caption"]
        page = _squeeze(pages[k][2])
        lost = [t for t in f["texts"] if _squeeze(t) and _squeeze(t) not in page]
        if lost:
            out.append((f["caption"][:50], lost))
        at = k
    return out


def _table_pages(pages, layout) -> list:
    """Each printed table's header (squeezed) and the pages its rows are on:
    the rows' first cells searched one after the other, in the document's
    order, from its caption on. [(header, [page, ...])]"""
    stream, starts = "", []
    for _, _, t, _ in pages:
        starts.append(len(stream))
        stream += _squeeze(t)
    out, at = [], 0
    for t in layout["tables"]:
        at = stream.index(_squeeze(t["caption"])[:40], at) if _squeeze(t["caption"]) else at
        rows = []
        for cell in filter(None, map(_squeeze, t["rows"])):
            at = stream.index(cell, at) + len(cell)
            rows.append(bisect.bisect_right(starts, at - 1) - 1)
        out.append(("".join(map(_squeeze, t["header"])), sorted(set(rows))))
    return out


def _unrepeated(pages, tables) -> list:
    """The tables on more than one page that lack their header row on one of
    them: [(header, pages without it)]."""
    return [(header, lacking) for header, on in tables if len(on) > 1
            for lacking in [[k for k in on if header not in _squeeze(pages[k][2])]] if lacking]


def _major_starts(pages, layout) -> list:
    """For each major section, the page its title starts (the page's text
    begins with it), or None."""
    return [next((k for k, (_, _, t, _) in enumerate(pages)
                  if _squeeze(t).startswith(_squeeze(title))), None) for title in layout["majors"]]


@pytest.mark.parametrize("paper", PAPERS)
@pytest.mark.parametrize("kind", KINDS)
def test_printed_layout(printed, kind, paper):
    """Figures are not split (every text a figure's SVG draws is on its
    caption's page), a table longer than a page repeats its header row on every
    page it is on, and each major section's title starts a page."""
    out = printed(kind, paper)
    pages, layout = out["pages"], out["layout"]
    assert layout["figures"] and _split_figures(pages, layout) == []
    tables = _table_pages(pages, layout)
    assert len(tables) == len(layout["tables"])
    long = [on for _, on in tables if len(on) > 1]
    assert bool(long) == (kind in ("forward", "calibration", "fleet", "measured-robot"))
    assert all(on == list(range(on[0], on[-1] + 1)) for on in long)
    assert _unrepeated(pages, tables) == []
    starts = _major_starts(pages, layout)
    assert None not in starts and starts == sorted(set(starts)), (layout["majors"], starts)


@pytest.mark.parametrize("rule", ["thead { display: table-row-group !important; }",
                                  "section.major { break-before: auto !important; }"])
def test_the_layout_checks_see_a_rule_removed(browser, cases, rule):
    """The one robot's report printed with the stylesheet's rule undone: the
    identified parameters' table (two pages) is then printed without its
    header on the second page, or the major section's title no longer starts
    a page; the checks see each."""
    page = browser.new_page()
    page.goto(cases["measured-robot"]["html"].as_uri())
    page.wait_for_load_state("load")
    page.add_style_tag(content="@media print { " + rule + " }")
    _, pages, _ = _print(page, "A4")
    layout = page.evaluate(_LAYOUT)
    page.close()
    if rule.startswith("thead"):
        assert [len(lacking) for _, lacking in _unrepeated(pages, _table_pages(pages, layout))] == [1]
    else:
        assert _major_starts(pages, layout) == [None]


@pytest.mark.parametrize("rule", ["as it is", "removed"])
def test_the_figure_check_sees_a_split_figure(browser, cases, rule):
    """A report's figure placed so that its drawing fits on the first page but
    its caption does not (a spacer before it ends the page just below the
    caption's top): the stylesheet's `break-inside: avoid` moves the figure
    whole to the next page; with that rule removed the browser splits it, the
    drawing on one page and its caption on the next, and the check sees it."""
    page = browser.new_page()
    page.goto(cases["forward"]["html"].as_uri())
    page.wait_for_load_state("load")
    style, figure = page.evaluate("() => [document.querySelector('style').textContent, "
                                  "document.querySelector('figure.fig').outerHTML]")
    override = ("<style>@media print { figure.fig { break-inside: auto !important; } }</style>"
                if rule == "removed" else "")
    page.set_content(f"<!DOCTYPE html><html><head><style>{style}</style>{override}</head><body>"
                     f"<div id='spacer'></div>{figure}</body></html>")
    w_mm, h_mm = PAPERS["A4"]
    page.emulate_media(media="print")
    page.set_viewport_size({"width": int((w_mm - 2 * MARGIN_MM) * MM), "height": 1000})
    page_px = (h_mm - 2 * 14) * MM              # the stylesheet's @page margin: 14 mm top and bottom
    page.evaluate(f"""() => {{
        const cap = document.querySelector('figcaption').getBoundingClientRect();
        document.getElementById('spacer').style.height = ({page_px} - cap.top - 3) + 'px';
    }}""")
    _, pages, _ = _print(page, "A4")
    layout = page.evaluate(_LAYOUT)
    split = _split_figures(pages, layout)
    page.close()
    assert len(pages) == 2 and _page_of(pages, _squeeze(layout["figures"][0]["caption"])[:40]) == 1
    if rule == "removed":      # the drawing's texts are on the page before its caption's
        assert split and len(split[0][1]) > 10
    else:
        assert split == []


def test_the_pdf_check_sees_text_beyond_the_margin(browser, tmp_path):
    """The print checks against a page made too wide on purpose: a line that
    cannot wrap runs past the right margin, and its end is not in the PDF."""
    f = tmp_path / "wide.html"
    f.write_text("<!DOCTYPE html><html><head><style>@page { margin: 14mm 12mm; }</style></head>"
                 "<body><p>fits</p><p style='white-space: nowrap'>"
                 + " ".join(f"word{i}" for i in range(80)) + "</p></body></html>")
    page = browser.new_page()
    page.goto(f.as_uri())
    too_wide, pages, missing = _print(page, "A4")
    page.close()
    assert too_wide and "word79" in missing and "word0" not in missing and "fits" not in missing
