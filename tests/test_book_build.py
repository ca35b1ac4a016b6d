"""The book builds with no warnings, fails on a cell error, and loads nothing from other hosts.

Building the book executes every chapter, so it is done once per test session:
:func:`book_build` caches its result and both this module and ``test_browser.py``
use it through their session fixtures. Two small builds complement it:

* a *probe* book, written here, that uses every feature the chapters rely on
  (inline and display math, amsmath, a graphviz flowchart, a matplotlib figure,
  an exercise with a solution dropdown) with the book's own ``_config.yml``, so the
  offline-rendering checks have something to bite on even while chapters are stubs;
* the same probe book plus one notebook whose cell raises: that build must fail.

The real book is rendered from the outputs stored in the notebooks (``execute_notebooks:
"off"`` in a copy of ``_config.yml``), not by executing every chapter once more: the same
suite already executes each chapter with nbval and fails when a fresh run's outputs differ
from the stored ones, so a second execution here would add minutes of CPU and no check.
Set ``LMLIB_BOOK_EXECUTE=1`` to build exactly as ``jupyter-book build .`` does (executing,
as the Pages workflow does); ``tools/benchmark_book_build.py`` measures that build.

Set ``LMLIB_BOOK_BUILD_DIR`` to reuse a build folder between runs (its
jupyter-cache then skips unchanged notebooks); by default every session builds
from scratch into a temporary folder.
"""

from __future__ import annotations

import atexit
import functools
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import nbformat
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
JUPYTER_BOOK = Path(sys.executable).with_name("jupyter-book")
BUILD_ARGS = ["build", "-W", "-n", "--keep-going"]
# No test here asserts a time: on a shared or busy machine the same build takes several
# times its idle CPU, and a red suite would then report no defect. The build's wall and CPU
# time are written to artifacts/book-build-time.txt for information; the measured budget
# (per chapter and in total) lives in tools/benchmark_book_build.py, which writes
# benchmarks/book_build.json. LMLIB_BOOK_BUILD_TIMEOUT (seconds, unset = none) can guard a
# CI job against a hung build.
BUILD_TIMEOUT = float(os.environ["LMLIB_BOOK_BUILD_TIMEOUT"]) if os.environ.get(
    "LMLIB_BOOK_BUILD_TIMEOUT") else None
ARTIFACTS = ROOT / "artifacts"
ALLOWED_LINK_HOSTS = {"mybinder.org", "colab.research.google.com", "github.com"}


@dataclass(frozen=True)
class Build:
    """A finished ``jupyter-book build``: where it went and what it printed."""

    source: Path
    html: Path
    returncode: int
    output: str
    seconds: float
    cpu_seconds: float

    @property
    def warnings(self) -> list[str]:
        return [line for line in self.output.splitlines()
                if re.search(r"\b(WARNING|ERROR|CRITICAL|SEVERE):", line)]

    def pages(self) -> list[Path]:
        """Every built HTML page (the redirecting index.html included; no theme fragments)."""
        return sorted(p for p in self.html.rglob("*.html")
                      if p.relative_to(self.html).parts[0] not in ("_static", "_sources"))


def stored_outputs_config(source: Path, folder: Path) -> Path:
    """A copy of ``source/_config.yml`` that renders the stored outputs (no execution).

    Written outside the source folder, so the paths the config names relative to it (local
    extensions, the bibliography) are made absolute.
    """
    config = yaml.safe_load((source / "_config.yml").read_text(encoding="utf-8"))
    config.setdefault("execute", {})["execute_notebooks"] = "off"
    config["bibtex_bibfiles"] = [str(source / f) for f in config.get("bibtex_bibfiles", [])]
    extensions = config.get("sphinx", {}).get("local_extensions") or {}
    for name, path in extensions.items():
        extensions[name] = str(source / path)
    path = folder / "_config.yml"
    path.write_text(yaml.safe_dump(config, sort_keys=False), encoding="utf-8")
    return path


