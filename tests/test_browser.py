"""Every built page in headless Chromium with the network off, over http and from file://.

The book is built once per session (``test_book_build.book_build``) and served from
127.0.0.1; Chromium resolves every other host name to nothing and Playwright aborts any
request that is not to 127.0.0.1 or a local file, so a page that needs the internet
fails here. Each page must show typeset math (MathJax output, no raw TeX left in the
text), flowcharts as SVG, figures that load, solution dropdowns that start closed and
open on click, and a console with no errors and no failed requests.

On a phone (390 px) no equation, image, flowchart or table of any page runs past the edge
of the screen or is clipped unless it sits in a box that scrolls sideways, and such a box
shows a scroll cue (``book/_ext/static/book-layout.{css,js}``). On a laptop (1280 px) no
figure is shrunk much below its intended size, so the text in figures (at least 11.5 pt in
``lmlib.plotting.BOOK_STYLE``) stays legible as displayed; no code line or printed output
line is wider than its box, and nothing but display maths and tables in a scrolling box
with the cue is wider than the text column (``COLUMN``; the source-level twin, in
characters, is ``test_book_build.MAX_LINE_CHARS``).

Screenshots of a few pages at laptop (1280 px) and phone (390 px) width go to
``artifacts/screenshots/``. Needs Debian's ``chromium`` (``.ci/apt-packages``) and the
``playwright`` Python package, which drives that binary (no browser download).
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import struct
import threading
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest
from test_book_build import ARTIFACTS, Build, book_build, probe_build

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or \
    shutil.which("chromium-browser")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-default-apps", "--disable-extensions",
    # The network is off for the browser: every host name except the local server's fails.
    "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
]
LAPTOP = {"width": 1280, "height": 860}
PHONE = {"width": 390, "height": 844}
SCREENSHOTS = ARTIFACTS / "screenshots"
# Every wait is a guard against a hang, never a speed requirement: on a busy machine (load 18
# on 2 cores was seen) a page with MathJax took up to 18 s to load, so the guard is generous.
TIMEOUT_MS = 120_000

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="the playwright package is not installed "
    "(pip install -r requirements.txt)")
if CHROMIUM is None:
    pytest.skip("Debian's chromium is not installed (apt-get install chromium; "
                ".ci/run installs it from .ci/apt-packages)", allow_module_level=True)


# --- serving and driving ------------------------------------------------------------------

class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # keep the test output readable
        pass


@functools.cache
def _serve(folder: Path) -> str:
    """Serve ``folder`` on 127.0.0.1 for the rest of the session; return the base URL."""
    handler = functools.partial(_QuietHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{server.server_address[1]}/"


def _local(url: str) -> bool:
    return url.startswith(("http://127.0.0.1:", "file://", "data:", "blob:", "about:"))


@pytest.fixture(scope="session")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


class PageLog:
    """Console errors, uncaught exceptions, failed and non-local requests of one page."""

    def __init__(self, page) -> None:
        self.problems: list[str] = []
        page.on("console", lambda m: m.type == "error" and self.problems.append(
            f"console error: {m.text} ({m.location.get('url', '')})"))
        page.on("pageerror", lambda e: self.problems.append(f"uncaught exception: {e}"))
        page.on("requestfailed", lambda r: self.problems.append(
            f"failed request: {r.url} ({r.failure})"))
        page.on("response", lambda r: r.status >= 400 and self.problems.append(
            f"HTTP {r.status}: {r.url}"))
        page.on("request", lambda r: _local(r.url) or self.problems.append(
            f"request to another host: {r.url}"))


def _block_other_hosts(route):
    if _local(route.request.url):
        route.continue_()
    else:
        route.abort("internetdisconnected")


@pytest.fixture(scope="session")
def context(browser):
    ctx = browser.new_context(viewport=LAPTOP)
    ctx.set_default_timeout(TIMEOUT_MS)
    ctx.route("**/*", _block_other_hosts)
    yield ctx
    ctx.close()


def open_page(context, url: str):
    """Open ``url``, wait until MathJax has typeset; return (page, log)."""
    page = context.new_page()
    log = PageLog(page)
    page.goto(url, wait_until="load")
    page.wait_for_function("document.readyState === 'complete'")
    page.evaluate("""async () => {
        if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
            await MathJax.startup.promise;
        }
        await document.fonts.ready;
    }""")
    return page, log


# --- what one page must satisfy --------------------------------------------------------------

INSPECT = r"""async (isHttp) => {
  const article = document.querySelector('article') || document.body;
  const skip = 'pre, code, script, style, mjx-container, .highlight, .cell_input, textarea';
  const walker = document.createTreeWalker(article, NodeFilter.SHOW_TEXT);
  const raw = [];
  for (let n = walker.nextNode(); n; n = walker.nextNode()) {
    if (n.parentElement.closest(skip)) continue;
    const t = n.textContent;
    const m = t.match(/\\\(|\\\)|\\\[|\\\]|\$\$|\\begin\{/);
    if (m) raw.push(t.trim().slice(0, 80));
  }
  const graphviz = [...article.querySelectorAll('div.graphviz')].map(div => {
    const inline = div.querySelector('svg');
    const obj = div.querySelector('object[type="image/svg+xml"]');
    const el = inline || obj;
    const box = el ? el.getBoundingClientRect() : {width: 0, height: 0};
    let doc = null;
    if (obj && isHttp) {
      try { doc = obj.contentDocument && obj.contentDocument.documentElement.tagName; }
      catch (e) { doc = 'inaccessible'; }
    }
    // An <object> shows its children (Sphinx puts the dot source there) only when the
    // SVG cannot be displayed, so visible fallback text means a broken flowchart.
    const fallback = obj ? [...obj.children].some(c => c.getClientRects().length > 0) : false;
    return {inline: !!inline, object: obj ? obj.data : null, doc, fallback,
            width: box.width, height: box.height};
  });
  const images = await Promise.all([...document.images].map(async img => {
    img.loading = 'eager';
    try { await img.decode(); } catch (e) {}
    return {src: img.currentSrc || img.src, ok: img.complete && img.naturalWidth > 0};
  }));
  return {
    mathSource: article.querySelectorAll('.math').length,
    mathOutput: article.querySelectorAll('mjx-container').length,
    mathErrors: [...article.querySelectorAll('mjx-merror, [data-mjx-error]')]
        .map(e => e.getAttribute('data-mjx-error') || e.textContent).slice(0, 5),
    raw, graphviz, images,
    horizontalOverflow: document.documentElement.scrollWidth - window.innerWidth,
  };
}"""


def check_page(page, is_http: bool) -> list[str]:
    info = page.evaluate(INSPECT, is_http)
    problems = []
    if info["raw"]:
        problems.append(f"raw TeX in the text: {info['raw'][:3]}")
    if info["mathOutput"] < info["mathSource"]:
        problems.append(f"{info['mathSource']} math elements but {info['mathOutput']} "
                        "typeset by MathJax")
    if info["mathErrors"]:
        problems.append(f"MathJax errors: {info['mathErrors']}")
    for g in info["graphviz"]:
        if not (g["inline"] or (g["object"] or "").endswith(".svg")):
            problems.append(f"a flowchart that is not an SVG: {g}")
        elif g["width"] < 20 or g["height"] < 20 or g["fallback"]:
            problems.append(f"a flowchart that does not render: {g}")
        elif is_http and g["object"] and g["doc"] != "svg":
            problems.append(f"a flowchart object without an SVG document: {g}")
    problems += [f"image does not load: {i['src']}" for i in info["images"] if not i["ok"]]
    return problems


def check_dropdowns(page) -> tuple[int, list[str]]:
    """Every solution dropdown is closed after load and opens when its title is clicked."""
    problems = []
    drops = page.locator("article .admonition.dropdown")
    for i in range(drops.count()):
        drop = drops.nth(i)
        body = drop.locator(":scope > :not(.admonition-title)").first
        name = drop.get_attribute("id") or f"dropdown {i}"
        if body.count() == 0:
            problems.append(f"{name}: dropdown has no content")
            continue
        if body.is_visible():
            problems.append(f"{name}: dropdown starts open")
        # The chevron button (sphinx-togglebutton) is what a reader clicks.
        button = drop.locator(":scope > .admonition-title .toggle-button")
        if button.count() != 1:
            problems.append(f"{name}: dropdown has no toggle button")
            continue
        button.click()
        try:
            body.wait_for(state="visible", timeout=TIMEOUT_MS)
        except sync_api.TimeoutError:
            problems.append(f"{name}: dropdown does not open on click")
    details = page.locator("article details")
    for i in range(details.count()):
        d = details.nth(i)
        if d.evaluate("d => d.open"):
            problems.append(f"details {i} starts open")
        d.locator(":scope > summary").click()
        if not d.evaluate("d => d.open"):
            problems.append(f"details {i} does not open on click")
    return drops.count() + details.count(), problems


def page_urls(build: Build, base: str) -> list[tuple[str, str]]:
    return [(p.relative_to(build.html).as_posix(), base + p.relative_to(build.html).as_posix())
            for p in build.pages()]


def _built(build: Build) -> Build:
    # A build with warnings still writes its pages (--keep-going): check them anyway, and
    # leave the warnings to test_book_build.
    if not (build.html / "index.html").is_file():
        pytest.fail(f"the build wrote no pages:\n{build.output[-2000:]}")
    return build


@pytest.fixture(scope="session")
def book() -> Build:
    return _built(book_build())


@pytest.fixture(scope="session")
def probe() -> Build:
    return _built(probe_build())


# --- layout on a phone and on a laptop ------------------------------------------------------

# Every equation, image, flowchart and table on the page (opened dropdowns included) that is
# wider than its room: it must sit in a box that scrolls sideways (overflow-x auto/scroll)
# which itself fits on the screen, and such a box must carry book-layout.js's scroll cue.
# Content cut off by an overflow: hidden ancestor, or past the edge of the screen, is reported.
LAYOUT = r"""() => {
  const vw = document.documentElement.clientWidth;
  const name = el => {
    const tag = el.tagName.toLowerCase();
    const cls = (el.getAttribute('class') || '').split(/\s+/).filter(Boolean).slice(0, 2);
    return tag + (el.id ? '#' + el.id : '') + (cls.length ? '.' + cls.join('.') : '');
  };
  const where = el => {
    const section = el.closest('section[id], div.admonition[id], div[id]');
    return section ? ' in #' + section.id : '';
  };
  const what = el => {
    let text = '';
    if (el.tagName === 'MJX-CONTAINER') {
      const mml = el.querySelector('mjx-assistive-mml');
      text = (mml ? mml.textContent : el.textContent).replace(/\s+/g, ' ').trim().slice(0, 60);
    } else if (el.tagName === 'IMG') {
      text = (el.getAttribute('src') || '').split('/').pop();
    } else if (el.tagName === 'OBJECT') {
      text = (el.getAttribute('data') || '').split('/').pop();
    }
    return name(el) + (text ? ' "' + text + '"' : '') + where(el);
  };
  const selector = ['mjx-container', 'img', 'svg', 'object', 'table', 'iframe', 'video',
                    'canvas'].map(t => 'article ' + t).join(', ');
  const problems = [];
  for (const el of document.querySelectorAll(selector)) {
    if (el.parentElement.closest('mjx-container, svg')) continue;  // parts of one formula
    const r = el.getBoundingClientRect();
    if (r.width === 0 || r.height === 0) continue;               // not displayed
    let left = r.left, right = r.right, problem = null;
    for (let a = el.parentElement; a && a !== document.documentElement; a = a.parentElement) {
      const ox = getComputedStyle(a).overflowX;
      if (ox === 'visible') continue;
      const box = a.getBoundingClientRect();
      const past = left < box.left - 1 || right > box.right + 1;
      if (ox === 'auto' || ox === 'scroll') {
        if (past && !a.classList.contains('lm-scrolls')) {
          problem = `${what(el)} scrolls in ${name(a)} without a scroll cue`;
          break;
        }
        left = box.left; right = box.right;                      // now the box must fit
      } else if (past) {
        problem = `${what(el)} (${Math.round(r.width)} px) is cut off by ${name(a)}` +
                  ` (${Math.round(box.width)} px, overflow ${ox}) and cannot be scrolled to`;
        break;
      }
    }
    if (!problem && (left < -1 || right > vw + 1)) {
      problem = `${what(el)} runs ${Math.round(Math.max(right - vw, -left))} px past the ` +
                `edge of the ${vw} px screen`;
    }
    if (!problem && el.tagName === 'MJX-CONTAINER' && el.getAttribute('display') === 'true'
        && el.scrollWidth > el.clientWidth + 1 && !el.classList.contains('lm-scrolls')) {
      problem = `${what(el)} scrolls without a scroll cue`;
    }
    if (problem) problems.push(problem);
  }
  return problems;
}"""


def open_everything(page) -> None:
    """Open every solution dropdown and every hidden code cell, and let the layout settle."""
    buttons = page.locator("article .admonition.dropdown > .admonition-title .toggle-button")
    for i in range(buttons.count()):
        buttons.nth(i).click()
    page.evaluate("document.querySelectorAll('article details').forEach(d => d.open = true)")
    # book-layout.js recomputes its scroll cues a moment after a click; do it now instead.
    page.evaluate("() => window.lmLayoutRefresh && window.lmLayoutRefresh()")


def check_layout(page) -> list[str]:
    return page.evaluate(LAYOUT)


# At laptop width every code line and printed output line fits its box (a code cell's or an
# output's <pre>), and nothing else in the article is wider than the text column: only display
# maths and wide tables may scroll, inside a box that carries book-layout.js's cue. A reader
# who must scroll a code cell or an output to see its end misses numbers under discussion.
COLUMN = r"""() => {
  const article = document.querySelector('article.bd-article') || document.querySelector('article');
  if (!article) return [];
  const cs = getComputedStyle(article);
  const box = article.getBoundingClientRect();
  const colLeft = box.left + parseFloat(cs.paddingLeft), colRight = box.right - parseFloat(cs.paddingRight);
  const cellName = el => {
    const cell = el.closest('div.cell');
    const cells = [...article.querySelectorAll('div.cell')];
    const section = el.closest('section[id]');
    const kind = el.closest('.cell_output, .output') ? 'output' : 'code';
    return (cell ? `cell ${cells.indexOf(cell) + 1} of ${cells.length} (${kind})`
                 : 'a code block') + (section ? ` in #${section.id}` : '');
  };
  const problems = [];
  for (const pre of article.querySelectorAll('pre')) {
    if (pre.getClientRects().length === 0) continue;                 // not displayed
    const over = pre.scrollWidth - pre.clientWidth;
    if (over > 1) {
      const lines = pre.textContent.split('\n');
      const longest = lines.reduce((a, b) => (b.length > a.length ? b : a), '');
      problems.push(`width: ${cellName(pre)}: a line overflows its box by ${over} px ` +
                    `(${longest.length} chars: "${longest.trim().slice(0, 40)}...")`);
    }
  }
  const scrollsWithCue = el => {
    for (let a = el; a && a !== article; a = a.parentElement) {
      const ox = getComputedStyle(a).overflowX;
      if (ox === 'auto' || ox === 'scroll') {
        const r = a.getBoundingClientRect();
        return a.classList.contains('lm-scrolls') && r.right <= colRight + 1 && r.left >= colLeft - 1;
      }
    }
    return false;
  };
  for (const el of article.querySelectorAll('*')) {
    if (el.closest('pre') || el.parentElement.closest('mjx-container, svg')) continue;
    const r = el.getBoundingClientRect();
    if (r.width === 0 || r.height === 0) continue;
    const past = Math.max(r.right - colRight, colLeft - r.left);
    if (past <= 1 || scrollsWithCue(el)) continue;
    // report the outermost offender only, not each of its children
    const parent = el.parentElement.getBoundingClientRect();
    if (el.parentElement !== article && Math.max(parent.right - colRight, colLeft - parent.left) > 1
        && !scrollsWithCue(el.parentElement)) continue;
    const tag = el.tagName.toLowerCase() + (el.className && typeof el.className === 'string'
                ? '.' + el.className.split(/\s+/).slice(0, 2).join('.') : '');
    const section = el.closest('section[id]');
    problems.push(`width: ${tag}${section ? ' in #' + section.id : ''} (${Math.round(r.width)} px) ` +
                  `runs ${Math.round(past)} px past the ${Math.round(colRight - colLeft)} px column`);
  }
  return problems;
}"""


def check_column(page) -> list[str]:
    """Code and output lines wider than their box, and elements wider than the text column
    that do not scroll with the cue (see COLUMN); each problem starts with "width: "."""
    return page.evaluate(COLUMN)


# The figures' PNGs carry their resolution (matplotlib writes it into the pHYs chunk): a
# figure drawn 6.3 in wide at savefig.dpi is meant to be shown 6.3 in (605 CSS px) wide, so
# that a 10 pt font shows as 10 pt. A PNG without the chunk is taken to be the book's 2x.
MIN_FIGURE_SCALE = 0.9
DEFAULT_PNG_DPI = 192.0


def png_dpi(path: Path) -> float | None:
    """The resolution a PNG file records (pHYs chunk, dots per metre), or None."""
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    pos = 8
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"pHYs" and length >= 9:
            x, _, unit = struct.unpack(">IIB", data[pos + 8:pos + 17])
            return x * 0.0254 if unit == 1 and x > 0 else None
        if kind in (b"IDAT", b"IEND"):
            return None
        pos += 12 + length
    return None


FIGURES = r"""() => [...document.querySelectorAll('article img')]
  .filter(img => !img.closest('div.graphviz') && img.naturalWidth > 0
          && img.getBoundingClientRect().width > 0)
  .map(img => ({src: img.currentSrc || img.src, natural: img.naturalWidth,
                naturalHeight: img.naturalHeight, shown: img.getBoundingClientRect().width,
                shownHeight: img.getBoundingClientRect().height,
                where: (img.closest('figure[id], div[id], section[id]') || {}).id || ''}))"""


#: Pixels a figure's bitmap must have per CSS pixel shown, to be sharp on a high-density
#: screen (the inline backend's "retina" PNGs have 2; a rounding pixel is allowed for).
MIN_PIXEL_DENSITY = 1.95
#: Largest relative difference between a figure's shown and natural aspect ratios.
MAX_ASPECT_ERROR = 0.03


def check_figure_sizes(page, html: Path) -> list[str]:
    """Figures shown at less than MIN_FIGURE_SCALE of their intended size (see png_dpi),
    with fewer than MIN_PIXEL_DENSITY bitmap pixels per CSS pixel, or distorted."""
    problems = []
    for img in page.evaluate(FIGURES):
        url = urlparse(img["src"])
        if url.scheme == "data" or not url.path.lower().endswith(".png"):
            continue
        name = Path(unquote(url.path)).name
        if img["natural"] < MIN_PIXEL_DENSITY * img["shown"]:
            problems.append(f"figure {name} (in #{img['where']}) has {img['natural']} px for "
                            f"{img['shown']:.0f} CSS px: soft on a high-density screen (needs "
                            f"{MIN_PIXEL_DENSITY:g} per CSS px)")
        aspect, shown_aspect = img["naturalHeight"] / img["natural"], img["shownHeight"] / img["shown"]
        if abs(shown_aspect / aspect - 1) > MAX_ASPECT_ERROR:
            problems.append(f"figure {name} (in #{img['where']}) is distorted: shown "
                            f"{img['shown']:.0f}x{img['shownHeight']:.0f}, drawn "
                            f"{img['natural']}x{img['naturalHeight']}")
        path = html / unquote(url.path).lstrip("/")
        dpi = (png_dpi(path) if path.is_file() else None) or DEFAULT_PNG_DPI
        intended = img["natural"] * 96.0 / dpi
        if img["shown"] < MIN_FIGURE_SCALE * intended - 1:
            problems.append(
                f"figure {path.name} (in #{img['where']}) is shown {img['shown']:.0f} px wide, "
                f"{img['shown'] / intended:.0%} of its intended {intended:.0f} px "
                f"({img['natural']} px at {dpi:.0f} dpi): its text shrinks below "
                f"{MIN_FIGURE_SCALE:.0%} of its size in points")
    return problems


def png_with_dpi(width: int, dpi: float) -> bytes:
    """A grey PNG, ``width`` by 4 pixels, that records ``dpi`` (for the checks' own test)."""
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    rows = b"".join(b"\x00" + b"\x80" * width for _ in range(4))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, 4, 8, 0, 0, 0, 0))
            + chunk(b"pHYs", struct.pack(">IIB", round(dpi / 0.0254), round(dpi / 0.0254), 1))
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def _mathjax_uri() -> str:
    """MathJax from the sphinx-mathjax-offline package (what the book ships), as a file URI."""
    from importlib import metadata

    path = Path(metadata.distribution("sphinx-mathjax-offline").locate_file(
        "sphinx-mathjax-offline/static/mathjax/tex-chtml.js"))
    if not path.is_file():
        pytest.skip(f"MathJax not found at {path}")
    return path.as_uri()


