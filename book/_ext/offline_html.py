"""Sphinx extension: keep the built HTML free of scripts the book does not use.

sphinx-thebe (always loaded by Jupyter Book 1.x) adds an inline script that declares
``const THEBE_JS_URL = "<CDN URL>"`` once per environment read, so the pages end up
with the declaration twice and the browser throws "Identifier 'THEBE_JS_URL' has
already been declared". The book has no live-code (thebe) button, so this drops
sphinx-thebe's scripts and stylesheet from every page: no console error, and no
reference to a CDN left in the HTML.

Sphinx's search page fetches each hit's page to show a summary; a page opened from
``file://`` may not fetch other files (Chromium: "Access to fetch ... blocked"), so the
search page turns summaries off when it is opened from a file: the hits still show.

sphinx-togglebutton makes a dropdown's whole title clickable but throws "button is not
defined" when the click lands on anything inside the title other than its text or chevron
(the "Exercise 1" link in a solution's title, or math): a capturing listener lets such a
link navigate as a link, and turns any other click there into a click on the chevron.

Accessibility fixes of what Sphinx and its extensions write (WCAG 2.1 A/AA, as axe-core
checks them in ``tests/test_browser.py``): a Graphviz flowchart is an ``<object>`` whose
only description is a fallback paragraph, so it gets ``role="img"`` and its ``:alt:`` text as
``aria-label``; docutils marks bibliography entries with the deprecated ``doc-biblioentry``
role inside a ``role="list"``, which then has no list items, so they become ``listitem``;
the redirecting ``index.html`` gets a language and a title.

It also adds ``static/book-layout.css`` and ``static/book-layout.js``, from its own folder
rather than the root ``_static/`` (whose every file is injected): figures and flowcharts
scale to the column; display math, wide tables and any inline formula wider than its line
scroll sideways in their own box, with a visible cue (the content fades out on the side
that has more, and a thin scroll bar); phone-width headings and admonitions.
"""

from __future__ import annotations

import re
from pathlib import Path

STATIC = Path(__file__).with_name("static")


def _is_thebe(asset) -> bool:
    name = getattr(asset, "filename", None) or str(asset)
    body = (getattr(asset, "attributes", None) or {}).get("body", "") or ""
    return "thebe" in str(name) or "THEBE_JS_URL" in body


def _drop_thebe(app, pagename, templatename, context, doctree):
    launch = (app.config.html_theme_options or {}).get("launch_buttons", {}) or {}
    if launch.get("thebe"):
        return  # a live-code button needs thebe: leave it alone
    for key in ("script_files", "css_files"):
        if key in context:
            context[key] = [a for a in context[key] if not _is_thebe(a)]


NO_SUMMARY_FROM_FILES = (
    'if (location.protocol === "file:" && typeof DOCUMENTATION_OPTIONS !== "undefined") '
    "{ DOCUMENTATION_OPTIONS.SHOW_SEARCH_SUMMARY = false; }"
)


TOGGLE_TITLE_CLICKS = """
document.addEventListener("click", (event) => {
  const title = event.target.closest(".admonition.toggle > .admonition-title");
  if (!title || event.target === title || event.target.closest(".toggle-button")) return;
  event.stopPropagation();
  if (!event.target.closest("a")) title.querySelector(".toggle-button")?.click();
}, true);
""".strip()


def _search_without_fetch_from_files(app, pagename, templatename, context, doctree):
    if pagename == "search":
        app.add_js_file(None, body=NO_SUMMARY_FROM_FILES, priority=210)


# sphinx.ext.graphviz (SVG output): <object data=... type="image/svg+xml" class="graphviz">
# followed by <p class="warning">ALT</p>, ALT being the :alt: option or the DOT source.
_FLOWCHART = re.compile(r'(<object data="[^"]*" type="image/svg\+xml" class="[^"]*graphviz[^"]*")>'
                        r'(\s*<p class="warning">)(.*?)(</p>)', re.S)


def _label_flowchart(match: re.Match) -> str:
    label = re.sub(r"\s+", " ", match.group(3)).strip()
    return f'{match.group(1)} role="img" aria-label="{label}">{match.group(2)}{label}{match.group(4)}'


def accessible_body(body: str) -> str:
    """``body`` (a page's HTML) with labelled flowcharts and ARIA-valid bibliography roles."""
    body = _FLOWCHART.sub(_label_flowchart, body)
    return body.replace('role="doc-biblioentry"', 'role="listitem"')


def _accessible(app, pagename, templatename, context, doctree):
    if "body" in context:
        context["body"] = accessible_body(context["body"])


REDIRECT = """<!DOCTYPE html>
<html lang="{lang}">
<head>
<meta charset="utf-8">
<title>{title}</title>
<meta http-equiv="Refresh" content="0; url={url}">
</head>
<body><p><a href="{url}">{title}</a></p></body>
</html>
"""


def _write_index(app, exception):
    """The site's ``index.html``: a redirect to the first page, with a language and a title.

    sphinx-external-toc writes a bare ``<meta http-equiv="Refresh">`` (no ``lang``, no
    ``<title>``: two WCAG failures) unless the file exists, so this runs first.
    """
    if exception is not None or "html" not in app.builder.format or app.config.root_doc == "index":
        return
    index = Path(app.outdir) / "index.html"
    if index.exists() and "<title>" in index.read_text(encoding="utf-8"):
        return
    from html import escape

    url = f"{app.config.root_doc}.html"
    index.write_text(REDIRECT.format(lang=app.config.language or "en", url=escape(url),
                                     title=escape(app.config.project or "")), encoding="utf-8")


def _add_static_path(app, config):
    config.html_static_path = [*config.html_static_path, str(STATIC)]


def setup(app):
    app.connect("config-inited", _add_static_path)
    app.add_css_file("book-layout.css")
    app.add_js_file("book-layout.js", defer="defer")
    app.add_js_file(None, body=TOGGLE_TITLE_CLICKS)
    app.connect("html-page-context", _search_without_fetch_from_files, priority=400)
    app.connect("html-page-context", _drop_thebe, priority=900)
    app.connect("html-page-context", _accessible, priority=950)
    app.connect("build-finished", _write_index, priority=100)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1.0"}