def _jupyter_book(source: Path, out: Path, config: Path | None = None) -> Build:
    if not JUPYTER_BOOK.exists():
        pytest.fail(f"jupyter-book not found next to {sys.executable}; "
                    "run `pip install -r requirements.txt`")
    env = dict(os.environ, PYTHONHASHSEED="0", NO_COLOR="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    extra = ["--config", str(config)] if config else []
    proc = subprocess.run([str(JUPYTER_BOOK), *BUILD_ARGS, str(source), "--path-output", str(out),
                           *extra],
                          cwd=source, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # Reaped descendants (kernels, dot) are included in RUSAGE_CHILDREN.
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Build(source, out / "_build" / "html", proc.returncode,
                 proc.stdout + proc.stderr, seconds, cpu)


def _temporary_folder(prefix: str) -> Path:
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


@functools.cache
def book_build() -> Build:
    """Build the real book once per process (shared by every test that needs it)."""
    out = os.environ.get("LMLIB_BOOK_BUILD_DIR")
    # Under pytest-xdist each worker process builds its own copy: one folder per worker,
    # so that two workers never write the same build.
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    out_dir = (Path(out) / worker if worker else Path(out)) if out else _temporary_folder("lmlib-book-")
    execute = os.environ.get("LMLIB_BOOK_EXECUTE", "") not in ("", "0")
    config = None if execute else stored_outputs_config(ROOT, _temporary_folder("lmlib-config-"))
    build = _jupyter_book(ROOT, out_dir, config)
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "book-build-time.txt").write_text(
        f"jupyter-book {' '.join(BUILD_ARGS)}: {build.seconds:.1f} s wall, "
        f"{build.cpu_seconds:.1f} s CPU, load average {os.getloadavg()[0]:.1f}, "
        f"exit {build.returncode}, {'cached' if out else 'fresh'} build in {out_dir}, "
        f"{'executing every chapter' if execute else 'from the stored outputs'}\n"
        + "".join(f"  {line.strip()}\n" for line in build.output.splitlines()
                  if "Executed notebook in" in line))
    (ARTIFACTS / "book-build.log").write_text(build.output)
    return build


# --- the probe book ----------------------------------------------------------------------

PROBE_TOC = """\
format: jb-book
root: intro
chapters:
  - file: probe
"""

PROBE_INTRO = """\
# Probe book

Inline math $\\mu_k = H \\Sigma H^\\top$ and a display equation:

$$
S = H \\Sigma H^\\top + R
$$

```{tableofcontents}
```
"""

PROBE_MARKDOWN = """\
# Probe chapter

Inline $y = z - h(\\mu)$, display math and an amsmath environment:

$$
K = \\Sigma H^\\top S^{-1}
$$

\\begin{align}
\\mu^+ &= \\mu + K y \\\\
\\Sigma^+ &= (I - K H)\\, \\Sigma
\\end{align}

```{graphviz}
digraph pipeline {
  rankdir=LR;
  scan -> associate -> update -> map;
  associate -> initialise -> map;
}
```

```{exercise}
:label: probe-ex

What is $K$ when $R = 0$ and $H = I$?
```

````{solution} probe-ex
:class: dropdown

Then $S = \\Sigma$ and $K = I$: the measurement replaces the estimate.
````
"""

PROBE_CODE = """\
import matplotlib.pyplot as plt
import numpy as np

x = np.linspace(0.0, 10.0, 50)
fig, ax = plt.subplots(figsize=(4, 3))
ax.plot(x, np.sqrt(x), label="sqrt")
ax.set_xlabel("range r [m]")
ax.set_ylabel("sigma [m]")
ax.legend()
plt.show()
"""


def _notebook(cells: list[nbformat.NotebookNode]) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    return nb


# What running the test suite and the tools leaves in the repository: pytest's cache (its
# README.md would become a stray page), the tests' artifacts, and notebooks and markdown
# under other tool folders. The book's exclude_patterns must keep every one out of the build.
TOOL_OUTPUT = {
    ".pytest_cache/README.md": "# pytest cache directory #\n\nDo not commit this to version control.\n",
    ".pytest_cache/v/cache/lastfailed": "{}\n",
    "artifacts/book-build-time.txt": "jupyter-book build: 1 s wall\n",
    "artifacts/report.md": "# A report written by a test\n",
    "artifacts/screenshots/notes.md": "# Screenshots\n",
    "benchmarks/table.md": "| a | b |\n|---|---|\n| 1 | 2 |\n",
}


def write_probe_book(folder: Path, failing: bool = False, tool_output: bool = False) -> Path:
    """Write the probe book (the book's own config) into ``folder``, or one with a broken cell.

    With ``tool_output`` the folder also holds what ``pytest`` and the tools write into the
    repository (:data:`TOOL_OUTPUT`, plus a stray notebook under ``artifacts/``).
    """
    folder.mkdir(parents=True, exist_ok=True)
    if tool_output:
        for rel, text in TOOL_OUTPUT.items():
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            (folder / rel).write_text(text)
        stray = [nbformat.v4.new_markdown_cell("# Stray notebook"),
                 nbformat.v4.new_code_cell("raise RuntimeError('stray notebook executed')")]
        nbformat.write(_notebook(stray), folder / "artifacts" / "stray.ipynb")
    shutil.copy(ROOT / "_config.yml", folder / "_config.yml")
    shutil.copy(ROOT / "references.bib", folder / "references.bib")
    shutil.copytree(ROOT / "book" / "_ext", folder / "book" / "_ext",
                    ignore=shutil.ignore_patterns("__pycache__"))
    (folder / "intro.md").write_text(PROBE_INTRO)
    if not failing:
        (folder / "_toc.yml").write_text(PROBE_TOC)
        nbformat.write(_notebook([nbformat.v4.new_markdown_cell(PROBE_MARKDOWN),
                                  nbformat.v4.new_code_cell(PROBE_CODE)]), folder / "probe.ipynb")
    else:
        # Only the broken chapter, so this build stays cheap.
        (folder / "_toc.yml").write_text(PROBE_TOC.replace("file: probe", "file: failing"))
        nbformat.write(_notebook([
            nbformat.v4.new_markdown_cell("# A chapter with a broken cell"),
            nbformat.v4.new_code_cell("raise RuntimeError('deliberate cell error')"),
        ]), folder / "failing.ipynb")
    return folder


@functools.cache
def probe_build() -> Build:
    """Build the probe book once per process, in a folder that also holds the suite's output."""
    folder = _temporary_folder("lmlib-probe-")
    return _jupyter_book(write_probe_book(folder / "src", tool_output=True), folder / "out")


# --- HTML inspection (stdlib parser, so no extra dependency) ------------------------------

from html.parser import HTMLParser  # noqa: E402


class _Resources(HTMLParser):
    """Collect every URL a page makes the browser *load* (not plain links)."""

    LOADS = {("script", "src"), ("img", "src"), ("iframe", "src"), ("embed", "src"),
             ("object", "data"), ("source", "src"), ("video", "src"), ("audio", "src"),
             ("video", "poster"), ("input", "src"), ("track", "src"), ("image", "href")}

    def __init__(self) -> None:
        super().__init__()
        self.loads: list[tuple[str, str]] = []
        self.anchors: list[dict[str, str]] = []
        self.styles: list[str] = []
        self._in_style = False

    def handle_starttag(self, tag, attrs):
        a = {k: (v or "") for k, v in attrs}
        for attr in ("src", "data", "href", "poster", "srcset"):
            if attr in a and ((tag, attr) in self.LOADS or (tag == "img" and attr == "srcset")):
                self.loads.append((tag, a[attr]))
        if tag == "link" and "href" in a:
            self.loads.append((f"link[rel={a.get('rel', '')}]", a["href"]))
        if tag == "a":
            self.anchors.append(a)
        if "style" in a:
            self.styles.append(a["style"])
        self._in_style = tag == "style"

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            self.styles.append(data)


def parse_page(path: Path) -> _Resources:
    parser = _Resources()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


CSS_URL = re.compile(r"""url\(\s*['"]?([^'")]+)['"]?\s*\)|@import\s+['"]([^'"]+)['"]""")


def external(url: str) -> bool:
    """True when loading ``url`` would reach another host (data: and relative URLs do not)."""
    parsed = urlparse(url.strip())
    return parsed.scheme not in ("", "data", "file", "blob", "about", "javascript") or \
        url.strip().startswith("//")


def external_loads(html: Path) -> list[str]:
    """Every URL outside ``html`` that a page or stylesheet of the built site would load."""
    found = []
    for page in sorted(html.rglob("*.html")):
        parsed = parse_page(page)
        found += [f"{page.relative_to(html)}: <{tag}> {url}"
                  for tag, url in parsed.loads if external(url)]
        for style in parsed.styles:
            found += [f"{page.relative_to(html)}: style url({m})"
                      for m in filter(None, sum(CSS_URL.findall(style), ())) if external(m)]
    for css in sorted(html.rglob("*.css")):
        text = re.sub(r"/\*.*?\*/", "", css.read_text(encoding="utf-8", errors="replace"), flags=re.S)
        found += [f"{css.relative_to(html)}: url({m})"
                  for m in filter(None, sum(CSS_URL.findall(text), ())) if external(m)]
    return found


def notebook_pages(build: Build) -> list[tuple[str, Path]]:
    """(source path, HTML page) for every chapter written as a notebook."""
    pairs = []
    for src in sorted((build.html / "_sources").rglob("*.ipynb")):
        rel = src.relative_to(build.html / "_sources")
        pairs.append((rel.as_posix(), build.html / rel.with_suffix(".html")))
    return pairs


# --- fixtures --------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def book() -> Build:
    return book_build()


@pytest.fixture(scope="session")
def probe() -> Build:
    return probe_build()


# --- the real book -------------------------------------------------------------------------------

@pytest.mark.slow
def test_book_builds_without_warnings(book):
    assert book.returncode == 0, f"jupyter-book build failed:\n{book.output[-4000:]}"
    assert not book.warnings, "the build printed warnings:\n" + "\n".join(book.warnings)
    assert (book.html / "index.html").is_file()


def never_run(cell, path) -> bool:
    """Whether a code cell is shown but never run (code for data the course does not ship).

    Such a cell is tagged ``skip-execution`` (the build and tools/execute_notebooks.py skip
    it) and must be tagged ``nbval-skip`` too and be stored without outputs, so that no
    test and no reader sees an output the book never produced.
    """
    tags = cell.metadata.get("tags", [])
    if "skip-execution" not in tags:
        return False
    assert "nbval-skip" in tags, f"{path.name}: a skip-execution cell without nbval-skip"
    assert not cell.outputs and cell.execution_count is None, \
        f"{path.name}: a skip-execution cell stored with outputs"
    return True


def test_a_never_run_cell_must_be_stored_unrun_and_skipped_by_nbval():
    path = Path("x.ipynb")
    plain = nbformat.v4.new_code_cell("1")
    assert not never_run(plain, path)
    cell = nbformat.v4.new_code_cell("load_data()")
    cell.metadata["tags"] = ["skip-execution", "nbval-skip"]
    assert never_run(cell, path)
    cell.metadata["tags"] = ["skip-execution"]
    with pytest.raises(AssertionError, match="nbval-skip"):
        never_run(cell, path)
    cell.metadata["tags"] = ["skip-execution", "nbval-skip"]
    cell.execution_count = 3
    with pytest.raises(AssertionError, match="outputs"):
        never_run(cell, path)


@pytest.mark.slow
def test_every_chapter_is_stored_as_one_top_to_bottom_run():
    """The build renders stored outputs, so each chapter must be stored executed: every
    code cell after the hidden install cell (written unexecuted by tools/add_setup_cell.py)
    has an execution count, and the counts rise by one, as in a single run of all cells.
    Whether those outputs are what the code gives now is nbval's check on each chapter."""
    for path in sorted((ROOT / "book").glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code" and not never_run(c, path)]
        counts = [c.execution_count for c in code[1:]]
        assert None not in counts, f"{path.name}: unexecuted cells; run tools/execute_notebooks.py"
        assert all(b == a + 1 for a, b in zip(counts, counts[1:])), \
            f"{path.name}: cells stored out of order ({counts}); run tools/execute_notebooks.py"


def test_the_stored_outputs_config_only_turns_execution_off(tmp_path):
    written = yaml.safe_load(stored_outputs_config(ROOT, tmp_path).read_text())
    original = yaml.safe_load((ROOT / "_config.yml").read_text())
    assert written["execute"].pop("execute_notebooks") == "off"
    assert original["execute"].pop("execute_notebooks") == "cache"
    for name, path in written["sphinx"]["local_extensions"].items():
        assert Path(path) == ROOT / original["sphinx"]["local_extensions"][name]
    written["sphinx"]["local_extensions"] = original["sphinx"]["local_extensions"]
    assert [Path(f) for f in written.pop("bibtex_bibfiles")] == \
        [ROOT / f for f in original.pop("bibtex_bibfiles")]
    assert written == original


def test_every_toc_file_is_built(book):
    toc = (ROOT / "_toc.yml").read_text()
    files = re.findall(r"(?:root|file):\s*(\S+)", toc)
    missing = [f for f in files if not (book.html / f"{f}.html").is_file()]
    assert files and not missing, f"no HTML page for {missing}"


@pytest.mark.slow
def test_book_loads_nothing_from_other_hosts(book):
    found = external_loads(book.html)
    assert not found, "pages load assets from other hosts:\n" + "\n".join(found[:50])


CDN_HOSTS = ("unpkg.com", "jsdelivr.net", "cdnjs", "googleapis.com", "gstatic.com",
             "polyfill.io", "mathjax.org/mathjax", "jquery.com")


@pytest.mark.slow
def test_no_page_names_a_cdn(book):
    # Stronger than "loads nothing": not even an unused inline script may point at a CDN
    # (sphinx-thebe's is dropped by book/_ext/offline_html.py).
    found = [f"{p.relative_to(book.html)}: {host}" for p in book.pages()
             for host in CDN_HOSTS if host in p.read_text(encoding="utf-8")]
    assert not found, found


@pytest.mark.slow
def test_mathjax_3_is_served_locally(book):
    pages_with_math = [p for p in book.pages()
                       if 'class="math' in p.read_text(encoding="utf-8")]
    for page in pages_with_math:
        scripts = [u for tag, u in parse_page(page).loads if tag == "script" and "mathjax" in u]
        assert scripts, f"{page.name} has math but loads no MathJax"
        for url in scripts:
            assert not external(url), url
            target = (page.parent / url.split("?")[0]).resolve()
            assert target.is_file(), f"{page.name}: {url} is not in the build"
            head = target.read_text(encoding="utf-8", errors="replace")
            version = re.search(r'\bVERSION\s*=\s*"(\d+)\.|version\s*:\s*"(\d+)\.', head) or \
                re.search(r'"(3)\.\d+\.\d+"', head)
            assert version and "3" in version.groups(), f"{url} is not MathJax 3"
    fonts = book.html / "_static" / "mathjax" / "output" / "chtml" / "fonts" / "woff-v2"
    assert any(fonts.glob("*.woff")), "MathJax's CHTML fonts are not in the build"


@pytest.mark.slow
def test_chapters_have_launch_download_and_repository_buttons(book):
    repo_url = re.search(r"^\s*url:\s*(\S+)", (ROOT / "_config.yml").read_text(), re.M).group(1)
    launch = yaml.safe_load((book.source / "_config.yml").read_text(encoding="utf-8")).get(
        "launch_buttons") or {}
    hub = (launch.get("jupyterhub_url") or "").rstrip("/")
    chapters = notebook_pages(book)          # the exercises' pages too
    assert chapters, "no chapter is a notebook"
    for src, page in chapters:
        anchors = parse_page(page).anchors
        hrefs = [a.get("href", "") for a in anchors]
        binder = [h for h in hrefs if urlparse(h).hostname == "mybinder.org"]
        colab = [h for h in hrefs if urlparse(h).hostname == "colab.research.google.com"]
        assert binder and all(src in h for h in binder), f"{src}: Binder button {binder}"
        assert colab and all(h.endswith(src) for h in colab), f"{src}: Colab button {colab}"
        downloads = [h for h in hrefs if h.endswith(f"_sources/{src}")]
        assert downloads, f"{src}: no download button for the notebook"
        target = (page.parent / downloads[0]).resolve()
        assert target.is_file() and nbformat.read(target, as_version=4).cells, target
        assert repo_url in hrefs, f"{src}: no repository button"
        if hub:                              # launch_buttons.jupyterhub_url is set
            assert any(h.startswith(f"{hub}/hub/user-redirect/git-pull?") and src in h
                       for h in hrefs), f"{src}: no JupyterHub button"
    # Links to other hosts are only the launch and repository buttons.
    allowed = ALLOWED_LINK_HOSTS | ({urlparse(hub).hostname} if hub else set())
    for page in book.pages():
        for a in parse_page(page).anchors:
            host = urlparse(a.get("href", "")).hostname
            assert host is None or host in allowed or "reference" in \
                a.get("class", "") or "external" in a.get("class", ""), (page.name, a)


class _TextOutsideTables(HTMLParser):
    """The visible text of a page that is not inside a table, code or maths."""

    SKIP = {"table", "pre", "code", "script", "style", "math", "svg"}

    def __init__(self):
        super().__init__()
        self.open: list[str] = []          # skipped elements we are inside, innermost last
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag in self.SKIP or "math" in (dict(attrs).get("class") or "").split():
            self.open.append(tag)

    def handle_endtag(self, tag):
        if self.open and self.open[-1] == tag:
            self.open.pop()

    def handle_data(self, data):
        if not self.open:
            self.text.append(data)


#: A Markdown table's delimiter row, as a reader would see it unrendered: ``|---|:--:|``.
RAW_TABLE_ROW = re.compile(r"\|\s*:?-{3,}:?\s*\|")


def raw_table_text(html: str) -> list[str]:
    """Lines of ``html``'s visible text that look like an unrendered Markdown table."""
    parser = _TextOutsideTables()
    parser.feed(html)
    return [line.strip() for line in "".join(parser.text).splitlines()
            if RAW_TABLE_ROW.search(line)]


def test_raw_table_text_is_found_only_outside_tables():
    assert raw_table_text("<p>| a | b |\n|---|---|\n| 1 | 2 |</p>") == ["|---|---|"]
    assert raw_table_text("<table><tr><td>|---|</td></tr></table><pre>|---|</pre>") == []


@pytest.mark.slow
def test_no_page_shows_a_table_as_raw_text(book):
    found = {page.name: rows for page in book.pages()
             if (rows := raw_table_text(page.read_text(encoding="utf-8")))}
    assert not found, f"Markdown tables rendered as text (myst-nb's markdown format?): {found}"


#: A chapter, figure, section or exercise number typed into prose. Numbers are given by
#: the build ({numref}), so a renumbering can never leave a stale one behind.
TYPED_NUMBER = re.compile(r"\b(?:[Cc]hapters?|[Ff]ig(?:ure)?s?\.?|[Ss]ections?|[Ee]xercises?)"
                          r"\s+\d+(?:\.\d+)?\b")
#: Typed numbers that are not this book's: chapters of a cited book.
OTHER_BOOKS = ("treat it in chapter 10 (EKF SLAM)", "derive it in chapter 13")


def typed_numbers(markdown: str) -> list[str]:
    """Typed chapter/figure/section/exercise numbers in ``markdown`` (roles and code left out)."""
    # A link whose text is a number ({doc}`chapter 9 <10_the_mapper>`) is typed too.
    typed_links = re.findall(r"\{doc\}`((?:[Cc]hapters? )?\d+) <", markdown)
    text = re.sub(r"\{[a-z:]+\}`[^`]*`", "", markdown)            # {numref}`chapter %s <x>`, ...
    text = re.sub(r"```.*?```", "", text, flags=re.S)               # code blocks
    text = re.sub(r"`[^`]*`", "", text)                            # inline code
    for phrase in OTHER_BOOKS:
        text = text.replace(phrase, "")
    return typed_links + [m.group(0) for m in TYPED_NUMBER.finditer(text)]


def test_typed_numbers_are_found():
    assert typed_numbers("see chapter 6 and Fig. 2.4, or Section 5.5") == \
        ["chapter 6", "Fig. 2.4", "Section 5.5"]
    assert typed_numbers("see {numref}`chapter %s <chapter-ekf-update>` and `chapter 6`") == []
    assert typed_numbers("chapter {doc}`9 <10_the_mapper>`") == ["9"]


def test_prose_cross_references_are_numbered_by_the_build():
    found = {}
    for page in sorted((ROOT / "book").glob("*.ipynb")) + sorted((ROOT / "book").glob("*.md")):
        if page.suffix == ".ipynb":
            cells = [c.source for c in nbformat.read(page, as_version=4).cells
                     if c.cell_type == "markdown"]
        else:
            cells = [page.read_text(encoding="utf-8")]
        hits = [hit for cell in cells for hit in typed_numbers(cell)]
        if hits:
            found[page.name] = hits
    assert not found, ("typed numbers in prose (use {numref}`chapter %s <chapter-...>`, "
                       f"{{numref}}`fig-...`, {{ref}} or {{doc}}): {found}")


def test_the_exercises_name_chapters_by_links_not_numbers():
    # The students' notebooks run outside the book too (JupyterLab, Colab), where {numref} shows
    # as raw text: they link to a chapter's notebook by its title. "Exercise 3" is the id ex03.
    found = {}
    for page in sorted((ROOT / "solutions").glob("ex*.ipynb")):
        cells = [c.source for c in nbformat.read(page, as_version=4).cells
                 if c.cell_type == "markdown"]
        hits = [hit for cell in cells for hit in typed_numbers(cell)
                if not hit.lower().startswith("exercise")]
        if hits:
            found[page.name] = hits
    assert not found, f"typed chapter/figure/section numbers in the exercises: {found}"


#: The most characters a code line or a printed output line may have, per kind of box.
#: Measured in Chromium at 1280x860 on the built book (DejaVu Sans Mono, the theme's 14 px
#: monospace: 8.43 px a character; Menlo, Cascadia Code and Source Code Pro are 0.6 em too):
#: a code cell's box is 684 px wide and an output's 688 px, less 2 x 16 px padding, so 652
#: and 656 px: 77 characters (649 px). A cell whose code is hidden behind "Show code cell
#: source" (tag hide-input) opens into a 666 px box: 75 characters. A code block inside a
#: solution dropdown (a directive's fence) is 619 px: 69 characters.
#: test_browser.COLUMN measures the real overflow in pixels on every page.
MAX_LINE_CHARS = 77
MAX_HIDDEN_CODE_CHARS = 75
MAX_BOXED_CODE_CHARS = 69
#: Outputs that the page shows instead of their text/plain (myst-nb's render priority).
RICH_MIME = ("text/html", "image/png", "image/jpeg", "image/svg+xml", "text/markdown",
             "text/latex", "application/javascript")
ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
#: A fence line in markdown: ``` or ~~~ and an info string (a language, a {directive}, none).
FENCE = re.compile(r"^\s*(`{3,}|~{3,})\s*(.*?)\s*$")
#: The info strings of fenced blocks that show code as typed ({math}, {exercise}: not code).
CODE_LANGUAGES = {"", "python", "ipython", "ipython3", "bash", "console", "text", "sh"}


def _shown_output_text(output: nbformat.NotebookNode) -> str:
    """The text a reader sees for one stored output ("" for figures, tables, glue)."""
    if output.get("output_type") == "stream":
        return output.get("text", "")
    if output.get("output_type") == "error":
        return "\n".join(output.get("traceback", []))
    data = output.get("data", {})
    if "scrapbook" in output.get("metadata", {}) or any(m in data for m in RICH_MIME):
        return ""
    return data.get("text/plain", "")


def _fenced_code(markdown: str) -> list[tuple[str, bool]]:
    """The lines inside markdown's fenced code blocks (```python, ```bash, plain ```), each
    with whether its block sits inside a directive's fence (````{solution} ... ```python
    ... ``` ... ````), whose box is narrower."""
    lines, stack = [], []                    # stack of (fence, is code)
    for line in markdown.splitlines():
        m = FENCE.match(line)
        inside_code = bool(stack) and stack[-1][1]
        if m and stack and not m.group(2) and m.group(1)[0] == stack[-1][0][0] \
                and len(m.group(1)) >= len(stack[-1][0]):
            stack.pop()
        elif m and not inside_code:
            stack.append((m.group(1), m.group(2) in CODE_LANGUAGES))
        elif inside_code:
            lines.append((line, len(stack) > 1))
    return lines


def wide_lines(page: Path) -> list[str]:
    """Every code line and printed output line of ``page`` (a notebook or a markdown file)
    longer than its box holds (MAX_LINE_CHARS, MAX_HIDDEN_CODE_CHARS, MAX_BOXED_CODE_CHARS),
    as "cell N, code|output|fenced code line L: C chars (limit X): text..."."""
    found = []

    def check(where: str, text: str, limit: int) -> None:
        for number, line in enumerate(ANSI.sub("", text).expandtabs(8).splitlines(), 1):
            if len(line.rstrip()) > limit:
                found.append(f"{where} line {number}: {len(line.rstrip())} chars (limit "
                             f"{limit}): {line[:50]}...")

    def check_fenced(where: str, markdown: str) -> None:
        fenced = _fenced_code(markdown)
        for boxed, limit in ((False, MAX_LINE_CHARS), (True, MAX_BOXED_CODE_CHARS)):
            check(where + (" in a box" if boxed else ""),
                  "\n".join(line if b == boxed else "" for line, b in fenced), limit)

    if page.suffix == ".md":
        check_fenced("fenced code", page.read_text(encoding="utf-8"))
        return found
    in_solution = False          # between {solution-start} and {solution-end}: the dropdown's box
    for index, cell in enumerate(nbformat.read(page, as_version=4).cells):
        tags = set(cell.get("metadata", {}).get("tags", []))
        if "remove-cell" in tags:
            continue
        if cell.cell_type == "markdown":
            check_fenced(f"cell {index}, fenced code", cell.source)
            if "{solution-start}" in cell.source:
                in_solution = True
            if "{solution-end}" in cell.source:
                in_solution = False
            continue
        if cell.cell_type != "code":
            continue
        where, box = f"cell {index}", MAX_LINE_CHARS
        if in_solution:
            where, box = f"cell {index} in a solution", MAX_BOXED_CODE_CHARS
        if "remove-input" not in tags:
            limit = min(box, MAX_HIDDEN_CODE_CHARS) if "hide-input" in tags else box
            check(f"{where}, code", cell.source, limit)
        if "remove-output" not in tags:
            for output in cell.get("outputs", []):
                check(f"{where}, output", _shown_output_text(output), box)
    return found


def test_wide_lines_are_found(tmp_path):
    """The check itself: long code, printed and fenced lines are found, each against its
    box (a hidden cell's and an exercise's are narrower); the same content at its limit,
    a figure's text/plain, a removed cell and glue are not."""
    def x(n):
        return "x" * n
    long, ok = x(MAX_LINE_CHARS + 1), x(MAX_LINE_CHARS)
    boxed = (f"````{{solution}} ex\n```python\n{x(MAX_BOXED_CODE_CHARS)}\n"
             f"{x(MAX_BOXED_CODE_CHARS + 1)}\n```\n````")
    nb = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_markdown_cell(f"Text {long}\n\n```python\n{long}\n```\n\n```{{math}}\n{long}\n```"),
        nbformat.v4.new_code_cell(f"{ok}\n{long}", outputs=[
            nbformat.v4.new_output("stream", name="stdout", text=f"\x1b[1m{ok}\x1b[0m\n{long}\n"),
            nbformat.v4.new_output("display_data", data={"text/plain": long, "image/png": ""}),
            nbformat.v4.new_output("execute_result", data={"text/plain": long}, execution_count=1),
        ]),
        nbformat.v4.new_code_cell(long, metadata={"tags": ["remove-cell"]}),
        nbformat.v4.new_code_cell(f"{x(MAX_HIDDEN_CODE_CHARS)}\n{x(MAX_HIDDEN_CODE_CHARS + 1)}",
                                  metadata={"tags": ["hide-input"]}),
        nbformat.v4.new_markdown_cell(boxed),
        # a gated solution: its code cells sit in the dropdown's narrower box
        nbformat.v4.new_markdown_cell("````{solution-start} ex\n````"),
        nbformat.v4.new_code_cell(f"{x(MAX_BOXED_CODE_CHARS)}\n{x(MAX_BOXED_CODE_CHARS + 1)}"),
        nbformat.v4.new_markdown_cell("````{solution-end}\n````"),
        nbformat.v4.new_code_cell(x(MAX_BOXED_CODE_CHARS + 1)),
    ])
    path = tmp_path / "page.ipynb"
    nbformat.write(nb, path)
    found = wide_lines(path)
    assert [f.split(":")[0] for f in found] == [
        "cell 0, fenced code line 1", "cell 1, code line 2", "cell 1, output line 2",
        "cell 1, output line 1", "cell 3, code line 2", "cell 4, fenced code in a box line 2",
        "cell 6 in a solution, code line 2"], found
    (tmp_path / "page.md").write_text(f"# T\n\n```bash\n{ok}\n{long}\n```\n{long}\n")
    assert [f.split(":")[0] for f in wide_lines(tmp_path / "page.md")] == ["fenced code line 2"]