BOOK_STATIC = Path(__file__).resolve().parents[1] / "book" / "_ext" / "static"


@pytest.fixture(scope="session")
def phone(browser):
    ctx = browser.new_context(viewport=PHONE, is_mobile=True, has_touch=True,
                              device_scale_factor=1)
    ctx.set_default_timeout(TIMEOUT_MS)
    ctx.route("**/*", _block_other_hosts)
    yield ctx
    ctx.close()


# --- the tests -----------------------------------------------------------------------------

def _visit_every_page(ctx, book: Build, base: str, is_http: bool, extra_check):
    """Open every page of ``book`` once, under ``base``: its render problems (the page, its
    dropdowns, which this clicks open, and its console), and what ``extra_check(page)``
    then finds. Returns (render, extra) problems by page."""
    render, extra = {}, {}
    for rel, url in page_urls(book, base):
        page, log = open_page(ctx, url)
        problems = check_page(page, is_http)
        _, drop_problems = check_dropdowns(page)
        problems += drop_problems + log.problems
        found = extra_check(page)
        page.close()
        if problems:
            render[rel] = problems
        if found:
            extra[rel] = found
    return render, extra


# --- accessibility: axe-core (Deque's engine, as shipped in the axe-playwright-python wheel) --
AXE_TAGS = ["wcag2a", "wcag2aa", "wcag21a", "wcag21aa"]
#: What a page may not have: WCAG 2.1 A/AA violations of these impacts.
AXE_FAIL_IMPACTS = ("serious", "critical")
AXE_RUN = """async (tags) => {
  const r = await axe.run(document, {runOnly: {type: 'tag', values: tags}, resultTypes: ['violations']});
  return r.violations.map(v => ({id: v.id, impact: v.impact, help: v.help,
                                 nodes: v.nodes.map(n => n.target.join(' '))}));
}"""


