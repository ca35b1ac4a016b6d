"""CI proof that the tests mean something: every solution notebook scores full marks,
every generated exercise notebook scores 0, in the sandbox and in the check cell alike.

Parametrised over whatever exercises exist (solutions/exNN_*.ipynb and the registry),
so a new exercise is covered as soon as it is added.
"""

from __future__ import annotations

import io
import json
import re
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from lmlib.grading.exercises import EXERCISES, REGISTRY_ERRORS
from lmlib.grading.grade import grade_notebook
from lmlib.grading.local import check, run_local
from lmlib.grading.notebook import graded_cells

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = sorted(p for p in (ROOT / "solutions").glob("ex*.ipynb"))
IDS = sorted({p.name[:4] for p in SOLUTIONS} | set(EXERCISES) | set(REGISTRY_ERRORS))


def exercise(ex_id):
    if ex_id in REGISTRY_ERRORS:
        pytest.fail(f"{ex_id}: {REGISTRY_ERRORS[ex_id]}")
    if ex_id not in EXERCISES:
        pytest.fail(f"solutions/{ex_id}*.ipynb has no exercise module "
                    f"lmlib/grading/exercises/{ex_id}_*.py")
    return EXERCISES[ex_id]


def namespace_of(path: Path) -> dict:
    """Run a notebook's graded cells in a fresh namespace, as the check cell sees them."""
    ns = {"__name__": "__main__"}
    for filename, source in graded_cells(path)[0]:
        exec(compile(source, filename, "exec"), ns)  # noqa: S102 - our own notebooks
    return ns


@pytest.mark.parametrize("ex_id", IDS)
def test_registry_and_notebooks_correspond(ex_id):
    ex = exercise(ex_id)
    assert (ROOT / "solutions" / ex.notebook).is_file(), ex.notebook
    assert (ROOT / "exercises" / ex.notebook).is_file(), ex.notebook
    assert ex.tests and ex.max_score > 0
    assert len({t.name for t in ex.tests}) == len(ex.tests), "test names must be unique"


