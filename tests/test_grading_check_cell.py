"""The notebook's check cell is the grader: it prints what ``python -m lmgrade check``
prints, and says, before the table, why the kernel's view and the grade differ.

The kernel tests run real notebooks in a ``python3`` kernel (as a student's JupyterLab
does), in a scratch folder, and compare the check cell's output with the CLI's on the
same saved file.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from lmgrade import local
from lmgrade.exercises import EXERCISES
from lmgrade.local import Executed, check_text, find_notebook, kernel_notes
from lmgrade.notebook import GRADED_LINE

ROOT = Path(__file__).resolve().parents[1]


def cli(path: Path) -> str:
    """What ``python -m lmgrade check PATH`` prints (the grader's own path)."""
    proc = subprocess.run([sys.executable, "-m", "lmgrade", "check", str(path)],
                          capture_output=True, text=True, timeout=600, cwd=path.parent)
    assert proc.returncode in (0, 1), proc.stderr
    return proc.stdout.rstrip("\n")


def table_of(text: str) -> str:
    """The check's output without the remarks ("! ...") printed above the table."""
    lines = text.split("\n")
    while lines and (lines[0].startswith("! ") or not lines[0].strip()):
        lines.pop(0)
    return "\n".join(lines)


def graded_source(ex_id: str) -> str:
    """The solution's graded cells, joined, without their marker lines."""
    nb = nbformat.read(ROOT / "solutions" / EXERCISES[ex_id].notebook, as_version=4)
    return "\n\n".join(c.source.split("\n", 1)[1] for c in nb.cells
                       if c.cell_type == "code" and c.source.startswith(GRADED_LINE))


def run_kernel(nb, folder: Path, only=None):
    """Execute ``nb`` (all cells, or the cell indices in ``only``) in a fresh kernel."""
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(folder)}})
    if only is None:
        client.execute()
    else:
        with client.setup_kernel():
            for k in only:
                client.execute_cell(nb.cells[k], k)
    return "".join(o.get("text", "") for o in nb.cells[-1].outputs
                   if o.get("output_type") == "stream").rstrip("\n")


@pytest.fixture(scope="module")
def _ungraded_answer_file(tmp_path_factory):
    """The saved notebook of :func:`answer_in_an_ungraded_cell` and what the CLI prints for
    it, made once: the two tests that use it run their kernels on the same file, and the
    grader's verdict on one file is one fact (grading is deterministic)."""
    ex = EXERCISES["ex05"]
    nb = nbformat.read(ROOT / "exercises" / ex.notebook, as_version=4)
    k = next(i for i, c in enumerate(nb.cells) if c.source.startswith(GRADED_LINE))
    nb.cells.insert(k + 1, nbformat.v4.new_code_cell(graded_source("ex05")))
    path = tmp_path_factory.mktemp("ungraded") / ex.notebook
    nbformat.write(nb, path)
    return path, k + 2, cli(path)   # the new cell's 1-based number


@pytest.fixture
def answer_in_an_ungraded_cell(_ungraded_answer_file):
    """ex05 as a student leaves it: the stub still in the graded cell, a correct
    ``init_landmark`` typed into a new, ordinary cell below it (saved). Returns the notebook
    (a fresh copy per test), its path, the new cell's number and the CLI's output."""
    path, number, printed = _ungraded_answer_file
    return nbformat.read(path, as_version=4), path, number, printed


def test_check_prints_the_graders_score_for_an_answer_in_an_ungraded_cell(
        answer_in_an_ungraded_cell):
    nb, path, number, expected = answer_in_an_ungraded_cell
    text = run_kernel(nb, path.parent)
    assert table_of(text) == expected, text
    assert expected.split("\n")[-1].startswith("Score: 0 / ")
    first = text.split("\n")[0]
    assert first.startswith(f"! `init_landmark` is defined in cell {number} "), first
    assert "which is not graded" in first and "`# graded`" in first


def test_check_after_a_restart_says_run_all_cells(answer_in_an_ungraded_cell):
    nb, path, _, expected = answer_in_an_ungraded_cell
    text = run_kernel(nb, path.parent, only=[len(nb.cells) - 1])
    assert "this kernel has not run the graded cells" in text
    assert "run all cells first" in text
    assert table_of(text) == expected


