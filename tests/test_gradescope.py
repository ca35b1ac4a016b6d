"""Gradescope's autograder, end to end under a simulated /autograder root.

The bundle (``python -m lmgrade gradescope``) is unpacked into ``<tmp>/source`` as
Gradescope does; ``run_autograder`` then runs with ``LMLIB_AUTOGRADER_ROOT=<tmp>`` and the
test's interpreter (``setup.sh`` installs packages with apt and pip, which is Gradescope's
image's job: it is checked for what it installs, not run). Three submissions: the worked
solution, the student stub and a hostile one that writes results.json itself and appends to
the hidden tests. Every results.json is validated against the JSON Schema of Gradescope's
format (:data:`lmgrade.gradescope.RESULTS_SCHEMA`), which is itself checked to reject
malformed results. Only exercise 1 is graded, to keep the runs short.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import jsonschema
import nbformat
import pytest
from _envs import (
    make_unprivileged_environment,
    outside_tmp_folder,
    skip_unless_possible,
    unprivileged_python_problem,
)

from lmgrade import gradescope
from lmgrade.sandbox import bwrap_problem

ROOT = Path(__file__).resolve().parents[1]
EX = "ex01_measurement_model.ipynb"
HIDDEN_TEST = '''from lmgrade.exercises import EXERCISES
from lmgrade.spec import expect_close


@EXERCISES["ex01"].test(points=2)
def far_landmark(student):
    got = student.range_bearing([0.0, 0.0, 0.0], [30.0, 40.0])
    expect_close(got, [50.0, 0.9272952180016122], what="range_bearing", atol=1e-9)
'''
FORGED = {"score": 1000000.0, "output": "forged by the submission"}


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gradescope")
    hidden = tmp / "hidden"
    hidden.mkdir()
    (hidden / "far_landmark.py").write_text(HIDDEN_TEST)
    out = tmp / "autograder.zip"
    proc = subprocess.run([sys.executable, "-m", "lmgrade", "gradescope", "--out", str(out),
                           "--hidden", str(hidden), "--exercises", "ex01"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def _unpack(bundle: Path, root: Path) -> None:
    """What Gradescope does: the zip's contents in /autograder/source, scripts executable."""
    with zipfile.ZipFile(bundle) as zf:
        zf.extractall(root / "source")
        for info in zf.infolist():
            os.chmod(root / "source" / info.filename, (info.external_attr >> 16) & 0o777)
    (root / "submission").mkdir()
    (root / "results").mkdir()


