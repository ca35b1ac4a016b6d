"""Write the course as students get it: ``python -m lmgrade release --out DIR [--url URL]``.

The instructor's repository (this one) stays private: it holds ``solutions/``, the tests,
the tools and the lecturer's guide. The release is what is published, for instance as a
public repository of its own with GitHub Pages:

* ``book/`` and the book's configuration, with every pointer to a solution notebook
  removed from the pages (a sentence that names ``solutions/...``, a link into it), the
  lecturer's guide left out of the contents, and ``repository.url`` set to ``--url``;
* ``exercises/`` (the generated student notebooks) and ``lmlib/`` (the library and the
  grader with the exercises' public tests; hidden tests live outside the repository, in
  the folder passed to ``--hidden``, and are never copied);
* ``lmgrade/`` (the grader: ``python -m lmgrade check``, the notebooks' check cell);
* ``README.md`` for students (set-up, what to hand in, how to check, running one's own copy),
  a ``.gitignore`` for what the set-up leaves in the folder, a students' ``requirements.txt``
  (the course's ranges of what a student needs: no test, lint or browser tools),
  ``pyproject.toml``, ``LICENSE``, and the book workflow, so that the release publishes its
  own book. No maintainers' ``tools/``.

Every notebook's set-up cell (``tools/add_setup_cell.py``) is rewritten for the release's
URL, so a student's install cell installs the public package, not the private one.

With ``--term FILE`` (:mod:`lmgrade.variants`) the release is that term's variant:
``exercises/`` is written from ``solutions/`` with the term's "This term" cell, and
``lmgrade/term.json`` ships the term's parameters, which the students' check reads.

``out`` may be an existing release repository (a folder with ``.git``): it is updated in
place (everything but ``.git`` is replaced) and the change committed when git is available.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import nbformat
import yaml

ROOT = Path(__file__).resolve().parents[1]

#: Copied as they are (files or folders, relative to the repository root).
COPY = ("pyproject.toml", "LICENSE", "references.bib", "_toc.yml",
        "lmlib", "lmgrade", "exercises", "book", ".github/workflows/book.yml")
#: What a student installs (names as in requirements.txt, whose ranges are kept): the
#: numerics, JupyterLab and its kernel, the grader's nbformat, and the book's tools (the
#: release builds its own book). Not the maintainers' test, lint and browser tools.
STUDENT_REQUIREMENTS = ("numpy", "scipy", "sympy", "matplotlib", "numba", "nbformat",
                        "ipykernel", "jupyterlab", "jupyter-book", "myst-nb", "sphinx-exercise",
                        "sphinx-proof", "sphinx-togglebutton", "sphinxcontrib-bibtex",
                        "sphinx-mathjax-offline")
#: The release's .gitignore: what the set-up, a book build and JupyterLab leave behind.
GITIGNORE = """# Left by the set-up (README), a book build and JupyterLab; never committed.
.venv/
*.egg-info/
_build/
.ipynb_checkpoints/
__pycache__/
"""
#: Never in a release, wherever they appear.
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", ".ipynb_checkpoints", "*.egg-info",
                                "_build", ".pytest_cache")
#: Pages of the instructor's book that students do not get.
INSTRUCTOR_PAGES = ("book/lecturers_guide",)

# A reference to the solutions folder: `solutions/ex01_x.ipynb`, ../solutions/, a link.
SOLUTION_REF = re.compile(r"(?<![\w-])(?:\.\./|\./)?solutions/")
# Sentence boundaries inside a paragraph: a full stop, ! or ? followed by white space.
_SENTENCE_END = re.compile(r"[.!?](?=\s|$)")


def strip_solution_pointers(text: str) -> str:
    """``text`` (Markdown) without the sentences that point into ``solutions/``.

    A sentence is cut from the end of the previous one (or the paragraph's start) to its
    own full stop; dots inside a path (``ex01.ipynb``) are not sentence ends because they
    are not followed by white space. A paragraph left empty disappears with its blank line.
    """
    while (m := SOLUTION_REF.search(text)) is not None:
        para_start = text.rfind("\n\n", 0, m.start())
        para_start = 0 if para_start < 0 else para_start + 2
        para_end = text.find("\n\n", m.end())
        para_end = len(text) if para_end < 0 else para_end
        ends = [e.end() for e in _SENTENCE_END.finditer(text, para_start, m.start())]
        start = ends[-1] if ends else para_start
        end_m = _SENTENCE_END.search(text, m.end(), para_end)
        end = end_m.end() if end_m else para_end
        while end < para_end and text[end].isspace():  # the next sentence moves up
            end += 1
        if start == para_start and end == para_end:  # the whole paragraph goes
            end = min(len(text), end + 2)
            joint = ""
        else:
            joint = " " if start > para_start and end < para_end else ""
        text = text[:start] + joint + text[end:]
    return text


def solution_pointers(text: str) -> list[str]:
    """Each line of ``text`` that still refers to ``solutions/`` (for the checks)."""
    return [line for line in text.splitlines() if SOLUTION_REF.search(line)]


def _setup_cell_tool():
    path = ROOT / "tools" / "add_setup_cell.py"
    spec = importlib.util.spec_from_file_location("lmlib_add_setup_cell", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _release_notebook(path: Path, spec: str, tool) -> None:
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            cell.source = strip_solution_pointers(cell.source)
        elif cell.cell_type == "code":  # a stored output that names a solution notebook
            for out in cell.get("outputs", []):
                if out.get("output_type") == "stream" and SOLUTION_REF.search(out.get("text", "")):
                    out["text"] = strip_solution_pointers(out["text"])
    ids = [nb.cells[k].get("id") for k in tool.find_setup_cells(nb)]
    tool.apply(nb, spec)
    # The new set-up cell keeps the old one's id (a fresh one is random): the same course
    # gives the same release, so updating a release repository commits only what changed.
    if ids and ids[0] and "id" in nb.cells[0]:
        nb.cells[0]["id"] = ids[0]
    nbformat.write(nb, path)


def _release_toc(path: Path) -> None:
    toc = yaml.safe_load(path.read_text(encoding="utf-8"))

    def keep(entries):
        out = []
        for entry in entries:
            if entry.get("file") in INSTRUCTOR_PAGES:
                continue
            for key in ("chapters", "sections", "parts"):
                if key in entry:
                    entry[key] = keep(entry[key])
            out.append(entry)
        return out

    toc["parts"] = keep(toc.get("parts", []))
    path.write_text("# Table of contents of the students' release (written by lmgrade.release)\n"
                    + yaml.safe_dump(toc, sort_keys=False), encoding="utf-8")


def _release_config(path: Path, url: str) -> None:
    # A targeted edit, not a YAML round trip: the file's comments explain its settings.
    text = path.read_text(encoding="utf-8")
    field = re.compile(r"(?m)^(repository:\s*\n(?:[ \t]+.*\n)*?[ \t]+url:[ \t]*)\S+")
    new, n = field.subn(lambda m: m.group(1) + url, text, count=1)
    if n != 1:
        raise ValueError(f"{path}: no repository.url to set")
    path.write_text(new, encoding="utf-8")


def student_requirements(requirements: Path = ROOT / "requirements.txt") -> str:
    """The release's ``requirements.txt``: :data:`STUDENT_REQUIREMENTS` with the course's
    ranges, then the course's own library (editable)."""
    lines, found = [], set()
    for line in Path(requirements).read_text(encoding="utf-8").splitlines():
        name = re.match(r"\s*([A-Za-z0-9_.-]+)", line)
        if name and name.group(1).lower() in STUDENT_REQUIREMENTS:
            lines.append(line.split("#")[0].strip())
            found.add(name.group(1).lower())
    missing = sorted(set(STUDENT_REQUIREMENTS) - found)
    if missing:
        raise ValueError(f"requirements: {requirements} does not pin {missing}")
    return ("# What a student needs: `pip install -r requirements.txt` is the whole set-up.\n"
            + "\n".join(lines) + "\n\n# the course's library and its grader (lmlib, lmgrade)\n-e .\n")


def students_readme(url: str, exercises: list[str], tag: str = "v0.1.0") -> str:
    """The README of the release (``tag``: the release tag the install cells pin)."""
    rows = "\n".join(f"- `exercises/{name}`" for name in exercises)
    first = exercises[0] if exercises else "ex01_measurement_model.ipynb"
    return f"""# Feature-Based Mapping for Mobile Robots: the course

The book, its graded exercises, `lmlib` (the course's reference library) and `lmgrade`
(the grader that checks your exercises). Course repository: <{url}>.

## Set-up

Python 3.10 to 3.13 on Linux or macOS:

```bash
git clone {url}.git course && cd course
python3 -m venv .venv && . .venv/bin/activate
pip install -r requirements.txt        # lmlib and lmgrade (editable), JupyterLab, the book's tools
```

The `.gitignore` keeps what the set-up creates (`.venv/`, `*.egg-info/`, `_build/`) out of
`git status`. Each chapter and exercise notebook also runs on its own (Colab, Binder, a
downloaded `.ipynb`): its first, hidden cell installs `lmlib` from this repository when it is
missing.

## The book

Read it online (the course's GitHub Pages site), or build it: `jupyter-book build .` writes
`_build/html/` (needs Graphviz's `dot`: `sudo apt-get install graphviz`).

## The exercises

{rows}

Open one (`jupyter lab exercises/{first}`), write each function where it says
`# YOUR CODE HERE`, deleting the `raise NotImplementedError(...)` line, and keep your code in
the cells whose first line is `# graded` (only those are graded; a helper you define elsewhere
is not seen by the grader). Save the notebook before you check it.

## How to check

The notebook's last cell runs the grader on the saved notebook and prints your score. From the
shell, the same check:

```bash
python -m lmgrade check exercises/{first}   # exit 0 = every test passes
```

The check runs exactly the tests the grade runs, with the same points. The instructor's grading
adds tests you do not see, so make your functions right, not just the visible tests pass.

## What to hand in

The saved notebook (`.ipynb`) of each exercise, as your instructor says (for instance on
Gradescope or your course's learning platform): not a PDF, not a copy of the code.

- **Keep the exercise id in the file name**: the grader finds the exercise by the `exNN` in the
  name (`{first}`; `{first.split('_')[0]}_mine.ipynb` is fine). A name without it
  (`Untitled.ipynb`, `my_homework.ipynb`) cannot be graded.
- Hand in the notebook you checked, saved after your last change.
- Your code stays in the `# graded` cells; do not delete the check cell.

## Run your own copy of the course

For an instructor publishing this release (or a student who wants the book on their own
site):

1. **Create the repository** on GitHub whose URL is <{url}> (that URL is already in
   `_config.yml` and in every notebook's install cell) and **enable Pages first**:
   Settings > Pages > Source: "GitHub Actions".
2. **Push** this folder to its default branch (`main`). `.github/workflows/book.yml` builds
   the book (`jupyter-book build -W -n --keep-going .`) on every push to `main` and deploys it
   to Pages. If its run says Pages is not enabled, do step 1's setting, then re-run the
   workflow (Actions > book > Re-run all jobs).
3. **Tag the release** the install cells pin: `git tag {tag} && git push origin {tag}` (the tag
   does not deploy; it is what `pip install` in a notebook's first cell fetches).
"""


#: The students' README under a term: after "How to check"'s last sentence.
TERM_NOTE_AT = "not just the visible tests pass.\n"
TERM_NOTE = """
**This term's conventions.** Each exercise notebook opens with a "This term" cell: the sensor's
mount and the units and direction of measurements your functions use this term. They differ
from the book's and from `lmlib`'s, on purpose; the check (which reads `lmgrade/term.json`)
and the grade use this term's.
"""


class Release(NamedTuple):
    """What :func:`write_release` did."""

    path: Path          # the release folder
    updated: bool       # an existing release repository (a folder with .git) was updated
    commit: str         # what git said about the commit ("" when no repository)


def _check_out(out: Path) -> bool:
    """True when ``out`` is an existing release repository; raises when it is unusable."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"out must be a folder (new, empty, or a release repository), got {out}")
    if (out / ".git").exists():
        return True
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"out must be a new or empty folder, or a release repository (a "
                         f"folder with .git), got {out} (not empty, no .git)")
    return False


def _clear(out: Path) -> None:
    """Remove everything in ``out`` but ``.git``: files the course no longer has go too."""
    for entry in out.iterdir():
        if entry.name == ".git":
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def _commit(out: Path, message: str) -> str:
    """Commit everything in the release repository ``out``; returns what happened."""
    git = shutil.which("git")
    if git is None:
        return "git is not installed: the files are written, commit them yourself"

    def run(*args):
        return subprocess.run([git, "-C", str(out), *args], capture_output=True, text=True,
                              timeout=120)

    added = run("add", "-A")
    if added.returncode != 0:
        return f"git add failed: {added.stderr.strip()}; the files are written, commit them yourself"
    if run("diff", "--cached", "--quiet").returncode == 0:
        return "nothing changed since the last release: no commit"
    done = run("commit", "-q", "-m", message)
    if done.returncode != 0:
        return (f"git commit failed: {(done.stderr or done.stdout).strip()}; the files are "
                "written and staged, commit them yourself")
    head = run("rev-parse", "--short", "HEAD").stdout.strip()
    return f"committed {head}: {message}"


def write_release(out, url: str | None = None, root: Path = ROOT, term=None) -> Release:
    """Write the students' release of the course at ``root`` into ``out``.

    Parameters
    ----------
    out : str or Path
        A new or empty folder, or an existing release repository (a folder with ``.git``),
        whose files (all but ``.git``) are replaced and the change committed.
    url : str, optional
        The public repository the release is published as; default ``repository.url``
        of ``_config.yml``.
    term : lmgrade.variants.Term, optional
        This term's variant: ``exercises/`` is written from ``solutions/`` with the term's
        statement, and ``lmgrade/term.json`` ships its parameters (the students' check
        reads it).  Default: the lesson's exercises as they are in ``exercises/``.

    Returns
    -------
    Release
    """
    out = Path(out)
    updated = _check_out(out)
    tool = _setup_cell_tool()
    url = tool.repository_url(root / "_config.yml") if url is None else url
    if not isinstance(url, str) or not re.fullmatch(r"https://\S+", url):
        raise ValueError(f"url must be an https:// URL, got {url!r}")
    url = url.rstrip("/").removesuffix(".git")
    if updated:
        _clear(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in COPY:
        src, dst = root / name, out / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            shutil.copytree(src, dst, ignore=IGNORE)
        elif src.is_file():
            shutil.copy2(src, dst)
    shipped = out / "lmgrade" / "term.json"
    shipped.unlink(missing_ok=True)
    if term is not None and not term.is_lesson:
        from .make_exercises import generate

        for path, text in generate(root / "solutions", out / "exercises", term).items():
            path.write_text(text, encoding="utf-8")
        shipped.write_text(term.to_json(), encoding="utf-8")
    for page in INSTRUCTOR_PAGES:
        for suffix in (".md", ".ipynb"):
            (out / (page + suffix)).unlink(missing_ok=True)
    shutil.copy2(root / "_config.yml", out / "_config.yml")
    _release_config(out / "_config.yml", url)
    _release_toc(out / "_toc.yml")

    tag = tool.release_tag(tool.package_version(root / "pyproject.toml"))
    spec = tool.install_spec(url, tag)
    for path in sorted((out / "book").rglob("*.md")):
        path.write_text(strip_solution_pointers(path.read_text(encoding="utf-8")), encoding="utf-8")
    for path in sorted((out / "book").glob("*.ipynb")) + sorted((out / "exercises").glob("*.ipynb")):
        _release_notebook(path, spec, tool)
    exercises = sorted(p.name for p in (out / "exercises").glob("ex*.ipynb"))
    readme = students_readme(url, exercises, tag)
    if term is not None and not term.is_lesson:
        readme = (readme.replace(TERM_NOTE_AT, TERM_NOTE_AT + TERM_NOTE, 1)
                  if TERM_NOTE_AT in readme else readme + TERM_NOTE)
    (out / "README.md").write_text(readme, encoding="utf-8")
    (out / "requirements.txt").write_text(student_requirements(root / "requirements.txt"),
                                          encoding="utf-8")
    (out / ".gitignore").write_text(GITIGNORE, encoding="utf-8")
    commit = _commit(out, f"Release {tag} of the course") if updated else ""
    return Release(out, updated, commit)


def main(args) -> int:
    """The ``release`` subcommand (``args.out``, ``args.url``)."""
    try:
        from .variants import active_term

        done = write_release(args.out, args.url, term=active_term())
    except ValueError as exc:
        print(f"release: {exc}", file=sys.stderr)
        return 2
    path = done.path
    left = [str(p.relative_to(path)) for p in path.rglob("*")
            if ".git" not in p.relative_to(path).parts and p.is_file()
            and p.suffix in {".md", ".ipynb"} and solution_pointers(p.read_text("utf-8"))]
    if left:
        print(f"release: pointers to solutions/ left in {left}", file=sys.stderr)
        return 1
    how = "updated the release repository" if done.updated else "wrote the students' release to"
    print(f"{how} {path} (repository {args.url or 'from _config.yml'})")
    if done.commit:
        print(f"release: {done.commit}")
    return 0


# --- the lecturer's guide ---------------------------------------------------------------

GUIDE_START, GUIDE_END = "<!-- exercise-table:start -->", "<!-- exercise-table:end -->"


def exercise_chapters(book: Path = ROOT / "book") -> dict:
    """``{exercise id: chapter file stem}``: the chapter whose text opens ``exercises/exNN_...``."""
    out = {}
    for path in sorted(Path(book).glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        text = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
        for ex_id in sorted(set(re.findall(r"exercises/(ex\d\d)_", text))):
            out.setdefault(ex_id, path.stem)
    return out


def guide_table(exercises=None, book: Path = ROOT / "book") -> str:
    """The lecturer's guide's table of exercises, from the grader's registry.

    ``book/lecturers_guide.md`` holds this table between the two ``exercise-table``
    comments; ``tests/test_release.py`` fails when they differ, and
    ``python -m lmgrade.release`` prints the current one to paste.
    """
    if exercises is None:
        from .exercises import EXERCISES as exercises
    chapters = exercise_chapters(book)
    rows = ["| exercise | chapter | what it assesses (functions graded) | tests | points |",
            "|---|---|---|--:|--:|"]
    total = 0.0
    for ex_id, ex in sorted(exercises.items()):
        chapter = f"{{doc}}`{chapters[ex_id]}`" if ex_id in chapters else "-"
        funcs = ", ".join(f"`{f}`" for f in ex.functions)
        points = ex.max_score
        total += points
        rows.append(f"| `{ex_id}` | {chapter} | {ex.title}: {funcs} | {len(ex.tests)} "
                    f"| {points:g} |")
    rows.append(f"| **total** | | | {sum(len(e.tests) for e in exercises.values())} | **{total:g}** |")
    return "\n".join(rows)


if __name__ == "__main__":  # print the guide's table, to paste into book/lecturers_guide.md
    print(guide_table())