def test_check_says_save_when_the_kernel_ran_another_version(tmp_path):
    """The graded cell was edited and run but not saved: the kernel's function is not the
    file's, so the check asks for a save (and grades the file, as the grader would)."""
    ex = EXERCISES["ex05"]
    path = tmp_path / ex.notebook
    nb = nbformat.read(ROOT / "solutions" / ex.notebook, as_version=4)
    nbformat.write(nb, path)
    k = next(i for i, c in enumerate(nb.cells) if c.source.startswith(GRADED_LINE))
    nb.cells[k].source += "\n# an edit the student has not saved yet\n"
    text = run_kernel(nb, tmp_path, only=[k, len(nb.cells) - 1])
    assert f"graded cell {k + 1} is not what this kernel ran" in text, text
    assert "save the notebook (Ctrl+S" in text
    score = table_of(text).split("\n")[-1]
    assert score.startswith("Score: ") and score.split()[1] == score.split()[3], score


def test_check_names_the_syntax_error_as_the_cli_does(tmp_path):
    ex = EXERCISES["ex01"]
    nb = json.loads((ROOT / "solutions" / ex.notebook).read_text())
    cell = next(c for c in nb["cells"] if "".join(c["source"]).startswith(GRADED_LINE)
                and "def wrap_angle" in "".join(c["source"]))
    cell["source"] = "".join(cell["source"]).replace("def wrap_angle(a):", "def wrap_angle(a)")
    path = tmp_path / ex.notebook
    path.write_text(json.dumps(nb))
    text, status = check_text("ex01", {}, cwd=tmp_path, environ={})
    assert status == 1
    assert text == cli(path)
    assert "SyntaxError" in text and "is not defined in the graded cells" not in text


# --- the remarks, without a kernel (the grader itself replaced by a stand-in) -------------

@pytest.fixture
def no_grader(monkeypatch):
    calls = []

    def fake(path, timeout=local.CHECK_TIMEOUT):
        calls.append(Path(path))
        return "TABLE", 0

    monkeypatch.setattr(local, "run_cli", fake)
    return calls


def test_check_names_an_import_that_lives_in_an_ungraded_cell(tmp_path, no_grader):
    ex = EXERCISES["ex01"]
    nb = json.loads((ROOT / "solutions" / ex.notebook).read_text())
    number, cell = next((k + 1, c) for k, c in enumerate(nb["cells"])
                        if "".join(c["source"]) == f"{GRADED_LINE}\nimport numpy as np")
    cell["source"], cell["metadata"] = "import numpy as np", {}
    (tmp_path / ex.notebook).write_text(json.dumps(nb))
    text, _ = check_text("ex01", {}, cwd=tmp_path, environ={})
    # Cells are counted as JupyterLab shows them, the install cell at the top included.
    assert text.split("\n")[0] == (
        f"! `np` is used in the graded cells but defined only in cell {number}, which is not graded: "
        "the grader runs only the graded cells, so move it (or its import) into a cell "
        "marked `# graded`")
    assert text.endswith("\n\nTABLE")


def test_kernel_notes_find_the_defining_input_by_its_compiled_name():
    """The co_filename of a function says which input defined it, through IPython's map."""
    source = "def associate(pose, z, means, covs, R, gate):\n    return -1, 0.0\n"
    ns = {}
    exec(compile(source, "<ipython-input-7-abc>", "exec"), ns)  # noqa: S102
    cells = [local.Code(3, f"{GRADED_LINE}\ndef associate(*a):\n    raise NotImplementedError",
                        True),
             local.Code(5, source, False)]
    run = Executed({6: cells[0].source, 7: source}, {"<ipython-input-7-abc>": 7})
    notes = kernel_notes(cells, ("associate",), ns, run)
    assert notes == ["`associate` is defined in cell 5 (run as [7]), which is not graded: the "
                     "grader runs only the cells marked `# graded`, so move it into one "
                     "(replacing the stub there), save, and rerun"]
    # The same function typed in the graded cell itself: nothing to say.
    graded = [cells[0]._replace(source=f"{GRADED_LINE}\n{source}")]
    run = Executed({7: graded[0].source}, {"<ipython-input-7-abc>": 7})
    assert kernel_notes(graded, ("associate",), ns, run) == []


