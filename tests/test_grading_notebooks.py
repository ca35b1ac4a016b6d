"""CI proof that the tests mean something: every solution notebook scores full marks,
every generated exercise notebook scores 0 (the check cell runs this same grader: see
``test_grading_check_cell.py``).

Parametrised over whatever exercises exist (solutions/exNN_*.ipynb and the registry),
so a new exercise is covered as soon as it is added.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from lmgrade.exercises import EXERCISES, REGISTRY_ERRORS
from lmgrade.grade import grade_notebook
from lmgrade.local import check_text
from lmgrade.notebook import GRADED_LINE, graded_cells

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = sorted(p for p in (ROOT / "solutions").glob("ex*.ipynb"))
IDS = sorted({p.name[:4] for p in SOLUTIONS} | set(EXERCISES) | set(REGISTRY_ERRORS))


def exercise(ex_id):
    if ex_id in REGISTRY_ERRORS:
        pytest.fail(f"{ex_id}: {REGISTRY_ERRORS[ex_id]}")
    if ex_id not in EXERCISES:
        pytest.fail(f"solutions/{ex_id}*.ipynb has no exercise module "
                    f"lmgrade/exercises/{ex_id}_*.py")
    return EXERCISES[ex_id]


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
    # The generator gives every graded exercise cell its first line (see the generator's
    # tests); in a solution, a cell with that line must be tagged too.
    marked = [s for s in src if s.startswith(GRADED_LINE + "\n")]
    assert all(s in graded for s in marked), f"a cell starting {GRADED_LINE!r} is not tagged"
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


def test_check_cell_prints_what_the_cli_prints(tmp_path):
    """One path: the check cell's table is ``python -m lmgrade check``'s, byte for byte."""
    import subprocess
    import sys

    path = ROOT / "exercises" / "ex01_measurement_model.ipynb"
    proc = subprocess.run([sys.executable, "-m", "lmgrade", "check", str(path)],
                          capture_output=True, text=True, timeout=600)
    text, status = check_text("ex01", {}, cwd=path.parent, environ={})
    assert (text, status) == (proc.stdout.rstrip("\n"), proc.returncode)
    assert text.split("\n")[-1].startswith("Score: 0 / ")


def test_student_notebook_runs_top_to_bottom_to_its_check_cell(tmp_path):
    """The unsolved ex01 notebook executes without stopping: the demo cell may raise
    (it is tagged raises-exception), the check cell prints a score of 0 and never raises."""
    import nbformat
    from nbclient import NotebookClient

    source = ROOT / "exercises" / "ex01_measurement_model.ipynb"
    (tmp_path / source.name).write_bytes(source.read_bytes())    # the check reads the file
    nb = nbformat.read(source, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    last = nb.cells[-1]
    text = "".join(o.get("text", "") for o in last.outputs)
    assert text.startswith("ex01: "), text            # no remark: the file is what ran
    assert text.rstrip().split("\n")[-1].startswith("Score: 0 / "), text
    assert all(o.output_type != "error" for o in last.outputs)


def test_lost_tags_fall_back_to_every_code_cell_and_magics_are_neutralised(tmp_path):
    nb = json.loads((ROOT / "solutions" / "ex01_measurement_model.ipynb").read_text())
    for cell in nb["cells"]:
        cell.get("metadata", {}).pop("tags", None)
        src = "".join(cell["source"])
        if src.startswith(GRADED_LINE):
            cell["source"] = src[len(GRADED_LINE) + 1:]
    first = next(k for k, c in enumerate(nb["cells"]) if "".join(c["source"]).startswith("import numpy"))
    nb["cells"][first]["source"] = "%matplotlib inline\n!pip list\nimport numpy as np\n"
    path = tmp_path / "ex01_measurement_model.ipynb"
    path.write_text(json.dumps(nb))
    cells, notes = graded_cells(path)
    assert "no cell is marked graded" in notes[0]
    assert not any("lmgrade import check" in src for _, src in cells)
    # (cells[0] is the hidden install cell: a no-op where lmlib is importable, as in the sandbox)
    assert any(src.startswith("pass  # (grader) %matplotlib inline") for _, src in cells)
    result = grade_notebook(EXERCISES["ex01"], path)
    assert result.score == EXERCISES["ex01"].max_score
    assert any("no cell is marked graded" in n for n in result.notes)


def test_the_graded_line_alone_marks_a_cell_when_tags_are_lost(tmp_path):
    """Editors that drop cell metadata (tags) keep the source: the first line suffices."""
    nb = json.loads((ROOT / "solutions" / "ex01_measurement_model.ipynb").read_text())
    for cell in nb["cells"]:
        cell.get("metadata", {}).pop("tags", None)
    path = tmp_path / "ex01_measurement_model.ipynb"
    path.write_text(json.dumps(nb))
    cells, notes = graded_cells(path)
    assert notes == []
    assert [label for label, _ in cells] == [
        f"<{path.name} cell {k}>" for k, c in enumerate(nb["cells"], 1)
        if "".join(c["source"]).startswith(GRADED_LINE)]