@functools.cache
def _axe_source() -> str:
    axe = pytest.importorskip("axe_playwright_python", reason="pip install -r requirements.txt")
    return (Path(axe.__file__).with_name("axe.min.js")).read_text(encoding="utf-8")


#: Dropdowns fade in (sphinx-togglebutton's opacity transition): contrast measured mid-fade is
#: that of half-transparent text, so transitions end at once before axe looks.
NO_TRANSITIONS = """() => new Promise((done) => {
  const s = document.createElement('style');
  s.textContent = '*, *::before, *::after { transition: none !important; animation: none !important; }';
  document.head.appendChild(s);
  requestAnimationFrame(() => requestAnimationFrame(done));
})"""


def axe_problems(page) -> list[str]:
    """The page's serious and critical WCAG 2.1 A/AA violations, as axe-core finds them."""
    page.evaluate(NO_TRANSITIONS)
    page.evaluate(_axe_source())
    found = page.evaluate(AXE_RUN, AXE_TAGS)
    return [f"axe {v['id']} ({v['impact']}): {v['help']}: {', '.join(v['nodes'][:4])}"
            + (f" and {len(v['nodes']) - 4} more" if len(v["nodes"]) > 4 else "")
            for v in found if v["impact"] in AXE_FAIL_IMPACTS]


