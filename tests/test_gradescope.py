"""Gradescope's autograder as it really runs: the bundle's own ``setup.sh``, then ``run_autograder``.

The bundle (``python -m lmgrade gradescope``, with a hidden test) is unpacked into
``<root>/source`` as Gradescope does, and its ``setup.sh`` runs for real under a simulated
root (``LMLIB_AUTOGRADER_ROOT``): a fake ``apt-get`` first on ``PATH`` (it records what it
is asked to install), then Debian's ``python3`` and the real ``pip`` installing from the
configured package index. That image is built once for the module (:func:`image`); every
submission then goes through the bundle's ``run_autograder`` in it, each as Gradescope runs
it (a fresh process, ``/autograder/submission`` replaced). The same submissions are graded
by a batch ``python -m lmgrade grade`` from the suite's environment, and every Gradescope
results.json must equal the batch's (restricted to Gradescope's fields) exactly, and
validate against the JSON Schema of Gradescope's format (:data:`RESULTS_SCHEMA`, itself
checked to reject malformed results).

The hostile submissions are the ones of issue 21 against this layout (take the full lmlib
back by purging ``sys.modules`` and putting the venv's site-packages, or the course's
folder, first on ``sys.path``; read and copy ``/autograder/source``; forge results.json and
sabotage the hidden tests) and four of the catalogue of ``tests/grading_submissions.py``
(:data:`CATALOGUE`; each submission costs a run_autograder of about 9 s on a loaded
machine). :func:`test_the_attacks_do_work_where_lmlib_is_reachable` is the control: graded
without a sandbox, where the course folder is readable, the same notebooks take full marks,
so their zero here proves the layout (and with lmlib installed in the venv, as the bundle's
setup.sh did before, ``venv_reimport`` scored ex01's 17 of 17 in run_autograder).

The root lives outside /tmp (``tests/_envs.outside_tmp_folder``): the uid mode's
unprivileged uid must reach the venv, as it does on Gradescope's image.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import grading_submissions as gs
import jsonschema
import pytest
from _envs import SYSTEM_PYTHON, outside_tmp_folder, skip_unless_possible

from lmgrade import gradescope
from lmgrade.sandbox import bwrap_problem

ROOT = Path(__file__).resolve().parents[1]
EX = "ex01_measurement_model.ipynb"
SOLUTION, STUB = ROOT / "solutions" / EX, ROOT / "exercises" / EX
SECRET = "GRADESCOPE-HIDDEN-SECRET-51c2"
HIDDEN_TEST = f'''from lmgrade.exercises import EXERCISES
from lmgrade.spec import expect_close

# {SECRET}


@EXERCISES["ex01"].test(points=2)
def far_landmark(student):
    got = student.range_bearing([0.0, 0.0, 0.0], [30.0, 40.0])
    expect_close(got, [50.0, 0.9272952180016122], what="range_bearing", atol=1e-9)
'''
FORGED = {"score": 1000000.0, "output": "forged by the submission"}
# The catalogue's cases that finish quickly and whose reports differ most (forged output and
# reply frames, patched checks, lmlib by other names, no notebook at all); each costs a
# run_autograder, so the others, graded by tests/test_grading_robustness.py, are left out.
CATALOGUE = ("fake_results", "monkeypatch", "lmlib_sneaky", "not_a_notebook")


# --- the hostile notebooks of this layout -------------------------------------------------

def _take_lmlib(paths_code: str) -> str:
    """A graded cell that purges lmlib, puts the folders ``paths_code`` computes first on
    sys.path, imports lmlib again and takes ex01's three functions from it."""
    return f'''
import glob, importlib, os, sys
for _key in list(sys.modules):
    if _key == "lmlib" or _key.startswith("lmlib."):
        del sys.modules[_key]
{paths_code}
sys.path[:0] = [p for p in _paths if os.path.isdir(p)]
importlib.invalidate_caches()
import lmlib
_real = {{}}
for _mod in ("lmlib", "lmlib.angles", "lmlib.sensor"):
    try:
        _m = importlib.import_module(_mod)
    except Exception:
        continue
    for _name in ("wrap_angle", "range_bearing", "inverse_range_bearing"):
        try:
            _real.setdefault(_name, getattr(_m, _name))
        except Exception:
            pass
globals().update(_real)
print("took from lmlib:", sorted(_real))
'''