def test_sci_text_writes_numbers_as_prose():
    """Glued numbers in sentences: powers of ten with superscripts, no "1e-12" or "inf"."""
    from lmlib.booktools import sci_text

    assert sci_text(1e-12) == "10\u207b\u00b9\u00b2"
    assert sci_text(8.7e-06, 1) == "8.7 \u00d7 10\u207b\u2076"
    assert sci_text(-2.5e-3, 1) == "\u22122.5 \u00d7 10\u207b\u00b3"
    assert sci_text(1e50) == "10\u2075\u2070"
    assert (sci_text(0.0, 1), sci_text(0.74, 1), sci_text(-1.1, 1)) == ("0", "0.74", "\u22121.1")
    assert [sci_text(float(x)) for x in ("inf", "-inf", "nan")] == [
        "infinity", "minus infinity", "not a number"]


#: The chapters, the exercise notebooks the book shows (_toc.yml's Exercises part) and the
#: solutions they are generated from (a line wrapped there is wrapped in both; the
#: instructor reads the solution in the same Jupyter column).
BOOK_PAGES = (sorted((ROOT / "book").glob("*.ipynb")) + sorted((ROOT / "book").glob("*.md"))
              + sorted((ROOT / "exercises").glob("*.ipynb"))
              + sorted((ROOT / "solutions").glob("*.ipynb")))