@pytest.mark.parametrize("ex_id", IDS)
def test_solution_follows_the_notebook_conventions(ex_id):
    ex = exercise(ex_id)
    nb = json.loads((ROOT / "solutions" / ex.notebook).read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    src = ["".join(c["source"]) for c in code]
    graded = [s for c, s in zip(code, src) if "graded" in c["metadata"].get("tags", [])]
    assert graded, "no cell is tagged `graded`"
    assert any("# BEGIN SOLUTION" in s for s in graded)
    last = "".join(nb["cells"][-1]["source"])
    assert nb["cells"][-1]["cell_type"] == "code"
    assert re.search(rf"check\(\s*[\"']{ex_id}[\"']\s*,\s*globals\(\)\s*\)", last), last
    defined = " ".join(graded)
    for name in ex.functions:
        assert re.search(rf"def {name}\(", defined), f"{name} is not defined in a graded cell"


@pytest.mark.parametrize("ex_id", IDS)
def test_solution_scores_full_marks_in_the_sandbox(ex_id):
    ex = exercise(ex_id)
    result = grade_notebook(ex, ROOT / "solutions" / ex.notebook)
    failed = {t.name: t.message for t in result.tests if not t.passed}
    assert not failed and not result.errors, (failed, result.errors)
    assert result.score == ex.max_score


@pytest.mark.parametrize("ex_id", IDS)
def test_exercise_scores_zero_in_the_sandbox(ex_id):
    ex = exercise(ex_id)
    result = grade_notebook(ex, ROOT / "exercises" / ex.notebook)
    passed = [t.name for t in result.tests if t.passed]
    assert not passed, f"tests that pass on the unsolved notebook prove nothing: {passed}"
    assert result.score == 0
    assert not [t.name for t in result.tests if t.grader_error]


@pytest.mark.parametrize("ex_id", IDS)
def test_check_cell_agrees_with_the_sandbox(ex_id):
    """The in-process check gives the solution full marks and the stubs 0, and never raises."""
    ex = exercise(ex_id)
    public = [t for t in ex.tests if not t.hidden]
    solved = run_local(ex_id, namespace_of(ROOT / "solutions" / ex.notebook))
    assert [t.name for t in solved.tests if not t.passed] == []
    assert solved.score == sum(t.points for t in public)
    out = io.StringIO()
    with redirect_stdout(out):
        check(ex_id, namespace_of(ROOT / "exercises" / ex.notebook))
    text = out.getvalue()
    assert text.rstrip().endswith(f"Score: 0 / {sum(t.points for t in public):g}"), text[-500:]
    assert "PASS" not in text


def test_check_cell_output_is_deterministic():
    ns = namespace_of(ROOT / "exercises" / "ex01_measurement_model.ipynb")
    outputs = []
    for _ in range(2):
        buf = io.StringIO()
        with redirect_stdout(buf):
            check("ex01", ns)
        outputs.append(buf.getvalue())
    assert outputs[0] == outputs[1]
    assert "0x" not in outputs[0]          # no memory addresses


def test_check_cell_never_raises():
    buf = io.StringIO()
    with redirect_stdout(buf):
        check("ex99", {})                                   # unknown exercise
        check("ex01", {"wrap_angle": 3, "range_bearing": None})   # nonsense namespace
    text = buf.getvalue()
    assert "no exercise called 'ex99'" in text
    assert "`wrap_angle` is defined but is not a function" in text


def test_check_cell_spots_lmlib_own_function():
    import lmlib

    ns = namespace_of(ROOT / "solutions" / "ex01_measurement_model.ipynb")
    ns["range_bearing"] = lmlib.range_bearing
    result = run_local("ex01", ns)
    bad = [t for t in result.tests if t.name.startswith("range_bearing")]
    assert bad and all(not t.passed for t in bad)
    assert "lmlib's own range_bearing" in bad[0].message


def test_check_cell_interrupts_an_infinite_loop(monkeypatch):
    from lmlib.grading import local

    monkeypatch.setattr(local, "LOCAL_TIMEOUT_FACTOR", 0.02)     # 10 s tests -> 0.2 s
    ns = {}
    exec("def wrap_angle(a):\n    while True:\n        pass\n", ns)  # noqa: S102
    result = run_local("ex01", ns)
    wrap = [t for t in result.tests if t.name.startswith("wrap_angle")]
    assert wrap and all(t.message.startswith("timed out") for t in wrap)
    assert result.score == 0


def test_student_notebook_runs_top_to_bottom_to_its_check_cell(tmp_path):
    """The unsolved ex01 notebook executes without stopping: the demo cell may raise
    (it is tagged raises-exception), the check cell prints a score of 0 and never raises."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "exercises" / "ex01_measurement_model.ipynb", as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    last = nb.cells[-1]
    text = "".join(o.get("text", "") for o in last.outputs)
    assert text.rstrip().endswith(f"Score: 0 / {EXERCISES['ex01'].max_score:g}"), text
    assert all(o.output_type != "error" for o in last.outputs)


def test_check_cell_blocks_lmlib_versions_called_inside_the_student_function():
    import lmlib

    ns = namespace_of(ROOT / "solutions" / "ex01_measurement_model.ipynb")
    exec("import lmlib.sensor\n"  # noqa: S102
         "def range_bearing(pose, landmark):\n"
         "    return lmlib.sensor.range_bearing(pose, landmark)\n", ns)
    result = run_local("ex01", ns)
    bad = [t for t in result.tests if t.name.startswith("range_bearing")]
    assert bad and all(not t.passed for t in bad)
    assert "lmlib.sensor.range_bearing is not available in exercise ex01" in bad[0].message
    assert lmlib.sensor.range_bearing(np.zeros(3), np.ones(2)).shape == (2,)   # restored


def test_lost_tags_fall_back_to_every_code_cell_and_magics_are_neutralised(tmp_path):
    nb = json.loads((ROOT / "solutions" / "ex01_measurement_model.ipynb").read_text())
    for cell in nb["cells"]:
        cell.get("metadata", {}).pop("tags", None)
    nb["cells"][1]["source"] = "%matplotlib inline\n!pip list\nimport numpy as np\n"
    path = tmp_path / "ex01_measurement_model.ipynb"
    path.write_text(json.dumps(nb))
    cells, notes = graded_cells(path)
    assert "no cell is tagged `graded`" in notes[0]
    assert not any("lmlib.grading import check" in src for _, src in cells)
    assert cells[0][1].startswith("pass  # (grader) %matplotlib inline")
    result = grade_notebook(EXERCISES["ex01"], path)
    assert result.score == EXERCISES["ex01"].max_score
    assert any("no cell is tagged" in n for n in result.notes)