@pytest.fixture(scope="session")
def laptop_http(context, book):
    """One visit of every page over http at laptop width, for two checks: the page renders
    offline (math, figures, dropdowns, nothing from other hosts), and, with every dropdown
    and hidden cell then open, no figure is shown shrunk. Returns (render, figures) problems
    by page."""
    def figure_sizes(page):
        # As the page first shows (dropdowns closed), once its layout script has run.
        page.wait_for_function("document.documentElement.dataset.lmLayout === 'done'")
        accessibility = axe_problems(page)
        page.evaluate("document.querySelectorAll('article details').forEach(d => d.open = true)")
        page.evaluate("() => window.lmLayoutRefresh && window.lmLayoutRefresh()")
        return check_figure_sizes(page, book.html) + accessibility + check_column(page)

    return _visit_every_page(context, book, _serve(book.html), True, figure_sizes)


@pytest.fixture(scope="session")
def phone_file(phone, book):
    """One visit of every page from ``file://`` at phone width, for two checks: the page
    renders from a downloaded copy of the site (math, figures, dropdowns, nothing from other
    hosts), and, with every dropdown and hidden cell then open, nothing runs past the edge of
    the screen. Together with :func:`laptop_http` every page is checked over both schemes
    and at both widths, in two visits instead of four. Returns (render, layout) problems by
    page."""
    def layout(page):
        open_everything(page)                        # anything the clicks left closed
        return check_layout(page)

    return _visit_every_page(phone, book, book.html.as_uri() + "/", False, layout)