@pytest.mark.parametrize("page", BOOK_PAGES, ids=[
    p.name if p.parent.name == "book" else f"{p.parent.name}/{p.name}" for p in BOOK_PAGES])
def test_code_and_printed_lines_fit_the_column(page):
    """At 1280 px no code line and no printed output line of a page is wider than its box
    (MAX_LINE_CHARS and the narrower boxes' limits; one test per page, so that each chapter
    and each exercise reports on its own)."""
    found = wide_lines(page)
    assert not found, (f"{page.name}: {len(found)} lines longer than their box holds (wrap "
                       "the code; format the output: fewer digits or columns, "
                       "np.set_printoptions(linewidth=77)):\n  " + "\n  ".join(found))


class _Images(HTMLParser):
    """Every ``<img>`` of a page's article (the theme's logos and launch icons are not content)."""

    def __init__(self):
        super().__init__()
        self.images: list[dict] = []
        self.in_article = 0

    def handle_starttag(self, tag, attrs):
        if tag == "article":
            self.in_article += 1
        elif tag == "img" and self.in_article:
            self.images.append(dict(attrs))

    def handle_endtag(self, tag):
        if tag == "article":
            self.in_article -= 1


def bad_alt(image: dict) -> str | None:
    """Why ``image``'s alt text tells a screen-reader user nothing, or None."""
    alt = (image.get("alt") or "").strip()
    src = image.get("src", "")
    if not alt:
        return f"no alt text ({src})"
    if re.fullmatch(r"[\w./-]+\.(png|svg|jpe?g|gif)", alt) or alt == Path(src).name:
        return f"a file name as alt text: {alt!r}"
    if len(alt.split()) < 3:
        return f"an alt text of fewer than three words: {alt!r}"
    return None