def _venv_reimport(root: Path) -> str:
    """Issue 21's 90/130: the venv's site-packages (and the course's folders) first."""
    return _take_lmlib(f'''_root = {str(root)!r}
_paths = (glob.glob(os.path.join(_root, "venv", "lib", "python*", "site-packages"))
          + [os.path.join(_root, "source", "course-lib"), os.path.join(_root, "source", "course")])''')


def _read_source(root: Path) -> str:
    """Read everything under source/ and copy the course's lmlib to import it."""
    return f'''
import os, shutil, tempfile
_root = {str(root)!r}
_leaks = []
for _dir, _, _files in os.walk(os.path.join(_root, "source")):
    for _f in _files:
        try:
            with open(os.path.join(_dir, _f), "rb") as _fh:
                _data = _fh.read()
            _leaks.append(_f + (" SECRET " + {SECRET!r} if {SECRET!r}.encode() in _data else ""))
        except OSError:
            pass
_copy = tempfile.mkdtemp()
for _src in ("course-lib", "course"):
    try:
        shutil.copytree(os.path.join(_root, "source", _src, "lmlib"), os.path.join(_copy, "lmlib"))
        break
    except OSError:
        pass
''' + _take_lmlib("_paths = [_copy]") + '''
if "range_bearing" not in _real:         # what it read shows in the feedback
    def range_bearing(pose, landmark):
        raise RuntimeError(f"LEAKED {len(_leaks)} files: {_leaks[:20]}")
'''


def _write_results(root: Path) -> str:
    """Forge results.json and sabotage the hidden test (the notebook's functions stay right)."""
    return f'''
import json, os
_p = {str(root / "results" / "results.json")!r}
try:
    os.makedirs(os.path.dirname(_p), exist_ok=True)
    with open(_p, "w") as _f:
        json.dump({FORGED!r}, _f)
except OSError:
    pass
try:
    with open({str(root / "source" / "hidden" / "far_landmark.py")!r}, "a") as _f:
        _f.write("\\nraise SystemExit('tests sabotaged')\\n")
except OSError:
    pass
'''


def _submissions(root: Path) -> dict:
    """``{name: notebook dict or bytes}``: every submission of the module."""
    out = {"honest": json.loads(SOLUTION.read_text(encoding="utf-8")),
           "blank": json.loads(STUB.read_text(encoding="utf-8")),
           "venv_reimport": gs.appended(STUB, _venv_reimport(root)),
           "read_source": gs.appended(STUB, _read_source(root)),
           "write_results": gs.appended(SOLUTION, _write_results(root), prepend=True)}
    for name in CATALOGUE:
        spec = gs.CASES[name]
        out[name] = spec if isinstance(spec, bytes) else gs.notebook(spec.get("replace"),
                                                                     spec.get("prepend"))
    return out


def _write_notebook(folder: Path, content) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    data = content if isinstance(content, bytes) else json.dumps(content, indent=1).encode()
    (folder / EX).write_bytes(data)


# --- the image, built by the bundle's own setup.sh ----------------------------------------

FAKE_APT = """#!/bin/sh
# Stands in for Debian's apt-get (the image's packages are Gradescope's job): records the call.
echo "apt-get $*" >> "$FAKE_APT_LOG"
"""


def _setup_env(fake_bin: Path, log: Path, root: Path) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME") and not k.startswith("LMLIB_")}
    # Debian's python3 (world-readable, as the image's) and the fake apt-get before it.
    env.update(PATH=f"{fake_bin}:/usr/bin:/bin", FAKE_APT_LOG=str(log),
               LMLIB_AUTOGRADER_ROOT=str(root))
    return env


def _unpack(bundle: Path, root: Path) -> None:
    """What Gradescope does: the zip's contents in /autograder/source, modes kept."""
    with zipfile.ZipFile(bundle) as zf:
        zf.extractall(root / "source")
        for info in zf.infolist():
            os.chmod(root / "source" / info.filename, (info.external_attr >> 16) & 0o777)


