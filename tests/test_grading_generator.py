"""The generator of student notebooks: stubs, markdown answers removed, and staleness."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from lmlib.grading.make_exercises import (
    SolutionMarkupError,
    stale,
    strip_markdown,
    stub_code,
    student_notebook,
)

ROOT = Path(__file__).resolve().parents[1]


def test_exercises_folder_is_up_to_date():
    """CI fails when someone edits solutions/ and forgets to regenerate exercises/."""
    proc = subprocess.run([sys.executable, "-m", "lmlib.grading.make_exercises", "--check"],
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
                if "graded" not in tags and "lmlib.grading import check" not in cell.source:
                    assert "raises-exception" in tags


def test_stale_detects_edits_orphans_and_missing(tmp_path):
    sol, ex = tmp_path / "solutions", tmp_path / "exercises"
    sol.mkdir()
    shutil.copy(ROOT / "solutions" / "ex01_measurement_model.ipynb", sol)
    assert stale(sol, ex) == ["missing: ex01_measurement_model.ipynb"]
    proc = subprocess.run([sys.executable, "-m", "lmlib.grading.make_exercises",
                           "--solutions", str(sol), "--exercises", str(ex)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert stale(sol, ex) == []
    nb = json.loads((sol / "ex01_measurement_model.ipynb").read_text())
    nb["cells"][0]["source"] = "# Edited"
    (sol / "ex01_measurement_model.ipynb").write_text(json.dumps(nb))
    (ex / "ex09_orphan.ipynb").write_text("{}")
    assert stale(sol, ex) == ["out of date: ex01_measurement_model.ipynb",
                              "no solution notebook for: ex09_orphan.ipynb"]
    proc = subprocess.run([sys.executable, "-m", "lmlib.grading.make_exercises", "--check",
                           "--solutions", str(sol), "--exercises", str(ex)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