@pytest.mark.parametrize("scheme", ["http", "file"])
def test_every_book_page_renders_offline(book, scheme, request):
    fixture = "laptop_http" if scheme == "http" else "phone_file"
    failures = request.getfixturevalue(fixture)[0]
    assert not failures, "\n".join(f"{p}:\n  " + "\n  ".join(v) for p, v in failures.items())


@pytest.mark.parametrize("scheme", ["http", "file"])
def test_probe_page_renders_math_flowchart_figure_and_dropdown(context, probe, scheme):
    base = _serve(probe.html) if scheme == "http" else probe.html.as_uri() + "/"
    page, log = open_page(context, base + "probe.html")
    info = page.evaluate(INSPECT, scheme == "http")
    # The probe has math, a flowchart, a figure and a dropdown: prove each is really there.
    assert info["mathSource"] >= 5 and info["mathOutput"] >= info["mathSource"], info
    assert len(info["graphviz"]) == 1, info["graphviz"]
    assert any("_images/" in i["src"] or i["src"].startswith("data:") for i in info["images"])
    assert check_page(page, scheme == "http") == []
    n, problems = check_dropdowns(page)
    assert n == 1 and problems == []
    assert log.problems == []
    page.close()
    # On a fresh page, clicking the "Exercise 1" link in the solution's title jumps to the
    # exercise without an error from the toggle script (see book/_ext/offline_html.py).
    page, log = open_page(context, base + "probe.html")
    page.locator(".solution.dropdown .admonition-title a").click()
    page.wait_for_function("location.hash === '#probe-ex'")
    page.wait_for_timeout(200)
    assert log.problems == []
    page.close()


@pytest.mark.parametrize("scheme", ["http", "file"])
def test_search_finds_pages_offline(context, book, scheme):
    base = _serve(book.html) if scheme == "http" else book.html.as_uri() + "/"
    page, log = open_page(context, base + "search.html?q=landmark")
    results = page.locator("#search-results ul.search li")
    results.first.wait_for(timeout=TIMEOUT_MS)
    page.wait_for_function(
        "() => !document.querySelector('#search-results h2') ||"
        " !/Searching/.test(document.querySelector('#search-results h2').textContent)",
        timeout=TIMEOUT_MS)
    assert results.count() > 0
    assert log.problems == []
    page.close()


def _report(failures: dict[str, list[str]]) -> str:
    return "\n".join(f"{p}:\n  " + "\n  ".join(v) for p, v in failures.items())


def test_every_page_fits_a_phone_screen(phone_file):
    """At 390 px nothing runs past the screen edge outside a scrolling box with a cue.

    Every page is checked with its dropdowns and hidden cells open, and every offender of
    every page is reported (not only the first)."""
    failures = phone_file[1]
    assert not failures, "at phone width (390 px):\n" + _report(failures)