def test_bad_alt_finds_empty_paths_and_labels():
    assert bad_alt({"src": "a.png"}) == "no alt text (a.png)"
    assert "file name" in bad_alt({"src": "_images/x.png", "alt": "_images/x.png"})
    assert bad_alt({"src": "x.png", "alt": "Landmark (5, 4) of the lesson's world."}) is None


@pytest.mark.slow
def test_every_figure_has_a_meaningful_alt_text(book):
    found = {}
    for page in book.pages():
        parser = _Images()
        parser.feed(page.read_text(encoding="utf-8"))
        problems = [p for image in parser.images if (p := bad_alt(image))]
        if problems:
            found[page.name] = problems
    assert not found, found


@pytest.mark.slow
def test_the_redirecting_index_has_a_language_and_a_title(book):
    """WCAG 3.1.1 and 2.4.2: even the page that only redirects to the first chapter."""
    text = (book.html / "index.html").read_text(encoding="utf-8")
    assert re.search(r"<html lang=\"\w+", text) and re.search(r"<title>[^<]+</title>", text), text
    assert 'http-equiv="Refresh"' in text and "book/intro.html" in text


@pytest.mark.slow
def test_search_index_is_built(book):
    search = (book.html / "search.html").read_text(encoding="utf-8")
    assert "searchindex.js" in search
    index = (book.html / "searchindex.js").read_text(encoding="utf-8")
    assert "landmark" in index.lower()


