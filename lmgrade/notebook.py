"""Reading a submitted notebook: which cells the grader runs, and which exercise it is.

Only the graded code cells are run, in order (never plotting or demo cells).  A cell is
graded when its first line is a comment starting with ``# graded`` (the students see
it; see :data:`GRADED_LINE`) or when it is tagged ``graded`` (for tools; JupyterLab
hides tags).  A notebook with neither (its tags lost and the marker lines deleted)
falls back to every code cell except the check cell, with a note saying so.  IPython magics and
shell escapes (``%matplotlib``, ``!pip``) are commented out: the graded cells run
as plain Python.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

# The exercise id anywhere in a file name, not inside a longer word or number:
# "smithjohn_12345_678901_ex03_ekf_update.ipynb" (Canvas) is ex03, "alex01.ipynb" is none.
EXERCISE_ID = re.compile(r"(?<![a-z0-9])(ex\d\d)(?![0-9])", re.I)
# The first line of every graded cell of the exercise notebooks.
GRADED_LINE = "# graded: the grader runs only the cells that start with this line"
_GRADED_MARK = re.compile(r"#\s*graded\b", re.I)
MAX_NOTEBOOK_BYTES = 20 * 1024 * 1024
MAX_DEPTH = 100          # levels of JSON nesting; real notebooks have fewer than 10


class NotebookError(ValueError):
    """The file cannot be graded as a notebook; the message says why."""


def exercise_id_of(path) -> str | None:
    """``"ex03"`` for ``ex03_ekf_update.ipynb``, ``EX03-mine.ipynb`` or
    ``smithjohn_12345_678901_ex03_ekf_update.ipynb`` (the first id in the name), else None."""
    m = EXERCISE_ID.search(Path(path).name)
    return m.group(1).lower() if m else None


def _source(cell) -> str:
    src = cell.get("source", "")
    if isinstance(src, list):
        if not all(isinstance(s, str) for s in src):
            raise NotebookError("a cell's source is not text")
        return "".join(src)
    if not isinstance(src, str):
        raise NotebookError("a cell's source is not text")
    return src


def is_graded(cell: dict) -> bool:
    """True for a code cell the grader runs: first line ``# graded...`` or tag ``graded``."""
    if not isinstance(cell, dict) or cell.get("cell_type") != "code":
        return False
    meta = cell.get("metadata") if isinstance(cell.get("metadata"), dict) else {}
    tags = meta.get("tags") if isinstance(meta.get("tags"), list) else []
    return "graded" in tags or has_graded_line(_source(cell))


def has_graded_line(source: str) -> bool:
    """True when the first non-blank line of ``source`` is a ``# graded`` comment."""
    for line in source.splitlines():
        if line.strip():
            return bool(_GRADED_MARK.match(line.strip()))
    return False


def is_check_cell(source: str) -> bool:
    return "lmgrade import check" in source


def _plain_python(source: str) -> str:
    lines = []
    for line in source.split("\n"):
        stripped = line.lstrip()
        if stripped.startswith(("%", "!")):
            line = line[: len(line) - len(stripped)] + "pass  # (grader) " + stripped
        lines.append(line)
    return "\n".join(lines)


def _depth(value) -> int:
    """The nesting depth of parsed JSON (iterative: no recursion limit to hit)."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, (dict, list)):
            deepest = max(deepest, depth)
            if deepest > MAX_DEPTH:
                break
            children = item.values() if isinstance(item, dict) else item
            stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return deepest


def read_notebook(path) -> dict:
    """The notebook's JSON, or :class:`NotebookError` explaining what is wrong with the file."""
    path = Path(path)
    name = path.name
    if path.is_symlink():
        # A link could point the grader (perhaps root) at a file that is not the student's.
        raise NotebookError(f"{name} is a symbolic link, not a notebook file")
    if path.exists() and not path.is_file():
        raise NotebookError(f"{name} is not a regular file")
    try:
        size = path.stat().st_size
        if size > MAX_NOTEBOOK_BYTES:
            raise NotebookError(f"{name} is {size} bytes, too large for a notebook")
        raw = path.read_bytes()
    except OSError as exc:
        raise NotebookError(f"{name} cannot be read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise NotebookError(f"{name} is not a notebook: it is not UTF-8 text (a binary file?)"
                            ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise NotebookError(f"{name} is not a valid notebook: invalid JSON at line {exc.lineno}, "
                            f"column {exc.colno}: {exc.msg} (was it edited as text, or "
                            "truncated?)") from None
    except RecursionError:
        raise NotebookError(f"{name} is not a Jupyter notebook: its JSON is nested too deeply "
                            "to read") from None
    except ValueError as exc:           # a number of more than 4300 digits, and the like
        raise NotebookError(f"{name} is not a valid notebook: {exc}") from None
    # Nested deeper than any notebook (a cell's metadata of 10 000 lists): the grader's
    # own walks of the JSON, and the worker's, must not hit the recursion limit later.
    if _depth(data) > MAX_DEPTH:
        raise NotebookError(f"{name} is not a Jupyter notebook: its JSON is nested more than "
                            f"{MAX_DEPTH} levels deep")
    if not isinstance(data, dict) or not isinstance(data.get("cells"), list):
        raise NotebookError(f"{name} is not a Jupyter notebook: valid JSON, but it has no list "
                            "of cells")
    return data


def graded_cells(path) -> tuple:
    """``([(label, source), ...], notes)``: the code the grader runs, and remarks about it."""
    data = read_notebook(path)
    name = Path(path).name
    code = [(k + 1, is_graded(cell), _source(cell)) for k, cell in enumerate(data["cells"])
            if isinstance(cell, dict) and cell.get("cell_type") == "code"]
    notes = []
    chosen = [(k, src) for k, graded, src in code if graded]
    if not chosen:
        chosen = [(k, src) for k, _, src in code if not is_check_cell(src)]
        notes.append("no cell is marked graded (no first line `# graded`, no `graded` tag): "
                     "the grader ran every code cell except the check cell")
    return [(f"<{name} cell {k}>", _plain_python(src)) for k, src in chosen], notes