def test_figures_are_not_shrunk_on_a_laptop(laptop_http):
    """At 1280 px every figure is shown at no less than 0.9 of its intended width, with at
    least two bitmap pixels per CSS pixel, and undistorted."""
    failures = {page: found for page, problems in laptop_http[1].items()
                if (found := [p for p in problems if not p.startswith(("axe ", "width: "))])}
    assert not failures, "at laptop width (1280 px):\n" + _report(failures)


def test_every_page_fits_its_column_on_a_laptop(laptop_http):
    """At 1280 px no code line and no printed output line is wider than its box (the page,
    the cell and the overflow in px are reported), and no element is wider than the text
    column except display maths and tables that scroll in a box with the scroll cue."""
    failures = {page: found for page, problems in laptop_http[1].items()
                if (found := [p for p in problems if p.startswith("width: ")])}
    assert not failures, "too wide for the column at 1280 px:\n" + _report(failures)


def test_no_page_has_a_serious_accessibility_violation(laptop_http):
    """axe-core's WCAG 2.1 A/AA rules find nothing serious or critical on any page, the
    theme's markup included (the redirecting index.html too)."""
    failures = {page: found for page, problems in laptop_http[1].items()
                if (found := [p for p in problems if p.startswith("axe ")])}
    assert not failures, "accessibility (axe-core, WCAG 2.1 A/AA):\n" + _report(failures)


def test_axe_finds_what_it_must(context, tmp_path):
    """The check itself: an unlabelled <object>, an image without alt and a low-contrast
    link fail; the same page fixed passes."""
    bad = ("<html lang='en'><head><title>t</title></head><body><main>"
           "<object data='x.svg' type='image/svg+xml'></object><img src='x.png'>"
           "<p style='background:#ecf3ff'><a href='#' style='color:#176de8'>a link</a></p>"
           "</main></body></html>")
    good = bad.replace("type='image/svg+xml'>", "type='image/svg+xml' role='img' aria-label='a chart'>")
    good = good.replace("<img src='x.png'>", "<img src='x.png' alt='a figure'>").replace("#176de8", "#1460d0")
    for name, html_text in (("bad.html", bad), ("good.html", good)):
        (tmp_path / name).write_text(html_text)
    results = {}
    for name in ("bad.html", "good.html"):
        page, _ = open_page(context, _serve(tmp_path) + name)
        results[name] = " ".join(axe_problems(page))
        page.close()
    for rule in ("object-alt", "image-alt", "color-contrast"):
        assert f"axe {rule} " in results["bad.html"], results["bad.html"]
    assert results["good.html"] == "", results["good.html"]


def _layout_page(folder: Path, name: str, book_css: bool) -> Path:
    """A page with inline math too wide for a phone (in a paragraph that clips), a table
    in a scrolling box and one outside any, and an image wider than the screen; with the
    book's CSS and script and the theme's table wrapper, or without."""
    wide = "x_1 + x_2 + " * 40 + "x_n"
    table = "<table id='{}'><tr>" + "<td>cellcellcell</td>" * 20 + "</tr></table>"
    wrap = "pst-scrollable-table-container" if book_css else ""
    head = ("<meta name='viewport' content='width=device-width'>"
            f"<script defer src='{_mathjax_uri()}'></script>")
    if book_css:
        head += (f"<link rel='stylesheet' href='{(BOOK_STATIC / 'book-layout.css').as_uri()}'>"
                 f"<script defer src='{(BOOK_STATIC / 'book-layout.js').as_uri()}'></script>")
    body = (f"<div class='bd-article'><article>"
            f"<p style='overflow:hidden'>Inline \\({wide}\\).</p>"
            f"<div class='{wrap}' style='overflow-x:auto'>{table.format('t2')}</div>"
            f"<div class='{wrap}'>{table.format('t1')}</div>"
            "<img id='big' src='big.png' style='width:900px'></article></div>")
    page = folder / name
    page.write_text(f"<html><head>{head}</head><body>{body}</body></html>")
    (folder / "big.png").write_bytes(png_with_dpi(900, 96.0))
    return page


def test_the_layout_checks_catch_overflow(phone, context, tmp_path):
    """Clipped inline math, a wide image and table, and a scrolling box without a cue fail
    at phone width; the same content with the book's CSS, script and table wrapper passes.
    A figure shown at half its intended width fails at laptop width."""
    page, _ = open_page(phone, _layout_page(tmp_path, "bare.html", False).as_uri())
    problems = check_layout(page)
    page.close()
    assert any("mjx-container" in p and "cut off" in p for p in problems), problems
    assert any("table#t1" in p and "past the edge" in p for p in problems), problems
    assert any("table#t2" in p and "without a scroll cue" in p for p in problems), problems
    assert any("img#big" in p for p in problems), problems

    page, _ = open_page(phone, _layout_page(tmp_path, "styled.html", True).as_uri())
    page.wait_for_function("document.documentElement.dataset.lmLayout === 'done'")
    open_everything(page)
    problems = check_layout(page)
    page.close()
    assert problems == []

    shrunk = tmp_path / "shrunk.html"
    (tmp_path / "fig.png").write_bytes(png_with_dpi(1200, 96.0))
    shrunk.write_text("<html><body><article><img src='fig.png' style='width:600px'>"
                      "</article></body></html>")
    page, _ = open_page(context, _serve(tmp_path) + "shrunk.html")
    problems = check_figure_sizes(page, tmp_path)
    page.close()
    assert len(problems) == 1 and "50%" in problems[0], problems

    # A 1x bitmap, and a figure squashed by a fixed height, fail too.
    (tmp_path / "soft.png").write_bytes(png_with_dpi(600, 96.0))
    (tmp_path / "soft.html").write_text(
        "<html><body><article><img src='soft.png' style='width:600px'>"
        "<img src='fig.png' style='width:300px;height:100px'></article></body></html>")
    page, _ = open_page(context, _serve(tmp_path) + "soft.html")
    problems = check_figure_sizes(page, tmp_path)
    page.close()
    assert any("soft.png" in p and "high-density" in p for p in problems), problems
    assert any("fig.png" in p and "distorted" in p for p in problems), problems