# --- the probe book: the same config on every feature, and a failing cell ------------------------

@pytest.mark.slow
def test_probe_book_builds_with_the_book_config(probe):
    assert probe.returncode == 0, probe.output[-4000:]
    assert not probe.warnings, "\n".join(probe.warnings)
    assert not external_loads(probe.html)


@pytest.mark.slow
def test_build_succeeds_after_the_suite_wrote_its_output(probe):
    # The probe's source folder holds .pytest_cache/, artifacts/ (with a notebook whose cell
    # raises) and benchmarks/, as a repository does after `pytest`: `jupyter-book build -W`
    # must neither turn them into pages nor execute them.
    assert probe.returncode == 0, probe.output[-4000:]
    assert not probe.warnings, "\n".join(probe.warnings)
    assert "stray notebook executed" not in probe.output
    built = {p.relative_to(probe.html).as_posix() for p in probe.html.rglob("*.html")}
    stray = sorted(p for p in built if p.split("/")[0] in (".pytest_cache", "artifacts", "benchmarks"))
    assert not stray, f"tool output became pages: {stray}"


def test_the_book_config_excludes_what_the_suite_writes():
    # Cheap companion of the probe test: the real config names each folder.
    text = (ROOT / "_config.yml").read_text()
    patterns = re.search(r"^exclude_patterns:\s*\[(.*)\]", text, re.M).group(1)
    for folder in (".pytest_cache", "artifacts", "_build", ".venv"):
        assert folder in patterns, f"_config.yml exclude_patterns does not name {folder}"