def test_inputs_run_without_history_still_count_as_run():
    """nbval runs cells with store_history=False: only IPython's compiled names and
    linecache know them, and that is enough to see the graded cells were run."""
    cells = [local.Code(2, f"{GRADED_LINE}\nimport numpy as np", True),
             local.Code(4, 'from lmgrade import check\n\ncheck("ex01", globals())', False)]
    ran = Executed({}, {"<ipython-input-0-a>": 0}, compiled=(cells[0].source + "\n",))
    assert kernel_notes(cells, ("wrap_angle",), {}, ran) == []
    never = Executed({}, {"<ipython-input-0-b>": 0}, compiled=(cells[1].source,))
    assert kernel_notes(cells, ("wrap_angle",), {}, never) == [
        "this kernel has not run the graded cells (was it restarted?): run all cells first "
        "(Run > Run All Cells), then this check"]


def test_find_notebook_prefers_what_the_editor_says(tmp_path):
    (tmp_path / "ex03_ekf_update.ipynb").write_text("{}")
    (tmp_path / "ex03-mine.ipynb").write_text("{}")
    name = "ex03_ekf_update.ipynb"
    got = find_notebook("ex03", name, {"__session__": str(tmp_path / "ex03-mine.ipynb")},
                        cwd=tmp_path, environ={})
    assert (got.path, got.how) == (tmp_path / "ex03-mine.ipynb", "jupyter")
    got = find_notebook("ex03", name, {"__vsc_ipynb_file__": str(tmp_path / "ex03-mine.ipynb")},
                        cwd=tmp_path, environ={})
    assert got.how == "vscode"
    # A stale or relative session path falls back to the file in the kernel's folder.
    got = find_notebook("ex03", name, {"__session__": "course/ex03-mine.ipynb"},
                        cwd=tmp_path, environ={})
    assert got.path == tmp_path / "ex03-mine.ipynb"
    got = find_notebook("ex03", name, {}, cwd=tmp_path, environ={})
    assert (got.path, got.how) == (tmp_path / name, "folder")


def test_find_notebook_says_what_it_looked_for(tmp_path):
    got = find_notebook("ex03", "ex03_ekf_update.ipynb", {}, cwd=tmp_path, environ={})
    assert got.path is None
    assert "cannot find this notebook's file" in got.note
    assert "python -m lmgrade check" in got.note


def test_a_renamed_notebook_is_graded_and_the_rename_explained(tmp_path, no_grader):
    nb = (ROOT / "solutions" / "ex01_measurement_model.ipynb").read_text()
    (tmp_path / "my work.ipynb").write_text(nb)
    text, _ = check_text("ex01", {"__session__": str(tmp_path / "my work.ipynb")},
                         cwd=tmp_path, environ={})
    assert "! this notebook is my work.ipynb" in text
    assert no_grader[0].name == "ex01_measurement_model.ipynb"
    assert no_grader[0].read_text() == nb


def test_check_never_raises(capsys):
    local.check("ex99", {})
    assert "no exercise called 'ex99'" in capsys.readouterr().out


def test_in_colab_the_live_notebook_is_graded(tmp_path, monkeypatch, no_grader):
    """Colab keeps no notebook file next to the kernel: the check asks Colab's front end
    for the notebook (``get_ipynb``) and grades that, under the exercise's file name."""
    import types

    nb = json.loads((ROOT / "solutions" / "ex01_measurement_model.ipynb").read_text())
    message = types.SimpleNamespace(
        blocking_request=lambda kind, timeout_sec=None: {"ipynb": nb} if kind == "get_ipynb"
        else None)
    colab = types.ModuleType("google.colab")
    colab._message = message
    google = types.ModuleType("google")
    google.colab = colab
    monkeypatch.setitem(sys.modules, "google", google)
    monkeypatch.setitem(sys.modules, "google.colab", colab)
    text, _ = check_text("ex01", {}, cwd=tmp_path, environ={})
    assert text.startswith("! (Colab: the check grades the notebook as it is open now")
    assert no_grader[0].name == "ex01_measurement_model.ipynb"
    assert json.loads(no_grader[0].read_text()) == nb
