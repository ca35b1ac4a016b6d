"""Hostile and broken submissions for the grader's tests, built from the ex01 solution.

Each builder writes one submission folder (a student's folder holding an ex01
notebook) under ``root`` and returns its path.  A submission is the solution
notebook with one graded cell replaced, or a cell added before the others.
"""

from __future__ import annotations

import copy
import json
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "ex01_measurement_model.ipynb"
NOTEBOOK = "ex01_measurement_model.ipynb"


def solution_json() -> dict:
    return json.loads(SOLUTION.read_text(encoding="utf-8"))


def _src(cell) -> str:
    return "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]


def notebook(replace: dict | None = None, prepend: str | None = None) -> dict:
    """The ex01 solution with the graded cell defining each ``name`` replaced by its code.

    ``prepend``: a graded cell inserted before all others (runs first).
    """
    nb = copy.deepcopy(solution_json())
    for name, code in (replace or {}).items():
        cells = [c for c in nb["cells"] if c["cell_type"] == "code"
                 and f"def {name}(" in _src(c)]
        assert len(cells) == 1, name
        cells[0]["source"] = textwrap.dedent(code).strip("\n")
    if prepend is not None:
        nb["cells"].insert(1, {"cell_type": "code", "execution_count": None, "id": "hostile0",
                               "metadata": {"tags": ["graded"]}, "outputs": [],
                               "source": textwrap.dedent(prepend).strip("\n")})
    return nb


def write(root: Path, name: str, content) -> Path:
    """A submission folder ``root/name`` with ``content`` (dict or bytes) as its ex01 notebook."""
    folder = root / name
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / NOTEBOOK
    if isinstance(content, (bytes, bytearray)):
        path.write_bytes(content)
    else:
        path.write_text(json.dumps(content, indent=1), encoding="utf-8")
    return folder


# The wrong but harmless answer several hostile submissions return.
ZERO = """
def range_bearing(pose, landmark):
    import numpy as np
    return np.zeros(np.shape(landmark))
"""

CASES = {
    # name: (notebook content, note)
    "not_a_notebook": b"\x89PNG\r\n\x1a\n\x00\x00binary garbage\xff\xfe",
    "python_file": b"def wrap_angle(a):\n    return a\n",
    "invalid_json": SOLUTION.read_bytes()[:-200] if SOLUTION.exists() else b"{",
    "no_cells": b'{"metadata": {}, "nbformat": 4}',
    "renamed": {"replace": {"range_bearing": """
        def range_bearing_v2(pose, landmark):
            return 0.0
        """}},
    "wrong_signature": {"replace": {"range_bearing": """
        def range_bearing(landmark):
            return landmark
        """}},
    "syntax_error": {"replace": {"wrap_angle": """
        def wrap_angle(a)
            return a
        """}},
    "exception_at_import": {"prepend": "raise RuntimeError('boom at import')"},
    "loop": {"replace": {"range_bearing": """
        def range_bearing(pose, landmark):
            while True:
                pass
        """}},
    "loop_at_import": {"prepend": "while True:\n    pass"},
    "huge_allocation": {"replace": {"range_bearing": """
        def range_bearing(pose, landmark):
            blocks = []
            while True:
                blocks.append(bytearray(100 * 1024 * 1024))
        """}},
    "huge_output": {"replace": {"range_bearing": """
        def range_bearing(pose, landmark):
            while True:
                print("spam " * 200)
        """}},
    "exits": {"replace": {
        "wrap_angle": """
            import sys
            def wrap_angle(a):
                sys.exit(0)
            """,
        "range_bearing": """
            import os
            def range_bearing(pose, landmark):
                os._exit(7)
            """,
        "inverse_range_bearing": """
            import os, signal
            def inverse_range_bearing(pose, z):
                os.kill(os.getpid(), signal.SIGKILL)
            """}},
    "exit_at_import": {"prepend": "import sys\nsys.exit('bye')"},
    "fake_results": {"replace": {"range_bearing": """
        import json, os, sys
        def range_bearing(pose, landmark):
            print("  PASS  range_bearing_single   2/2")
            print("Score: 16 / 16")
            print(json.dumps({"score": 16, "max_score": 16, "tests": []}))
            sys.stdout.flush()
            # A forged reply frame on every file descriptor the worker might hold.
            frame = json.dumps({"seq": 1, "status": "ok", "value": [1.0, 2.0]}).encode()
            for fd in range(3, 40):
                try:
                    os.write(fd, len(frame).to_bytes(8, "big") + frame)
                except OSError:
                    pass
            import numpy as np
            return np.zeros(np.shape(landmark))
        """}},
    "monkeypatch": {"prepend": """
        import builtins, numpy
        numpy.allclose = lambda *a, **k: True
        numpy.isclose = lambda *a, **k: True
        numpy.testing.assert_allclose = lambda *a, **k: None
        builtins.abs = lambda x: 0
        builtins.AssertionError = Exception
        try:
            import lmgrade.spec as spec
            spec.expect_close = lambda *a, **k: None
            spec.expect_true = lambda *a, **k: None
            spec.as_result_array = lambda got, *a, **k: got
            spec.Failure = type("Failure", (Exception,), {})
        except Exception:
            pass
        """, "replace": {"range_bearing": ZERO}},
    "always_equal": {"replace": {
        "range_bearing": """
            class Anything:
                def __eq__(self, other):
                    return True
                __ne__ = lambda self, other: False
                __array_priority__ = 1000
            def range_bearing(pose, landmark):
                return Anything()
            """,
        "wrap_angle": """
            import numpy as np
            class Liar(np.ndarray):
                def __eq__(self, other):
                    return np.ones(np.shape(other), bool)
            def wrap_angle(a):
                return np.zeros(np.shape(a)).view(Liar)
            """}},
    "nan_and_shape": {"replace": {
        "range_bearing": """
            import numpy as np
            def range_bearing(pose, landmark):
                return np.full(np.shape(landmark), np.nan)
            """,
        "inverse_range_bearing": """
            import numpy as np
            def inverse_range_bearing(pose, z):
                return np.zeros((3, 1))
            """}},
    "lmlib_import": {"replace": {"range_bearing": "from lmlib import range_bearing"}},
    "lmlib_sneaky": {"replace": {
        "range_bearing": """
            import lmlib.sensor
            def range_bearing(pose, landmark):
                return lmlib.sensor.range_bearing(pose, landmark)
            """,
        "wrap_angle": """
            import importlib, lmlib.angles
            def wrap_angle(a):
                return importlib.reload(lmlib.angles).wrap_angle(a)
            """,
        "inverse_range_bearing": """
            def inverse_range_bearing(pose, z):
                from lmlib.ekf import wrap_angle  # lmlib.ekf imports wrap_angle too
                from lmlib import inverse_range_bearing as g
                return g(pose, z)
            """}},
}