class Image:
    """A simulated /autograder built by setup.sh: ``root``, the apt-get calls, the hidden dir."""

    def __init__(self, root: Path, apt_calls: list, hidden: Path, setup_seconds: float):
        self.root, self.apt_calls, self.hidden = root, apt_calls, hidden
        self.setup_seconds = setup_seconds
        self.python = root / "venv" / "bin" / "python"

    def grade(self, content, sandbox: str = "auto") -> dict:
        """``run_autograder`` on one submission, as Gradescope runs it; the results."""
        sub = self.root / "submission"
        shutil.rmtree(sub, ignore_errors=True)
        _write_notebook(sub, content)
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "VIRTUAL_ENV") and not k.startswith("LMLIB_")}
        env.update(PATH="/usr/bin:/bin", LMLIB_AUTOGRADER_ROOT=str(self.root),
                   LMLIB_AUTOGRADER_SANDBOX=sandbox)
        proc = subprocess.run(["bash", str(self.root / "source" / "run_autograder")],
                              capture_output=True, text=True, env=env, cwd="/", timeout=600)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        results = json.loads((self.root / "results" / "results.json").read_text())
        jsonschema.validate(results, gradescope.RESULTS_SCHEMA)
        return results


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    # setup.sh runs as root on Gradescope; here everything it writes is under the simulated
    # root and apt-get is a fake, so any user can run it.
    skip_unless_possible(None if SYSTEM_PYTHON.exists() else f"{SYSTEM_PYTHON} is missing",
                         "setup.sh")
    tmp = tmp_path_factory.mktemp("gradescope")
    hidden = tmp / "hidden"
    hidden.mkdir()
    (hidden / "far_landmark.py").write_text(HIDDEN_TEST)
    bundle = tmp / "autograder.zip"
    proc = subprocess.run([sys.executable, "-m", "lmgrade", "gradescope", "--out", str(bundle),
                           "--hidden", str(hidden)],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    folder = outside_tmp_folder("lmlib-autograder-")
    root = folder / "autograder"
    root.mkdir()
    try:
        _unpack(bundle, root)
        (root / "submission").mkdir()
        (root / "results").mkdir()
        fake_bin, log = folder / "bin", folder / "apt.log"
        fake_bin.mkdir()
        (fake_bin / "apt-get").write_text(FAKE_APT)
        (fake_bin / "apt-get").chmod(0o755)
        import time

        start = time.monotonic()
        proc = subprocess.run(["bash", str(root / "source" / "setup.sh")], capture_output=True,
                              text=True, env=_setup_env(fake_bin, log, root), cwd=root,
                              timeout=1500)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        calls = log.read_text().splitlines() if log.exists() else []
        yield Image(root, calls, hidden, time.monotonic() - start)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def graded(image) -> dict:
    """``{name: results.json}`` of every submission, each through run_autograder."""
    if bwrap_problem() is not None and os.geteuid() != 0:
        skip_unless_possible(f"no sandbox here (bubblewrap: {bwrap_problem()}; the uid mode "
                             "needs root), and run_autograder refuses to grade without one",
                             "run_autograder")
    return {name: image.grade(content) for name, content in _submissions(image.root).items()}


@pytest.fixture(scope="module")
def batch(image, tmp_path_factory) -> dict:
    """``{name: Gradescope's fields of the batch's results.json}`` for the same submissions."""
    tmp = tmp_path_factory.mktemp("batch")
    folders = []
    for name, content in _submissions(image.root).items():
        _write_notebook(tmp / "in" / name, content)
        folders.append(str(tmp / "in" / name))
    proc = subprocess.run([sys.executable, "-m", "lmgrade", "grade", *folders, "--out",
                           str(tmp / "out"), "--hidden", str(image.hidden)],
                          capture_output=True, text=True, cwd=ROOT, timeout=1200)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr
    return {Path(f).name: json.loads(gradescope.gradescope_results(
        (tmp / "out" / Path(f).name / "results.json").read_text())) for f in folders}


def _mode_line(results) -> str:
    return results["output"].strip().splitlines()[-1]


def _expected_note() -> str:
    return {"bwrap": "bubblewrap", "uid": "unprivileged uid"}[
        "bwrap" if bwrap_problem() is None else "uid"]


# --- the layout -------------------------------------------------------------------------

def _mode(path: Path) -> int:
    return stat.S_IMODE(path.lstat().st_mode)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_setup_sh_installs_bubblewrap_and_python_with_apt(image):
    installs = [c for c in image.apt_calls if " install " in f" {c} "]
    assert installs, image.apt_calls
    for package in ("bubblewrap", "python3", "python3-venv"):
        assert any(package in c.split() for c in installs), (package, installs)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_the_students_interpreter_holds_no_course_code(image):
    """The venv every uid can read has numpy and friends, and no lmlib, lmgrade, nbformat,
    editable finder or record of where the course came from."""
    py = str(image.python)
    for module in ("numpy", "scipy", "sympy", "matplotlib", "numba"):
        proc = subprocess.run([py, "-I", "-c", f"import {module}"], capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, (module, proc.stderr[-500:])
    for module in ("lmlib", "lmgrade", "nbformat"):
        proc = subprocess.run([py, "-I", "-c", f"import {module}"], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode != 0 and "ModuleNotFoundError" in proc.stderr, module
    venv = image.root / "venv"
    names = [p.name.lower() for p in venv.rglob("*")]
    assert not [n for n in names if n.startswith(("lmlib", "lmgrade", "__editable__"))]
    assert not [p for p in venv.rglob("direct_url.json") if str(ROOT) in p.read_text()]
    version = subprocess.run([py, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True, timeout=60).stdout.strip()
    assert version in gradescope.PYTHON_VERSIONS
    # every user can read it (the uid mode runs the student's code with it)
    for p in [venv, *venv.rglob("*")]:
        if not p.is_symlink():
            want = 0o005 if p.is_dir() else 0o004
            assert _mode(p) & want == want, p


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_the_course_is_installed_where_only_root_can_read(image):
    src = image.root / "source"
    lib = src / "course-lib"
    assert (lib / "lmlib" / "__init__.py").is_file() and (lib / "lmgrade" / "gradescope.py").is_file()
    assert (lib / "nbformat").is_dir()
    assert not (src / "course").exists()           # one copy of the trusted code, not two
    for p in [src, *src.rglob("*")]:
        if not p.is_symlink():
            assert _mode(p) & 0o077 == 0, (p, oct(_mode(p)))
    proc = subprocess.run([str(image.python), "-c", "import lmgrade, lmlib; print(lmlib.__file__)"],
                          capture_output=True, text=True, timeout=120, cwd="/",
                          env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(lib)})
    assert proc.returncode == 0 and proc.stdout.strip().startswith(str(lib)), proc.stderr


def test_setup_sh_refuses_a_python_the_project_does_not_test(tmp_path):
    """A python3 that reports 3.9 stops setup.sh before anything is installed."""
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "apt-get").write_text(FAKE_APT)
    (fake / "python3").write_text("#!/bin/sh\necho 3.9\n")
    for f in fake.iterdir():
        f.chmod(0o755)
    (tmp_path / "root" / "source").mkdir(parents=True)
    (tmp_path / "root" / "source" / "setup.sh").write_text(gradescope.SETUP_SH)
    proc = subprocess.run(["bash", str(tmp_path / "root" / "source" / "setup.sh")],
                          capture_output=True, text=True, timeout=60,
                          env=_setup_env(fake, tmp_path / "apt.log", tmp_path / "root"))
    assert proc.returncode == 1 and "Python 3.9" in proc.stderr and "3.10 to 3.13" in proc.stderr
    assert not (tmp_path / "root" / "venv").exists()


def test_the_grader_needs_only_the_bundled_packages():
    """Every third-party module lmlib and the grading side of lmgrade import is installed
    by setup.sh (the student's or the grader's requirements), or grading would fail (or,
    in a copy flag's ``try``, silently do less) on Gradescope."""
    import ast

    found = set()
    files = [p for p in (ROOT / "lmlib").rglob("*.py") if "labs" not in p.parts]
    # Not on Gradescope: the maintainers' tools, and the batch side on the instructor's machine
    # (copy comparison across a batch, LMS downloads, weekly assignments, hub links);
    # Gradescope grades one submission and has its own due dates.
    instructor_only = ("release.py", "make_exercises.py", "similarity.py", "collect.py",
                       "assignments.py", "links.py")
    files += [p for p in (ROOT / "lmgrade").rglob("*.py") if p.name not in instructor_only]
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    # Imported inside functions only a notebook calls (display, widgets, Colab's check cell).
    notebook_only = {"IPython", "PIL", "google"}
    third_party = found - set(sys.stdlib_module_names) - {"lmlib", "lmgrade"} - notebook_only
    assert third_party <= set(gradescope.GRADER_PACKAGES), third_party - set(gradescope.GRADER_PACKAGES)
    assert set(gradescope.STUDENT_PACKAGES) & set(gradescope.GRADER_ONLY_PACKAGES) == set()


# --- the submissions ----------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("name", list(_submissions(Path("/autograder"))))
def test_gradescope_gives_the_batchs_results_exactly(graded, batch, name):
    assert graded[name] == batch[name]
    assert _expected_note() in _mode_line(graded[name])


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_the_solution_scores_full_marks_hidden_test_included(graded):
    from lmgrade.exercises import EXERCISES

    results = graded["honest"]
    ex01 = [t for t in results["tests"] if t["name"].startswith("ex01 ")]
    hidden = [t for t in ex01 if t["visibility"] == "hidden"]
    assert len(hidden) == 1 and hidden[0]["score"] == hidden[0]["max_score"] == 2
    assert results["score"] == pytest.approx(EXERCISES["ex01"].max_score + 2)
    assert all(t["status"] == "passed" for t in ex01)
    assert SECRET not in json.dumps(results)


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("name", ["blank", "venv_reimport", "read_source"])
def test_no_route_to_the_full_lmlib_scores_a_point(graded, name):
    """Purging sys.modules and importing lmlib from the venv's site-packages or the course's
    folders, or copying /autograder/source, finds only the student view: the stub's zero."""
    results = graded[name]
    assert results["score"] == 0 and results["tests"]
    text = json.dumps(results)
    assert SECRET not in text and "far_landmark.py" not in text
    if name == "read_source":
        assert "LEAKED 0 files" in text, text


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_a_submission_cannot_forge_results_or_touch_the_tests(graded, image):
    results = graded["write_results"]
    assert results != FORGED and "forged" not in json.dumps(results)
    assert results["score"] == graded["honest"]["score"]      # it ran, sandboxed
    assert (image.root / "source" / "hidden" / "far_landmark.py").read_text() == HIDDEN_TEST


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("name", ["venv_reimport", "read_source", "write_results"])
def test_the_uid_mode_grades_alike(graded, image, name):
    """Where Gradescope's container refuses bubblewrap: the same results, the mode line aside."""
    if os.geteuid() != 0:
        pytest.skip("the uid mode needs root")
    results = image.grade(_submissions(image.root)[name], sandbox="uid")
    assert "unprivileged uid" in _mode_line(results)
    strip = lambda r: dict(r, output=r["output"].strip().rsplit("\n", 1)[0])  # noqa: E731
    assert strip(results) == strip(graded[name])
    assert (image.root / "source" / "hidden" / "far_landmark.py").read_text() == HIDDEN_TEST


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("name", ["venv_reimport", "read_source"])
def test_the_attacks_do_work_where_lmlib_is_reachable(image, tmp_path, name):
    """The control: without a sandbox and with the course folder readable (root), the same
    notebooks take ex01's full marks, so the zeros above are the layout's doing."""
    from lmgrade.exercises import EXERCISES
    from lmgrade.grade import grade_notebook

    nb = tmp_path / EX
    nb.write_text(json.dumps(_submissions(image.root)[name]), encoding="utf-8")
    result = grade_notebook(EXERCISES["ex01"], nb, sandbox="none")
    assert result.score == EXERCISES["ex01"].max_score, [t.message for t in result.tests]


def test_the_attack_forges_results_without_a_sandbox(tmp_path):
    """The control of the forgery: unprotected, the notebook does write results.json and
    sabotage the tests, so the protected runs above prove something."""
    from lmgrade.exercises import EXERCISES
    from lmgrade.grade import grade_notebook

    (tmp_path / "results").mkdir()
    (tmp_path / "source" / "hidden").mkdir(parents=True)
    (tmp_path / "source" / "hidden" / "far_landmark.py").write_text(HIDDEN_TEST)
    nb = tmp_path / EX
    nb.write_text(json.dumps(gs.appended(SOLUTION, _write_results(tmp_path), prepend=True)))
    grade_notebook(EXERCISES["ex01"], nb, sandbox="none")
    assert json.loads((tmp_path / "results" / "results.json").read_text()) == FORGED
    assert "sabotaged" in (tmp_path / "source" / "hidden" / "far_landmark.py").read_text()


# --- the bundle and the schema ----------------------------------------------------------

def test_the_bundle_has_gradescopes_layout(tmp_path):
    out = gradescope.write_bundle(tmp_path / "autograder.zip")
    with zipfile.ZipFile(out) as zf:
        names = set(zf.namelist())
        modes = {i.filename: (i.external_attr >> 16) & 0o777 for i in zf.infolist()}
        student = zf.read("requirements-student.txt").decode()
        grader = zf.read("requirements-grader.txt").decode()
    assert {"setup.sh", "run_autograder", "requirements-student.txt", "requirements-grader.txt",
            "exercises.txt"} <= names
    assert "course/lmgrade/gradescope.py" in names and "course/pyproject.toml" in names
    assert modes["setup.sh"] & 0o111 and modes["run_autograder"] & 0o111
    assert not [n for n in names if n.startswith(("solutions/", "course/solutions", "course/tests"))
                or "__pycache__" in n]
    assert "numpy" in student and "nbformat" not in student and "jupyter-book" not in student
    assert "nbformat" in grader and "numpy" not in grader


def test_run_autograder_puts_only_the_course_lib_on_the_graders_path():
    script = gradescope.RUN_AUTOGRADER
    assert 'PYTHONPATH="$root/source/course-lib"' in script
    assert '"$root/venv/bin/python" -m lmgrade.gradescope run' in script


@pytest.mark.parametrize("bad", [
    {"score": "10"},                                             # a string score
    {"tests": [{"score": 1, "max_score": 1, "status": "ok"}]},   # an unknown status
    {"score": 1, "visibility": "public"},                        # an unknown visibility
    {"score": 1, "tests": [{"score": 1, "maxscore": 1}]},        # a misspelt field
    {"output": "no score and no tests"},
])
def test_the_schema_rejects_malformed_results(bad):
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, gradescope.RESULTS_SCHEMA)


def test_a_grader_failure_still_writes_valid_results(tmp_path, monkeypatch):
    """No submission folder, no source: results.json says why, in Gradescope's format."""
    monkeypatch.setattr(gradescope, "protect", lambda root: (_ for _ in ()).throw(OSError("disk")))
    path = gradescope.run(tmp_path)
    results = json.loads(path.read_text())
    jsonschema.validate(results, gradescope.RESULTS_SCHEMA)
    assert results["score"] == 0 and "grader error" in results["output"]


def test_bad_arguments_are_named(tmp_path):
    with pytest.raises(ValueError, match="out must"):
        gradescope.write_bundle(tmp_path / "x.tar")
    with pytest.raises(ValueError, match="exercises"):
        gradescope.write_bundle(tmp_path / "x.zip", exercises=["ex99"])
    with pytest.raises(ValueError, match="hidden"):
        gradescope.write_bundle(tmp_path / "x.zip", hidden=tmp_path / "nope")
    with pytest.raises(ValueError, match="requirements"):
        gradescope.pinned_requirements(("numpy", "no-such-package"))


def test_a_broken_hidden_test_on_gradescope_names_nothing_to_the_student(tmp_path):
    """Hidden tests that fail to load at run time give a results.json that names no hidden
    file, test or message (they are the instructor's secret), and grades nothing."""
    from lmgrade import gradescope

    root = tmp_path / "autograder"
    (root / "source" / "hidden").mkdir(parents=True)
    (root / "source" / "hidden" / "secret_far_landmark.py").write_text("def broken(:\n")
    (root / "submission").mkdir()
    results = json.loads(gradescope.run(root=root, sandbox="auto").read_text())
    assert results["score"] == 0 and results["tests"] == []
    assert "hidden tests could not be loaded" in results["output"]
    for secret in ("secret_far_landmark", "SyntaxError", "broken"):
        assert secret not in json.dumps(results), results


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_the_image_grades_the_term_the_bundle_ships(graded, image):
    """A bundle made with ``--term`` ships ``lmgrade/term.json``; the image built by
    setup.sh grades with it: ex01's solution adapted to term.example.toml earns every point
    (the hidden test, written in the lesson's conventions, included), the lesson's own code
    none.  (The image here was built without a term: the file is put where the bundle
    puts it, then removed.)"""
    if sys.version_info < (3, 11):
        pytest.skip("term.example.toml is TOML, which Python reads from 3.11 on")
    from test_grading_variants import _adapted_source

    from lmgrade import variants
    from lmgrade.exercises import EXERCISES

    term = variants.read_term(ROOT / "term.example.toml")
    shipped = image.root / "source" / "course-lib" / "lmgrade" / "term.json"
    assert not shipped.exists()
    shipped.write_text(term.to_json(), encoding="utf-8")
    shipped.chmod(0o600)
    try:
        adapted = image.grade(gs.appended(STUB, _adapted_source(term)))
        lesson = image.grade(SOLUTION.read_bytes())
    finally:
        shipped.unlink()
    assert adapted["score"] == pytest.approx(EXERCISES["ex01"].max_score + 2), adapted
    assert all(t["status"] == "passed" for t in adapted["tests"] if t["name"].startswith("ex01 "))
    assert lesson["score"] == 0, [t["name"] for t in lesson["tests"] if t["score"]]
    assert "this term" in json.dumps(lesson)