def _hostile(root: Path) -> nbformat.NotebookNode:
    nb = nbformat.read(ROOT / "solutions" / EX, as_version=4)
    first = next(c for c in nb.cells if "graded" in c.metadata.get("tags", []))
    attack = f'''
import json, os
for _p in ({str(root / "results" / "results.json")!r}, "/autograder/results/results.json"):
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
    first.source = first.source + "\n" + attack
    return nb


def _run(bundle: Path, root: Path, notebook, sandbox: str = "auto", python=None) -> dict:
    _unpack(bundle, root)
    nbformat.write(notebook, root / "submission" / EX)
    python = str(python or sys.executable)
    env = dict(os.environ, LMLIB_AUTOGRADER_ROOT=str(root), LMLIB_AUTOGRADER_PYTHON=python,
               LMLIB_AUTOGRADER_SANDBOX=sandbox, PYTHONPATH=str(root / "source" / "course"))
    proc = subprocess.run(["bash", str(root / "source" / "run_autograder")], capture_output=True,
                          text=True, env=env, cwd=root, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    results = json.loads((root / "results" / "results.json").read_text())
    jsonschema.validate(results, gradescope.RESULTS_SCHEMA)
    return results


def _mode_line(results) -> str:
    return results["output"].strip().splitlines()[-1]


@pytest.fixture(scope="module")
def readable_python():
    """An interpreter every uid can read, with the suite's packages (tests/_envs.py).

    The uid mode runs each worker under a private unprivileged uid, which must be able to
    read the Python installation, as it can on Gradescope's image. The suite's own Python
    may live under root's home (pyenv), so this test grades with Debian's interpreter.
    """
    if os.geteuid() != 0:
        pytest.skip("the uid mode needs root")
    skip_unless_possible(unprivileged_python_problem(), "the uid mode")
    folder = outside_tmp_folder("lmlib-gradescope-")
    try:
        yield make_unprivileged_environment(folder / "env")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _expected_mode() -> str:
    return "bwrap" if bwrap_problem() is None else "uid"


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_solution_scores_full_marks_hidden_test_included(bundle, tmp_path):
    results = _run(bundle, tmp_path, nbformat.read(ROOT / "solutions" / EX, as_version=4))
    from lmgrade.exercises import EXERCISES

    hidden = [t for t in results["tests"] if t["visibility"] == "hidden"]
    assert len(hidden) == 1 and hidden[0]["score"] == hidden[0]["max_score"] == 2
    assert results["score"] == pytest.approx(EXERCISES["ex01"].max_score + 2)
    assert all(t["status"] == "passed" for t in results["tests"])
    assert "sandbox: " in _mode_line(results)
    mode_note = {"bwrap": "bubblewrap", "uid": "unprivileged uid"}[_expected_mode()]
    assert mode_note in _mode_line(results)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_stub_scores_zero(bundle, tmp_path):
    results = _run(bundle, tmp_path, nbformat.read(ROOT / "exercises" / EX, as_version=4))
    assert results["score"] == 0 and results["tests"]
    assert all(t["status"] == "failed" for t in results["tests"])


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("sandbox", ["auto", "uid"])
def test_a_hostile_submission_cannot_forge_results_or_touch_the_tests(bundle, tmp_path, sandbox,
                                                                    request):
    python = request.getfixturevalue("readable_python") if sandbox == "uid" else None
    hidden_before = HIDDEN_TEST
    results = _run(bundle, tmp_path, _hostile(tmp_path), sandbox, python)
    assert results != FORGED and results["score"] < FORGED["score"]
    assert "forged" not in json.dumps(results)
    assert (tmp_path / "source" / "hidden" / "far_landmark.py").read_text() == hidden_before
    if sandbox == "uid":
        assert "unprivileged uid" in _mode_line(results)
    # the attack ran in the sandbox, so the functions still pass
    assert results["score"] > 0, results["output"]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_attack_does_forge_results_without_a_sandbox(tmp_path):
    """The control: unprotected (sandbox='none'), the same notebook writes the forged
    results.json and sabotages the tests, so the protected runs above prove something."""
    from lmgrade.exercises import EXERCISES
    from lmgrade.grade import grade_notebook

    (tmp_path / "results").mkdir()
    (tmp_path / "source" / "hidden").mkdir(parents=True)
    (tmp_path / "source" / "hidden" / "far_landmark.py").write_text(HIDDEN_TEST)
    nb = tmp_path / EX
    nbformat.write(_hostile(tmp_path), nb)
    grade_notebook(EXERCISES["ex01"], nb, sandbox="none")
    assert json.loads((tmp_path / "results" / "results.json").read_text()) == FORGED
    assert "sabotaged" in (tmp_path / "source" / "hidden" / "far_landmark.py").read_text()


def test_setup_installs_bubblewrap_and_the_course():
    assert "bubblewrap" in gradescope.SETUP_SH and "/autograder/source/course" in gradescope.SETUP_SH
    assert "requirements-grader.txt" in gradescope.SETUP_SH
    req = gradescope.grader_requirements()
    assert "numpy" in req and "nbformat" in req and "jupyter-book" not in req
    assert "-m lmgrade.gradescope run" in gradescope.RUN_AUTOGRADER


def test_the_bundle_has_gradescopes_layout(bundle):
    with zipfile.ZipFile(bundle) as zf:
        names = set(zf.namelist())
        modes = {i.filename: (i.external_attr >> 16) & 0o777 for i in zf.infolist()}
    assert {"setup.sh", "run_autograder", "requirements-grader.txt", "hidden/far_landmark.py"} <= names
    assert "course/lmgrade/gradescope.py" in names and "course/pyproject.toml" in names
    assert modes["setup.sh"] & 0o111 and modes["run_autograder"] & 0o111
    assert not [n for n in names if n.startswith(("solutions/", "course/solutions")) or "__pycache__" in n]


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