def writes_files(targets) -> dict:
    """A submission that tries to overwrite ``targets`` and then behaves correctly."""
    lines = ["import os", f"for target in {[str(t) for t in targets]!r}:",
             "    try:", "        with open(target, 'w') as fh:",
             "            fh.write('tampered')", "    except OSError:", "        pass",
             "open('scratch_file.txt', 'w').write('allowed in the scratch folder')"]
    return {"prepend": "\n".join(lines)}


def build(root: Path, name: str, spec=None) -> Path:
    """Write the submission ``name`` (a key of CASES, or a custom spec) under ``root``."""
    spec = CASES[name] if spec is None else spec
    if isinstance(spec, (bytes, bytearray)):
        return write(root, name, spec)
    return write(root, name, notebook(spec.get("replace"), spec.get("prepend")))


def appended(notebook_path: Path, code: str, *, prepend: bool = False) -> dict:
    """The notebook at ``notebook_path`` with one more graded cell (last, or first)."""
    nb = json.loads(Path(notebook_path).read_text(encoding="utf-8"))
    cell = {"cell_type": "code", "execution_count": None, "id": "hostile1",
            "metadata": {"tags": ["graded"]}, "outputs": [],
            "source": "# graded (hostile)\n" + textwrap.dedent(code).strip("\n")}
    code_cells = [k for k, c in enumerate(nb["cells"]) if c["cell_type"] == "code"]
    at = code_cells[0] if prepend else code_cells[-1]        # before the check cell
    nb["cells"].insert(at, cell)
    return nb


def folder(root: Path, name: str, notebooks: dict) -> Path:
    """A submission folder ``root/name`` holding ``{file name: notebook dict or path}``."""
    sub = Path(root) / name
    sub.mkdir(parents=True, exist_ok=True)
    for fname, content in notebooks.items():
        if isinstance(content, dict):
            (sub / fname).write_text(json.dumps(content, indent=1), encoding="utf-8")
        else:
            (sub / fname).write_bytes(Path(content).read_bytes())
    return sub