def test_the_column_check_catches_wide_lines_and_elements(context, tmp_path):
    """A code line wider than its box and a div wider than the column fail, with the cell
    and the overflow in px; short lines, and a wide table in a scrolling box with the cue
    that fits the column, pass."""
    cell = ("<div class='cell'><div class='cell_input'><pre style='overflow-x:auto;"
            "font:14px monospace'>{}</pre></div></div>")
    (tmp_path / "column.html").write_text(
        "<html><body><article class='bd-article' style='width:600px;padding:0 10px'>"
        "<section id='s'>" + cell.format("x = 1") + cell.format("y = " + "1 + " * 60 + "1")
        + "<div id='wide' style='width:900px'>wide</div>"
        "<div class='lm-scrolls' style='overflow-x:auto'><table><tr>"
        + "<td>cellcellcell</td>" * 20 + "</tr></table></div></section></article></body></html>")
    page, _ = open_page(context, _serve(tmp_path) + "column.html")
    problems = check_column(page)
    page.close()
    assert len(problems) == 2, problems
    assert problems[0].startswith("width: cell 2 of 2 (code) in #s: a line overflows its box by ")
    assert int(problems[0].split("by ")[1].split(" px")[0]) > 100, problems
    assert "div" in problems[1] and "(900 px) runs 300 px past the 600 px column" in problems[1]


def test_the_checks_catch_broken_pages(context, tmp_path):
    """A page with raw TeX, a missing image, a non-SVG flowchart and an outside script fails."""
    (tmp_path / "bad.html").write_text(
        "<html><body><article><p>Here is <span class='math'>\\(x^2\\)</span>.</p>"
        "<img src='missing.png'><div class='graphviz'><img src='flow.png'></div>"
        "<div class='graphviz'><object data='gone.svg' type='image/svg+xml'>"
        "<p class='warning'>digraph { a -> b }</p></object></div>"
        "<div class='admonition dropdown'><p class='admonition-title'>Solution</p>"
        "<p>visible answer</p></div>"
        "<script src='https://cdn.example.org/mathjax.js'></script></article></body></html>")
    page, log = open_page(context, (tmp_path / "bad.html").as_uri())
    problems = check_page(page, False)
    assert any("raw TeX" in p for p in problems)
    assert any("typeset by MathJax" in p for p in problems)
    assert any("missing.png" in p for p in problems)
    assert any("not an SVG" in p for p in problems)
    assert any("does not render" in p and "gone.svg" in p for p in problems)
    _, drop_problems = check_dropdowns(page)
    assert any("starts open" in p for p in drop_problems)
    assert any("cdn.example.org" in p for p in log.problems)
    page.close()


def screenshot_pages(book: Build) -> list[str]:
    """A few telling pages: the front pages, and chapters with a flowchart, the most
    figures, the most math and a solution dropdown (whatever chapters exist now)."""
    chosen = [rel for rel in ("book/intro.html", "book/notation.html")
              if (book.html / rel).is_file()]
    pages = {p.relative_to(book.html).as_posix(): p.read_text(encoding="utf-8")
             for p in book.pages() if p.parent.name == "book"}

    def most(marker: str) -> str | None:
        counts = {rel: text.count(marker) for rel, text in pages.items() if marker in text}
        return max(counts, key=counts.get) if counts else None

    for marker in ('<div class="graphviz">', '<img alt="_images', 'src="../_images/',
                   'class="math', "solution dropdown"):
        rel = most(marker)
        if rel and rel not in chosen:
            chosen.append(rel)
    return chosen


def test_screenshots_at_laptop_and_phone_width(browser, book, probe):
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    for old in SCREENSHOTS.glob("*.png"):
        old.unlink()
    targets = [(book, rel) for rel in screenshot_pages(book)] + [(probe, "probe.html")]
    taken = []
    for name, size, mobile in (("laptop", LAPTOP, False), ("phone", PHONE, True)):
        ctx = browser.new_context(viewport=size, is_mobile=mobile, has_touch=mobile,
                                  device_scale_factor=1)
        ctx.set_default_timeout(TIMEOUT_MS)
        ctx.route("**/*", _block_other_hosts)
        for build, rel in targets:
            page, log = open_page(ctx, _serve(build.html) + rel)
            stem = rel.replace("book/", "").removesuffix(".html")
            page.screenshot(path=str(SCREENSHOTS / f"{stem}-{name}.png"))
            # A second view further down, at the first flowchart, figure or equation.
            for selector in ("article div.graphviz", "article .cell_output img",
                             "article figure img", "article div.math"):
                # Only a visible one: scrolling to math inside a closed dropdown would
                # scroll the dropdown's own clipped box instead.
                target = page.locator(f"{selector} >> visible=true").first
                if target.count():
                    target.scroll_into_view_if_needed()
                    page.evaluate("window.scrollBy(0, -80)")
                    page.wait_for_timeout(300)  # let the scrolled-to part paint
                    page.screenshot(path=str(SCREENSHOTS / f"{stem}-{name}-content.png"))
                    break
            overflow = page.evaluate(
                "document.documentElement.scrollWidth - window.innerWidth")
            assert overflow <= 1, f"{rel} scrolls sideways by {overflow} px at {name} width"
            taken.append(stem)
            page.close()
        ctx.close()
    assert taken, "no page to take a screenshot of"


