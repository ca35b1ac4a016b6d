"""Every chapter, solution and exercise notebook runs alone, with lmlib installed from a wheel.

This is what a reader on Colab or Binder, or one who downloaded a single ``.ipynb``,
gets: no repository around the notebook, no editable install, only the package. The
module builds a wheel of lmlib (``pip wheel . --no-deps`` on a copy of the package's
sources), makes a fresh virtual environment in a temporary folder and installs the wheel
into it. The other dependencies (numpy, Jupyter, ...) are the outer environment's,
hard-linked into the new site-packages (no download, no copy) without lmlib's
editable finder, so ``import lmlib`` can only find the wheel's copy (checked).

Each notebook is then copied alone into an empty folder and executed there by a kernel
of that environment. Chapters and solutions run under nbval (``pytest --nbval``, with
tests/nbval_sanitize.cfg): no cell may fail and every fresh output must equal the stored
one. This run is the suite's only nbval execution of book/ and solutions/ (pyproject's
``testpaths`` leave them out): one execution proves both that a notebook's stored outputs
are what the code gives now and that it needs nothing of the repository, where the suite
used to execute every chapter twice. ``pytest book/X.ipynb`` still runs nbval in the
repository, as before. Exercise notebooks are the students' stubs, whose graded cells
raise NotImplementedError, so they run with errors allowed and only errors from the
environment fail them (ModuleNotFoundError, ImportError, FileNotFoundError, anywhere in
their outputs).

The fast tests at the end check ``tools/add_setup_cell.py``, which writes the hidden
first cell that installs the course package where ``lmlib`` is missing.

Runtime: building the wheel and the environment takes about 10-20 s; the notebooks take
about what executing them in the book build takes (each is run once, plus a kernel start),
two at a time.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import nbformat
import pytest
from _envs import link_site_packages, outside_tmp_folder

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import add_setup_cell  # noqa: E402

sys.path.pop(0)

CHAPTERS = sorted((ROOT / "book").glob("*.ipynb"))
SOLUTIONS = sorted((ROOT / "solutions").glob("ex*.ipynb"))
EXERCISES = sorted((ROOT / "exercises").glob("ex*.ipynb"))
ENVIRONMENT_ERRORS = ("ModuleNotFoundError", "ImportError", "FileNotFoundError")
KERNEL = "lmlib-standalone"

# Runs inside the fresh environment: execute one notebook in its own (empty) folder.
DRIVER = textwrap.dedent('''
    import json, pathlib, sys
    import nbformat
    from nbclient import NotebookClient
    path, allow_errors = sys.argv[1], sys.argv[2] == "1"
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="{kernel}", allow_errors=allow_errors,
                            resources={{"metadata": {{"path": str(pathlib.Path(path).parent)}}}})
    error = None
    try:
        client.execute()
    except Exception as exc:
        error = f"{{type(exc).__name__}}: {{exc}}"
    nbformat.write(nb, path)
    print(json.dumps({{"error": error}}))
''').format(kernel=KERNEL)


def _run(cmd, **kw):
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise AssertionError(f"{cmd[:4]} failed ({proc.returncode}):\n"
                             f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def standalone():
    """A fresh venv with lmlib from a wheel; yields ``(python, env, folder)`` to run things in it.

    The folder is not under /tmp: the grader's bubblewrap sandbox mounts a private /tmp,
    which would hide an environment that lives there. It is world-readable (0755) like a
    normal installation, which the grader's unprivileged-uid mode needs.
    """
    tmp = outside_tmp_folder("lmlib-standalone-")
    try:
        yield _make_environment(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _make_environment(tmp: Path):
    src = tmp / "src"  # a copy, so that building leaves no build/ folder in the repository
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    for package in ("lmlib", "lmgrade"):      # one distribution: the library and its grader
        shutil.copytree(ROOT / package, src / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    wheels = tmp / "wheels"
    # Build isolation fetches the setuptools pyproject.toml asks for (from the registry or
    # pip's cache), as any user's `pip wheel .` would.
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", str(src), "-w", str(wheels)],
         timeout=600)
    (wheel,) = wheels.glob("lmlib-*.whl")

    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], timeout=300)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet", "--no-deps",
          "--no-index", str(wheel)], timeout=300)
    site = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout
    link_site_packages(Path(sysconfig.get_path("purelib")), Path(site.strip()))

    kernel_dir = venv / "share" / "jupyter" / "kernels" / KERNEL
    kernel_dir.mkdir(parents=True)
    (kernel_dir / "kernel.json").write_text(json.dumps({
        "argv": [str(python), "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "lmlib from a wheel", "language": "python"}))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(JUPYTER_PATH=str(venv / "share" / "jupyter"), MPLBACKEND="Agg", PYTHONHASHSEED="0",
               PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    return python, env, tmp


def test_the_environment_has_lmlib_from_the_wheel_only(standalone):
    python, env, tmp = standalone
    out = _run([str(python), "-c", "import json, lmlib, lmlib.labs, lmlib.data, sys; "
                "print(lmlib.__file__); print(lmlib.labs.LABS[0].source.is_file()); "
                "print(json.dumps(sys.path))"],
               env=env, cwd=tmp).stdout.splitlines()
    assert out[0].startswith(str(tmp / "venv")), out
    assert out[1] == "True", "the lab sources are not in the wheel"
    assert not [p for p in json.loads(out[2]) if p == str(ROOT) or p.startswith(str(ROOT / "lmlib"))
                or (p and Path(p).resolve() == ROOT)], out[2]


def _execute_alone(standalone, notebook: Path, allow_errors: bool):
    python, env, tmp = standalone
    folder = tmp / "alone" / notebook.parent.name / notebook.stem  # a solution and its exercise
    folder.mkdir(parents=True)
    copy = folder / notebook.name
    shutil.copy(notebook, copy)
    driver = tmp / "driver.py"
    driver.write_text(DRIVER)
    proc = _run([str(python), str(driver), str(copy), "1" if allow_errors else "0"],
                env=env, cwd=folder, timeout=1800)
    return json.loads(proc.stdout.strip().splitlines()[-1])["error"], nbformat.read(copy, as_version=4)


# nbval as the repository's pyproject.toml runs it, minus xdist and the cache: the kernel
# is the fresh environment's own interpreter (--nbval-current-env), its folder the copy's.
NBVAL_INI = "[pytest]\naddopts =\n"


def _nbval_alone(standalone, notebooks: list[Path], lane: str = "lane"):
    """Run each of ``notebooks`` alone under nbval in the wheel's environment.

    Each is copied into an empty folder of its own and run by a kernel of its own (nbval
    starts one per notebook, in the notebook's folder); only the pytest process that drives
    them is shared, which saves its start-up per notebook. Returns ``{notebook: (error or
    None, report)}``, the report being nbval's text for that notebook's failed cells.
    """
    import xml.etree.ElementTree as ET

    python, env, tmp = standalone
    copies = {}
    for notebook in notebooks:
        folder = tmp / "alone" / notebook.parent.name / notebook.stem  # a solution, its exercise
        folder.mkdir(parents=True)
        copies[notebook] = folder / notebook.name
        shutil.copy(notebook, copies[notebook])
    ini = tmp / "nbval.ini"
    ini.write_text(NBVAL_INI)
    report = tmp / f"{lane}.xml"
    # The kernel gets the backend a Jupyter kernel picks itself (inline), as under the
    # repository's nbval, so that the stored figure outputs compare alike.
    env = {k: v for k, v in env.items() if k != "MPLBACKEND"}
    proc = subprocess.run(
        [str(python), "-m", "pytest", "-c", str(ini), "--rootdir", str(tmp / "alone"),
         "-p", "no:cacheprovider", "-q", "--nbval", "--nbval-current-env",
         "--nbval-cell-timeout", "1200", "--junitxml", str(report),
         "--nbval-sanitize-with", str(ROOT / "tests" / "nbval_sanitize.cfg"),
         *map(str, copies.values())],
        capture_output=True, text=True, env=env, cwd=tmp / "alone", timeout=3600)
    tail = proc.stdout[-3000:] + proc.stderr[-2000:]
    if not report.is_file():
        return {nb: (f"nbval alone exited {proc.returncode} without a report:\n{tail}", tail)
                for nb in notebooks}
    # junit names a cell's class after its path: alone/<folder>/<stem>/<name> -> dots
    cases: dict[str, list] = {}
    for case in ET.parse(report).iter("testcase"):
        cases.setdefault(case.get("classname", ""), []).append(case)
    results = {}
    for notebook in notebooks:
        key = f"{notebook.parent.name}.{notebook.stem}.{notebook.name}"
        mine = [c for name, found in cases.items() if name.endswith(key) for c in found]
        bad = [f"{c.get('name')}: " + " ".join(f"{e.get('message', '')}\n{e.text or ''}"
                                              for e in c if e.tag in ("failure", "error"))
               for c in mine if any(e.tag in ("failure", "error") for e in c)]
        text = "\n".join(bad)[-6000:]
        if not mine:
            results[notebook] = (f"nbval ran no cell of {notebook.name}:\n{tail}", tail)
        elif bad:
            results[notebook] = (f"nbval alone: {len(bad)} of {len(mine)} cells failed:\n{text}",
                                 text)
        else:
            results[notebook] = (None, "")
    return results


def _environment_errors(nb) -> list[str]:
    found = []
    for k, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            text = json.dumps(out)
            hits = [e for e in ENVIRONMENT_ERRORS if e in text]
            if hits:
                found.append(f"cell {k}: {', '.join(hits)}: {text[:400]}")
    return found


# Each notebook runs in its own kernel, so two run at once (the machine has 2 cores): the
# wall time halves and nothing is shared between them (separate folders, kernels, processes).
PARALLEL = 2


@pytest.fixture(scope="module")
def alone(standalone):
    """Every chapter and solution (nbval) and exercise (its stubs raise) run alone, once."""
    from concurrent.futures import ThreadPoolExecutor

    # The nbval notebooks in PARALLEL lanes of about equal size, one pytest process each;
    # then the exercises, one driver each.
    lanes = [[] for _ in range(PARALLEL)]
    for nb in sorted(CHAPTERS + SOLUTIONS, key=lambda p: -p.stat().st_size):
        min(lanes, key=lambda lane: sum(p.stat().st_size for p in lane)).append(nb)
    jobs = [("nbval", lane) for lane in lanes] + [("alone", nb) for nb in EXERCISES]

    def run(job):
        kind, what = job
        try:
            if kind == "nbval":
                return _nbval_alone(standalone, what, lane=f"lane{lanes.index(what)}")
            return {what: _execute_alone(standalone, what, True)}
        except Exception as exc:  # noqa: BLE001 - reported by those notebooks' own tests
            return {nb: exc for nb in (what if kind == "nbval" else [what])}

    results = {}
    with ThreadPoolExecutor(max_workers=PARALLEL) as pool:
        for found in pool.map(run, jobs):
            results.update(found)
    return results


def _result(alone, notebook):
    result = alone[notebook]
    if isinstance(result, Exception):
        raise result
    return result


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("notebook", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_chapter_runs_alone_and_gives_its_stored_outputs(alone, notebook):
    error, _ = _result(alone, notebook)
    assert error is None, f"{notebook.name} alone: {error}"


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("notebook", SOLUTIONS, ids=[p.stem for p in SOLUTIONS])
def test_solution_runs_alone_and_gives_its_stored_outputs(alone, notebook):
    error, _ = _result(alone, notebook)
    assert error is None, f"{notebook.name} alone: {error}"


def test_nbval_alone_fails_a_changed_output_and_a_file_of_the_repository(standalone):
    """The nbval run above is not blind: a stored output that a fresh run does not give,
    and a cell that reads a file beside the notebook in the repository, both fail it."""
    nb = nbformat.v4.new_notebook(metadata={"kernelspec": {
        "name": "python3", "display_name": "Python 3", "language": "python"}})
    cell = nbformat.v4.new_code_cell("print(6 * 7)", execution_count=1)
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="41\n")]
    nb.cells = [cell, nbformat.v4.new_code_cell(
        # book/../_toc.yml exists in the repository, not beside a notebook alone
        "import pathlib; pathlib.Path('../_toc.yml').read_text()[:0]")]
    path = standalone[2] / "probe" / "probe_nbval.ipynb"
    path.parent.mkdir()
    nbformat.write(nb, path)
    error, out = _nbval_alone(standalone, [path], lane="probe")[path]
    assert error is not None and "41" in out and "42" in out, out
    assert "FileNotFoundError" in out and "2 of 2 cells failed" in error, error


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("notebook", EXERCISES, ids=[p.stem for p in EXERCISES])
def test_exercise_runs_alone(alone, notebook):
    error, nb = _result(alone, notebook)
    assert error is None, f"{notebook.name} alone: {error}"
    assert not _environment_errors(nb), _environment_errors(nb)
    check = [c for c in nb.cells if c.cell_type == "code" and "lmgrade import check" in c.source]
    assert check and check[-1].outputs, "the check cell ran and printed the score"


def test_the_environment_errors_are_detected():
    """The scan above is not blind: a notebook whose cell failed an import is caught."""
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("import no_such_module")
    cell.outputs = [nbformat.v4.new_output("error", ename="ModuleNotFoundError",
                                           evalue="No module named 'no_such_module'", traceback=[])]
    nb.cells.append(cell)
    assert _environment_errors(nb)


# --- tools/add_setup_cell.py ------------------------------------------------------------

def _notebook():
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# A chapter"), nbformat.v4.new_code_cell("x = 1")]
    return nb


def test_setup_cell_is_first_hidden_and_idempotent():
    nb = _notebook()
    assert add_setup_cell.apply(nb)
    first = nb.cells[0]
    assert first.cell_type == "code" and "remove-cell" in first.metadata["tags"]
    assert add_setup_cell.is_current(nb)
    before = nbformat.writes(nb)
    assert not add_setup_cell.apply(nb)
    assert nbformat.writes(nb) == before and len(nb.cells) == 3


def test_setup_cell_is_rewritten_when_the_release_changes():
    nb = _notebook()
    add_setup_cell.apply(nb, "lmlib @ git+https://example.invalid/a/b@v0.0.1")
    assert not add_setup_cell.is_current(nb)
    assert add_setup_cell.apply(nb)
    assert add_setup_cell.is_current(nb) and len(nb.cells) == 3


def test_setup_cell_installs_from_the_configured_repository_at_the_release():
    url = add_setup_cell.repository_url()
    tag = add_setup_cell.release_tag()
    version = add_setup_cell.package_version()
    assert tag == f"v{version}"
    assert add_setup_cell.install_spec() == f"lmlib[symbolic] @ git+{url}@{tag}"
    assert add_setup_cell.install_spec() in add_setup_cell.setup_source()


def test_setup_cell_does_nothing_where_lmlib_imports(capsys, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "check_call", lambda *a, **k: calls.append(a))
    exec(add_setup_cell.setup_source(), {})
    assert calls == [] and capsys.readouterr() == ("", "")


def test_setup_cell_pip_installs_the_release_where_lmlib_is_missing(monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "check_call", lambda cmd, **k: calls.append(cmd))
    monkeypatch.setitem(sys.modules, "lmlib", None)  # makes `import lmlib` raise ImportError
    exec(add_setup_cell.setup_source(), {})
    assert calls == [[sys.executable, "-m", "pip", "install", "--quiet", add_setup_cell.install_spec()]]


def test_the_tool_rejects_a_path_that_is_not_a_notebook(tmp_path):
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(ValueError, match="paths"):
        add_setup_cell.notebooks([tmp_path / "a.txt"])


def test_every_notebook_has_the_current_setup_cell():
    """Once the cells are applied (at integration), none may be missing or stale."""
    nbs = CHAPTERS + sorted((ROOT / "solutions").glob("ex*.ipynb")) + EXERCISES
    have = {p: add_setup_cell.find_setup_cells(nbformat.read(p, as_version=4)) for p in nbs}
    if not any(have.values()):
        pytest.skip("no notebook has the set-up cell yet: run "
                    "`python tools/add_setup_cell.py book solutions` and make_exercises")
    stale = [p.name for p in nbs if not add_setup_cell.is_current(nbformat.read(p, as_version=4))]
    assert not stale, f"run `python tools/add_setup_cell.py book solutions`: {stale}"
