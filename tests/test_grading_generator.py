"""The generator of student notebooks: stubs, markdown answers removed, and staleness."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from lmgrade import make_exercises
from lmgrade.make_exercises import (
    RULE_MARK,
    SolutionMarkupError,
    display_equations,
    stale,
    strip_markdown,
    stub_code,
    student_notebook,
)
from lmgrade.notebook import GRADED_LINE

ROOT = Path(__file__).resolve().parents[1]


def test_exercises_folder_is_up_to_date():
    """CI fails when someone edits solutions/ and forgets to regenerate exercises/."""
    proc = subprocess.run([sys.executable, "-m", "lmgrade.make_exercises", "--check"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_stub_keeps_indentation_and_names_the_function():
    src = ("def outer(x):\n"
           "    \"\"\"Doc.\"\"\"\n"
           "    y = 1\n"
           "    # BEGIN SOLUTION\n"
           "    secret = x + y\n"
           "    return secret\n"
           "    # END SOLUTION\n"
           "\n"
           "class K:\n"
           "    def method(self):\n"
           "        if True:\n"
           "            # BEGIN SOLUTION\n"
           "            return 42\n"
           "            # END SOLUTION\n")
    out = stub_code(src, "ex09")
    assert "secret" not in out and "42" not in out
    assert '    # YOUR CODE HERE\n    raise NotImplementedError("ex09: implement outer")' in out
    assert '            raise NotImplementedError("ex09: implement method")' in out
    assert "y = 1" in out and '"""Doc."""' in out
    compile(out, "<stub>", "exec")


def test_module_level_region_and_bad_markers():
    assert 'NotImplementedError("ex09: complete this cell")' in stub_code(
        "# BEGIN SOLUTION\nx = 1\n# END SOLUTION", "ex09")
    for bad in ("# BEGIN SOLUTION\nx = 1", "x = 1\n# END SOLUTION",
                "# BEGIN SOLUTION\n# BEGIN SOLUTION\n# END SOLUTION"):
        with pytest.raises(SolutionMarkupError):
            stub_code(bad, "ex09")


def test_markdown_answers_are_removed():
    text = "Question?\n\n<!-- BEGIN SOLUTION -->\n*Answer.* 42\n<!-- END SOLUTION -->\nAfter."
    assert strip_markdown(text) == "Question?\n\nAfter."
    with pytest.raises(SolutionMarkupError):
        strip_markdown("<!-- BEGIN SOLUTION --> no end")


def test_student_notebook_has_no_outputs_and_no_solutions():
    for path in sorted((ROOT / "solutions").glob("ex*.ipynb")):
        nb = student_notebook(nbformat.read(path, as_version=4), path.name[:4])
        for cell in nb.cells:
            assert "BEGIN SOLUTION" not in cell.source and "END SOLUTION" not in cell.source
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None
                tags = cell.metadata.get("tags", [])
                # The hidden install cell (remove-cell) runs before anything and never raises.
                if ("graded" not in tags and "remove-cell" not in tags
                        and "lmgrade import check" not in cell.source):
                    assert "raises-exception" in tags


def test_stale_detects_edits_orphans_and_missing(tmp_path, capsys):
    sol, ex = tmp_path / "solutions", tmp_path / "exercises"
    sol.mkdir()
    shutil.copy(ROOT / "solutions" / "ex01_measurement_model.ipynb", sol)
    assert stale(sol, ex) == ["missing: ex01_measurement_model.ipynb"]
    # In process: the command line's own process is test_exercises_folder_is_up_to_date's.
    assert make_exercises.main(["--solutions", str(sol), "--exercises", str(ex)]) == 0, \
        capsys.readouterr()
    assert stale(sol, ex) == []
    nb = json.loads((sol / "ex01_measurement_model.ipynb").read_text())
    nb["cells"][0]["source"] = "# Edited"
    (sol / "ex01_measurement_model.ipynb").write_text(json.dumps(nb))
    (ex / "ex09_orphan.ipynb").write_text("{}")
    assert stale(sol, ex) == ["out of date: ex01_measurement_model.ipynb",
                              "no solution notebook for: ex09_orphan.ipynb"]
    assert make_exercises.main(["--check", "--solutions", str(sol), "--exercises", str(ex)]) == 1


SOLUTIONS = sorted((ROOT / "solutions").glob("ex*.ipynb"))


@pytest.mark.parametrize("path", SOLUTIONS, ids=lambda p: p.name[:4])
def test_exercise_keeps_every_display_equation_of_the_solution(path):
    """The task's equations reach the student: each $$...$$ of the solution's markdown
    is in the generated exercise, in the same order."""
    nb = nbformat.read(path, as_version=4)
    ex = student_notebook(nb, path.name[:4], path.name)
    wanted = [e for c in nb.cells if c.cell_type == "markdown" for e in display_equations(c.source)]
    got = [e for c in ex.cells if c.cell_type == "markdown" for e in display_equations(c.source)]
    assert got == wanted


def test_ex02_states_the_jacobians_the_student_should_find():
    """The two equations issue 12 found missing (the text announces them with a colon)."""
    text = (ROOT / "exercises" / "ex02_jacobians.ipynb").read_text()
    nb = nbformat.reads(text, as_version=4)
    found = [e for c in nb.cells if c.cell_type == "markdown" for e in display_equations(c.source)]
    assert any("\\mathbf{H} = \\begin{bmatrix} d_x / r" in e for e in found)
    assert any("\\mathbf{G}_x =" in e and "\\mathbf{G}_z =" in e for e in found)


def test_display_equations_are_found_and_may_not_hide_in_an_answer():
    text = "A\n$$\nx = 1\n$$\nand\n```{math}\ny = 2\n```\n$a$ inline"
    assert display_equations(text) == ["$$\nx = 1\n$$", "```{math}\ny = 2\n```"]
    with pytest.raises(SolutionMarkupError, match="display equation"):
        strip_markdown("Find H:\n\n<!-- BEGIN SOLUTION -->\n$$\nH = 1\n$$\n<!-- END SOLUTION -->")
    # Inline maths in an answer is fine, and is removed with it.
    assert strip_markdown("Q?\n<!-- BEGIN SOLUTION -->\n$x = 1$\n<!-- END SOLUTION -->\n") == "Q?\n"


def test_every_exercise_states_the_grading_rule_first_and_marks_its_graded_cells():
    for path in SOLUTIONS:
        nb = student_notebook(nbformat.read(path, as_version=4), path.name[:4], path.name)
        first = next(c for c in nb.cells if "remove-cell" not in c.metadata.get("tags", []))
        assert first.cell_type == "markdown" and RULE_MARK in first.source, path.name
        assert f"`{GRADED_LINE}`" in first.source
        for cell in nb.cells:
            tagged = "graded" in cell.metadata.get("tags", [])
            assert tagged == (cell.cell_type == "code" and cell.source.startswith(GRADED_LINE))


def test_graded_marks_are_completed_and_a_hidden_setup_cell_is_carried_through():
    """A tag alone or a first line alone makes a graded cell, which then gets both; a
    ``remove-cell`` set-up cell (the lead's pip install) passes unchanged but for outputs."""
    setup = nbformat.v4.new_code_cell(
        "%pip install -q lmlib  # BEGIN SOLUTION-free set-up\n",
        metadata={"tags": ["remove-cell"], "jupyter": {"source_hidden": True}})
    setup.outputs = [nbformat.v4.new_output("stream", text="installed\n")]
    setup.execution_count = 1
    nb = nbformat.v4.new_notebook(cells=[
        setup,
        nbformat.v4.new_markdown_cell("# Exercise 9\n\nWrite `f`."),
        nbformat.v4.new_code_cell("def f():\n    # BEGIN SOLUTION\n    return 1\n    # END SOLUTION",
                                  metadata={"tags": ["graded"]}),
        nbformat.v4.new_code_cell(f"{GRADED_LINE}\ndef g():\n    return 2"),
        nbformat.v4.new_code_cell("print(f())"),
        nbformat.v4.new_code_cell('from lmgrade import check\n\ncheck("ex09", globals())'),
    ])
    ex = student_notebook(nb, "ex09")
    assert ex.cells[0].source == setup.source and ex.cells[0].metadata == setup.metadata
    assert ex.cells[0].outputs == [] and ex.cells[0].execution_count is None
    assert RULE_MARK in ex.cells[1].source and ex.cells[1].source.startswith("# Exercise 9")
    assert ex.cells[2].source.startswith(GRADED_LINE + "\ndef f():")
    assert 'raise NotImplementedError("ex09: implement f")' in ex.cells[2].source
    assert ex.cells[3].metadata["tags"] == ["graded"]
    assert ex.cells[4].metadata["tags"] == ["raises-exception"]
    assert "tags" not in ex.cells[5].metadata


def test_readme_exercise_table_is_the_registry():
    """The README's table is written from the registry: one row per exercise, its functions and
    points; ``--check`` (above) fails when it is stale."""
    from lmgrade.exercises import EXERCISES
    from lmgrade.make_exercises import TABLE_BEGIN, TABLE_END, exercise_table

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text[text.index(TABLE_BEGIN) + len(TABLE_BEGIN):text.index(TABLE_END)].strip()
    assert block == exercise_table()
    rows = block.splitlines()[2:]
    assert [r.split("|")[1].strip(" `")[:4] for r in rows] == list(EXERCISES)
    for row, ex in zip(rows, EXERCISES.values()):
        cells = [c.strip() for c in row.split("|")]
        assert float(cells[-2]) == ex.max_score
        assert all(f"`{f}`" in cells[3] for f in ex.functions)


def test_a_stale_readme_table_fails_the_check(tmp_path, capsys):
    """Not vacuous: a README whose table lacks the last exercise makes --check exit 1, and a
    plain run rewrites it."""
    from lmgrade.make_exercises import TABLE_END

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    last = text[:text.index(TABLE_END)].rstrip("\n").rsplit("\n", 1)[1]
    assert last.startswith("| `ex")
    readme = tmp_path / "README.md"
    readme.write_text(text.replace(last + "\n", ""), encoding="utf-8")
    shutil.copytree(ROOT / "exercises", tmp_path / "exercises")     # nothing of the repo is written
    args = ["--readme", str(readme), "--exercises", str(tmp_path / "exercises")]
    status = make_exercises.main(["--check", *args])
    out = capsys.readouterr().out
    assert status == 1 and "exercise table" in out, out
    assert make_exercises.main(args) == 0
    assert readme.read_text(encoding="utf-8") == text