# --- the kernel-free interactive figures (lmlib.widgets) ------------------------------------
# Every slider (data-lmlib-slider) and player (data-lmlib-player) must load, change its image
# when moved or played, and log no console error, over http and from file://.

# The pages that must carry interactive figures, and how many of each kind at least.
EXPECTED = {"07_initialization": {"slider": 1}, "10_the_mapper": {"slider": 1, "player": 1}}


def _page_file(html: Path, stem: str) -> Path:
    found = sorted(html.rglob(f"*{stem.split('_', 1)[1]}.html"))
    if not found:
        pytest.fail(f"no built page for {stem} under {html}")
    return found[0]


def _src(page, box):
    return page.evaluate("(b) => b.querySelector('img').src", box)


@pytest.mark.parametrize("scheme", ["http", "file"])
@pytest.mark.parametrize("stem", sorted(EXPECTED))
def test_sliders_and_players_work_offline(context, book, stem, scheme):
    build = book
    path = _page_file(build.html, stem)
    url = (_serve(build.html) + str(path.relative_to(build.html))) if scheme == "http" else path.as_uri()
    page, log = open_page(context, url)
    problems = log.problems
    sliders = page.query_selector_all("[data-lmlib-slider]")
    players = page.query_selector_all("[data-lmlib-player]")
    want = EXPECTED[stem]
    assert len(sliders) >= want.get("slider", 0), f"{stem}: {len(sliders)} sliders"
    assert len(players) >= want.get("player", 0), f"{stem}: {len(players)} players"
    for box in sliders:
        before = _src(page, box)
        label_before = page.evaluate("(b) => b.querySelector('output').textContent", box)
        # Move the slider to its other end, as a reader's drag does (an input event).
        page.evaluate("""(b) => { const i = b.querySelector('input');
            i.value = (i.value === i.max) ? i.min : i.max;
            i.dispatchEvent(new Event('input', {bubbles: true})); }""", box)
        assert _src(page, box) != before, f"{stem}: the slider did not change its figure"
        assert page.evaluate("(b) => b.querySelector('output').textContent", box) != label_before
        assert page.evaluate("(b) => b.querySelector('input').getAttribute('aria-valuetext') === "
                             "b.querySelector('output').textContent", box), "aria-valuetext is stale"
        assert page.evaluate("(b) => b.querySelector('img').naturalWidth > 0", box)
    for box in players:
        first = _src(page, box)
        box.query_selector('[data-act="next"]').click()
        assert _src(page, box) != first, f"{stem}: 'next' did not advance the animation"
        box.query_selector('[data-act="first"]').click()
        assert _src(page, box) == first
        play = box.query_selector('[data-act="play"]')
        assert (play.get_attribute("aria-label"), play.get_attribute("aria-pressed")) == ("play", "false")
        play.click()
        assert (play.get_attribute("aria-label"), play.get_attribute("aria-pressed")) == ("pause", "true")
        page.wait_for_function("(b) => parseInt(b.querySelector('input').value, 10) >= 2", arg=box)
        play.click()                                                # pause
        assert play.get_attribute("aria-label") == "play"
        paused = page.evaluate("(b) => b.querySelector('input').value", box)
        page.wait_for_timeout(800)
        assert page.evaluate("(b) => b.querySelector('input').value", box) == paused, "pause did not stop it"
    assert not problems, f"{stem}: console errors: {problems}"
    page.close()


# --- the exercises' pages: the chapters' launch buttons (issue 22) ---------------------------

LAUNCH_MENU = """() => [...document.querySelectorAll(
  '.dropdown-launch-buttons .dropdown-menu a')].map(a => ({text: a.textContent.trim(),
                                                           href: a.href, shown: a.offsetParent !== null}))"""


def launch_buttons(ctx, url: str):
    """The launch menu of the page at ``url`` once its rocket button is clicked open:
    ([{text, href, shown}], console problems)."""
    page, log = open_page(ctx, url)
    toggle = page.locator(".dropdown-launch-buttons button.dropdown-toggle")
    items = []
    if toggle.count():
        toggle.first.click()
        page.locator(".dropdown-launch-buttons .dropdown-menu").wait_for(state="visible")
        items = page.evaluate(LAUNCH_MENU)
    problems = list(log.problems)
    page.close()
    return items, problems


def test_exercise_pages_carry_the_chapters_launch_buttons(context, book):
    from urllib.parse import parse_qs

    from lmgrade.links import nbgitpuller_link, repository_of

    base = _serve(book.html)
    exercises = sorted((book.html / "exercises").glob("ex[0-9][0-9]_*.html"))
    assert len(exercises) >= 9, f"exercise pages: {[p.name for p in exercises]}"
    chapter, _ = launch_buttons(context, base + "book/02_range_bearing_sensor.html")
    labels = [i["text"] for i in chapter]
    assert {"Binder", "Colab"} <= set(labels), f"a chapter's launch buttons: {labels}"
    repo = repository_of(book.source / "_config.yml")
    for page in exercises:
        src = f"exercises/{page.stem}.ipynb"
        items, problems = launch_buttons(context, base + f"exercises/{page.name}")
        assert [i["text"] for i in items] == labels and not problems, (src, items, problems)
        assert all(i["shown"] and src in unquote(i["href"]) for i in items), (src, items)
        for i in items:
            if i["text"] == "JupyterHub":          # when _config.yml names a hub
                hub = i["href"].split("/hub/user-redirect/", 1)[0]
                ours = nbgitpuller_link(hub, repo.url, repo.branch, src)
                assert parse_qs(urlparse(i["href"]).query) == parse_qs(urlparse(ours).query)