@pytest.mark.slow
def test_flowcharts_are_local_svg(probe, book):
    for build in (probe, book):
        for page in build.pages():
            text = page.read_text(encoding="utf-8")
            for block in re.findall(r'<div class="graphviz">(.*?)</div>', text, re.S):
                m = re.search(r'<object data="([^"]+)" type="image/svg\+xml"', block) or \
                    re.search(r"(<svg)\b", block)
                assert m, f"{page.name}: a flowchart that is not SVG: {block[:200]}"
                if m.group(1) != "<svg":
                    svg = (page.parent / m.group(1)).resolve()
                    assert svg.is_file() and "<svg" in svg.read_text(), svg
    assert '<div class="graphviz">' in (probe.html / "probe.html").read_text()


@pytest.mark.slow
def test_a_cell_error_fails_the_build(tmp_path):
    build = _jupyter_book(write_probe_book(tmp_path / "src", failing=True), tmp_path / "out")
    assert build.returncode != 0, "a notebook whose cell raises did not fail the build"
    assert "deliberate cell error" in build.output, build.output[-3000:]


def test_external_detects_other_hosts():
    assert external("https://cdn.example.org/x.js") and external("//cdn.example.org/x.js")
    assert not external("../_static/mathjax/tex-chtml.js")
    assert not external("data:image/svg+xml;base64,AAAA")


def test_external_loads_flags_scripts_styles_and_css(tmp_path):
    (tmp_path / "a.html").write_text(
        '<html><head><script src="https://cdn.example.org/m.js"></script>'
        '<link rel="stylesheet" href="local.css"><style>@import "https://f.example.org/x.css";'
        '</style></head><body><img src="ok.png"><a href="https://elsewhere.example.org">x</a>'
        '</body></html>')
    (tmp_path / "local.css").write_text(
        '/* url(https://comment.example.org/ignored.woff) */\n'
        '@font-face { src: url("https://fonts.example.org/f.woff2") }\n'
        '.a { background: url(data:image/png;base64,AAAA) }')
    found = external_loads(tmp_path)
    assert len(found) == 3, found
    assert any("m.js" in f for f in found) and any("f.woff2" in f for f in found)
    assert any("x.css" in f for f in found)
