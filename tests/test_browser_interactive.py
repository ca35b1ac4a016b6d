"""The book's kernel-free interactive figures, driven in headless Chromium with the network off.

Every slider (``data-lmlib-slider``) and player (``data-lmlib-player``) of ``lmlib.widgets``
in the built book must load, change its image when moved or played, and log no console error,
over http and from ``file://``. The book is the session's single build
(``test_book_build.book_build``).
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import threading
from pathlib import Path

import pytest
from test_book_build import book_build

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1"]
# A guard against a hang, not a speed requirement (pages with MathJax load slowly under load).
TIMEOUT_MS = 120_000

sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")
if CHROMIUM is None:
    pytest.skip("Debian's chromium is not installed (.ci/run installs it from .ci/apt-packages)",
                allow_module_level=True)

# The pages that must carry interactive figures, and how many of each kind at least.
EXPECTED = {"07_initialization": {"slider": 1}, "10_the_mapper": {"slider": 1, "player": 1}}


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@functools.cache
def _serve(folder: Path) -> str:
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(_Quiet, directory=str(folder)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{server.server_address[1]}/"


def _local(url: str) -> bool:
    return url.startswith(("http://127.0.0.1:", "file://", "data:", "blob:", "about:"))


@pytest.fixture(scope="module")
def page_factory():
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        ctx = browser.new_context(viewport={"width": 1280, "height": 900})
        ctx.set_default_timeout(TIMEOUT_MS)
        ctx.route("**/*", lambda r: r.continue_() if _local(r.request.url) else r.abort())

        def open_(url):
            page = ctx.new_page()
            problems = []
            page.on("console", lambda m: m.type == "error" and problems.append(m.text))
            page.on("pageerror", lambda e: problems.append(f"uncaught: {e}"))
            page.goto(url, wait_until="load")
            return page, problems

        yield open_
        browser.close()


def _page_file(html: Path, stem: str) -> Path:
    found = sorted(html.rglob(f"*{stem.split('_', 1)[1]}.html"))
    if not found:
        pytest.fail(f"no built page for {stem} under {html}")
    return found[0]


def _src(page, box):
    return page.evaluate("(b) => b.querySelector('img').src", box)


@pytest.mark.parametrize("scheme", ["http", "file"])
@pytest.mark.parametrize("stem", sorted(EXPECTED))
def test_sliders_and_players_work_offline(page_factory, stem, scheme):
    build = book_build()
    path = _page_file(build.html, stem)
    url = (_serve(build.html) + str(path.relative_to(build.html))) if scheme == "http" else path.as_uri()
    page, problems = page_factory(url)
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
        assert page.evaluate("(b) => b.querySelector('img').naturalWidth > 0", box)
    for box in players:
        first = _src(page, box)
        box.query_selector('[data-act="next"]').click()
        assert _src(page, box) != first, f"{stem}: 'next' did not advance the animation"
        box.query_selector('[data-act="first"]').click()
        assert _src(page, box) == first
        box.query_selector('[data-act="play"]').click()
        page.wait_for_function("(b) => parseInt(b.querySelector('input').value, 10) >= 2", arg=box)
        box.query_selector('[data-act="play"]').click()             # pause
        paused = page.evaluate("(b) => b.querySelector('input').value", box)
        page.wait_for_timeout(800)
        assert page.evaluate("(b) => b.querySelector('input').value", box) == paused, "pause did not stop it"
    assert not problems, f"{stem}: console errors: {problems}"
    page.close()
