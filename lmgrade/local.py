"""The notebook's check cell: the grader's own ``check``, run on the saved notebook.

``check("ex03", globals())`` in an exercise notebook's last cell

1. finds the notebook's file (:func:`find_notebook`): the path Jupyter gives the kernel,
   VS Code's ``__vsc_ipynb_file__``, the exercise's notebook in the working folder, or in
   Colab the notebook's live contents;
2. compares that file with what the kernel ran (:func:`kernel_notes`), and says, before
   the table, when an asked function (or a name the graded cells need) is defined in a
   cell that is not graded, when the saved file differs from what the kernel ran (save
   and rerun), and when the kernel has not run the graded cells at all (run all cells);
3. runs ``python -m lmgrade check FILE`` in a child process and prints its output.

So the table in the notebook is the grader's: the graded cells only, in the sandbox, with
the same limits, the same tests and the same wording.  The kernel's own state never
changes the score; it is only read to explain a difference.
"""

from __future__ import annotations

import builtins
import json
import linecache
import os
import subprocess
import symtable
import sys
import tempfile
from pathlib import Path
from typing import NamedTuple

from .notebook import (
    GRADED_LINE,
    NotebookError,
    _plain_python,
    _source,
    exercise_id_of,
    has_graded_line,
    is_check_cell,
    is_graded,
    read_notebook,
)

# Wall-clock limit of the whole ``check`` child process, seconds: far above the sandbox's
# own limits (20 s to run the cells, 120 s for the tests), so only a hung grader hits it.
CHECK_TIMEOUT = 600.0
MARKER = GRADED_LINE.split(":")[0]          # "# graded", as the messages quote it


class Located(NamedTuple):
    """Where the check found the notebook it grades."""

    path: Path | None       # the notebook file (None: not found)
    how: str                # "jupyter", "vscode", "folder", "colab" or "" (not found)
    note: str = ""          # a remark to print before the table, or ""


class Code(NamedTuple):
    """One code cell of the saved notebook."""

    number: int             # 1-based position among all cells (the grader's label)
    source: str
    graded: bool


class Executed(NamedTuple):
    """What the kernel ran: its inputs, and where each asked name was last defined."""

    inputs: dict            # execution number -> raw source, the check cell excluded
    filename_map: dict      # compiled file name -> execution number
    compiled: tuple = ()    # the text of every input compiled, kept or not in the history


# --- finding the notebook ---------------------------------------------------------------

def _colab_notebook(exercise_id: str, notebook_name: str):
    """The live notebook from Colab's front end, written to a scratch file (or None)."""
    try:
        from google.colab import _message  # type: ignore[import-not-found]
    except ImportError:
        return None
    try:
        reply = _message.blocking_request("get_ipynb", timeout_sec=30)
        nb = reply["ipynb"]
    except Exception:  # noqa: BLE001 - any failure means: not available
        return None
    folder = Path(tempfile.mkdtemp(prefix=f"{exercise_id}-check-"))
    path = folder / notebook_name
    path.write_text(json.dumps(nb), encoding="utf-8")
    return path


def find_notebook(exercise_id: str, notebook_name: str, namespace: dict,
                  cwd=None, environ=None) -> Located:
    """The saved notebook the check should grade.

    Parameters
    ----------
    exercise_id : str
        ``"ex03"``.
    notebook_name : str
        The exercise's notebook file name, ``"ex03_ekf_update.ipynb"``.
    namespace : dict
        The notebook's ``globals()``: ipykernel puts the session path in
        ``__session__``, VS Code the file in ``__vsc_ipynb_file__``.
    cwd, environ
        The working folder and environment (default: the process's).

    Returns
    -------
    Located
    """
    cwd = Path(os.getcwd() if cwd is None else cwd)
    environ = os.environ if environ is None else environ
    candidates = [(namespace.get("__vsc_ipynb_file__"), "vscode"),
                  (namespace.get("__session__"), "jupyter"),
                  (environ.get("JPY_SESSION_NAME"), "jupyter")]
    for value, how in candidates:
        if isinstance(value, str) and value.endswith(".ipynb"):
            path = Path(value)
            if not path.is_absolute():
                # Older servers give the path relative to the server's root; the kernel
                # runs in the notebook's folder, so its name is enough.
                path = cwd / path.name
            if path.is_file():
                return Located(path, how)
    path = cwd / notebook_name
    if path.is_file():
        return Located(path, "folder")
    mine = sorted(p for p in cwd.glob(f"{exercise_id}*.ipynb") if p.is_file())
    if len(mine) == 1:
        return Located(mine[0], "folder")
    colab = _colab_notebook(exercise_id, notebook_name)
    if colab is not None:
        return Located(colab, "colab", "(Colab: the check grades the notebook as it is open "
                                       "now; download it as .ipynb to submit it)")
    where = ", ".join(p.name for p in mine) if mine else "none"
    return Located(None, "", f"the check cannot find this notebook's file: it looked for "
                             f"{notebook_name} in {cwd} (notebooks there starting with "
                             f"{exercise_id}: {where}). Save the notebook, or run "
                             f"`python -m lmgrade check PATH/TO/{notebook_name}` "
                             "in a terminal")


# --- what the kernel ran ----------------------------------------------------------------

def _norm(source: str) -> str:
    """Source compared modulo trailing blanks (Jupyter and IPython differ only there)."""
    return "\n".join(line.rstrip() for line in source.strip().splitlines())


def executed(namespace: dict) -> Executed:
    """The kernel's inputs and compiled-file map, or empty ones outside IPython."""
    shell = None
    get = namespace.get("get_ipython")
    if callable(get):
        try:
            shell = get()
        except Exception:  # noqa: BLE001 - a renamed get_ipython is not ours to judge
            shell = None
    if shell is None:
        return Executed({}, {})
    raw = list(getattr(getattr(shell, "history_manager", None), "input_hist_raw", []) or [])
    current = getattr(shell, "execution_count", len(raw))
    # The check cell is the input being run now: leave it out.
    inputs = {n: src for n, src in enumerate(raw) if 0 < n < current and isinstance(src, str)}
    fmap = dict(getattr(getattr(shell, "compile", None), "_filename_map", {}) or {})
    # Inputs run with store_history=False (nbval, some front ends) are not in the history,
    # but IPython still compiles them under a name whose text linecache keeps.
    compiled = tuple("".join(linecache.cache[f][2]) for f in fmap
                     if len(linecache.cache.get(f, ())) > 2)
    return Executed(inputs, fmap, compiled)


def _defining_input(obj, run: Executed):
    """``(execution number or None, source)`` of the input that defined function ``obj``."""
    code = getattr(obj, "__code__", None)
    if code is None:
        return None
    filename = code.co_filename
    number = run.filename_map.get(filename)
    if number is not None and number in run.inputs:
        return number, run.inputs[number]
    # Code typed into the kernel has a made-up file name whose text only linecache holds;
    # a function imported from a real file (lmlib's, a module of the student's) is not
    # "defined in a cell", and the grader judges it on its own.
    entry = linecache.cache.get(filename)
    if entry and len(entry) > 2 and not os.path.isfile(filename):
        return number, "".join(entry[2])
    return None


def _code_cells(data: dict) -> list:
    """The code cells, graded as :func:`~lmgrade.notebook.graded_cells` decides."""
    cells = []
    for k, cell in enumerate(data["cells"]):
        if isinstance(cell, dict) and cell.get("cell_type") == "code":
            cells.append(Code(k + 1, _source(cell), is_graded(cell)))
    if not any(c.graded for c in cells):
        # The grader's fallback: every code cell but the check cell.
        cells = [c._replace(graded=not is_check_cell(c.source)) for c in cells]
    return cells


def _symbols(source: str):
    """``(bound, used)``: names a cell binds at module level, and the globals it reads.

    None when the cell does not parse (the grader reports the SyntaxError itself) or
    uses ``import *`` (whose names cannot be known without running it).
    """
    if "import *" in source:
        return None
    try:
        top = symtable.symtable(_plain_python(source), "<cell>", "exec")
    except (SyntaxError, ValueError):
        return None
    bound, used = set(), set()
    stack = [top]
    while stack:
        table = stack.pop()
        for sym in table.get_symbols():
            name = sym.get_name()
            if table is top:
                if sym.is_assigned() or sym.is_imported():
                    bound.add(name)
                if sym.is_referenced():
                    used.add(name)
            elif sym.is_global():
                if sym.is_declared_global() and sym.is_assigned():
                    bound.add(name)
                if sym.is_referenced():
                    used.add(name)
        stack.extend(table.get_children())
    return bound, used


def _where(cell: Code, number) -> str:
    ran = f" (run as [{number}])" if number is not None else ""
    return f"cell {cell.number}{ran}"


def kernel_notes(cells: list, functions, namespace: dict, run: Executed) -> list:
    """Remarks that explain why the kernel's view and the grade may differ.

    Parameters
    ----------
    cells : list of Code
        The saved notebook's code cells.
    functions : sequence of str
        The functions the exercise asks for.
    namespace : dict
        The notebook's ``globals()``.
    run : Executed
        What the kernel ran.

    Returns
    -------
    list of str
        Each a sentence naming the cell and saying what to do.
    """
    graded = [c for c in cells if c.graded]
    other = [c for c in cells if not c.graded and not is_check_cell(c.source)]
    graded_src = {_norm(c.source) for c in graded}
    by_source = {}
    for c in other:
        by_source.setdefault(_norm(c.source), c)
    notes, seen = [], set()
    unsaved = []
    # The execution number JupyterLab shows next to a cell ([7]), to find it by.
    ran_as = {_norm(src): n for n, src in sorted(run.inputs.items())}

    # 1. An asked function whose last definition is not in a graded cell.
    for name in functions:
        found = _defining_input(namespace.get(name), run)
        if found is None:
            continue
        number, source = found
        if _norm(source) in graded_src:
            continue
        cell = by_source.get(_norm(source))
        if cell is None and has_graded_line(source):
            unsaved.append(name)        # an edited graded cell, not saved: see 3.
            continue
        seen.add(name)
        if cell is not None:
            notes.append(f"`{name}` is defined in {_where(cell, number)}, which is not "
                         f"graded: the grader runs only the cells marked `{MARKER}`, so move "
                         "it into one (replacing the stub there), save, and rerun")
        else:
            ran = f"run as [{number}]" if number is not None else "run in this kernel"
            notes.append(f"`{name}` is defined by code {ran} that is in no graded cell of "
                         f"the saved notebook: move it into the cell marked `{MARKER}`, "
                         "save, and rerun")

    # 2. Names the graded cells use but bind only in other cells (helpers, imports).
    bound_graded, used_graded = set(), set()
    for c in graded:
        sym = _symbols(c.source)
        if sym is None:
            used_graded = set()
            break
        bound_graded |= sym[0]
        used_graded |= sym[1]
    missing = sorted(used_graded - bound_graded - set(dir(builtins)) - seen
                     - {"__name__", "__file__", "__builtins__", "get_ipython", "display"})
    for name in missing:
        for c in other:
            sym = _symbols(c.source)
            if sym is not None and name in sym[0]:
                notes.append(f"`{name}` is used in the graded cells but defined only in "
                             f"{_where(c, ran_as.get(_norm(c.source)))}, which is not graded: "
                             "the grader runs only "
                             f"the graded cells, so move it (or its import) into a cell "
                             f"marked `{MARKER}`")
                break

    # 3. The saved graded cells against what the kernel ran.
    if not run.inputs and not run.filename_map:
        return notes
    history = {_norm(s) for s in (*run.inputs.values(), *run.compiled)}
    asked_defined = any(callable(namespace.get(f)) for f in functions)
    stale = []
    for c in graded:
        sym = _symbols(c.source)
        if sym and sym[0] & seen:
            continue            # already explained: its function is defined elsewhere
        own = list(sym[0]) if sym else []
        latest = [_defining_input(namespace.get(n), run) for n in own]
        # A name redefined later by another saved cell (a helper tried out in a scratch
        # cell) says nothing about this cell: only its own, unsaved versions count.
        latest = [src for f in latest if f is not None
                  for src in [f[1]] if _norm(src) not in by_source]
        if latest:
            if any(_norm(src) != _norm(c.source) for src in latest):
                stale.append(c)
        elif _norm(c.source) not in history:
            stale.append(c)
    if stale and not asked_defined and not (history & graded_src):
        notes.append("this kernel has not run the graded cells (was it restarted?): run all "
                     "cells first (Run > Run All Cells), then this check")
    elif stale or unsaved:
        which = (f"the saved notebook's graded cell {', '.join(str(c.number) for c in stale)}"
                 if stale else "a graded cell of the saved notebook")
        notes.append(f"{which} is not what this kernel ran: save the notebook (Ctrl+S, or "
                     "File > Save) and rerun it; the table below grades the saved file")
    return notes


# --- running the grader -----------------------------------------------------------------

#: Set for ``python -m lmgrade check`` run by the check cell, which prints :func:`kernel_notes`.
CHECK_CELL_ENV = "LMGRADE_FROM_CHECK_CELL"


def notebook_notes(path, functions) -> list:
    """The remarks :func:`kernel_notes` makes from the saved file alone, without a kernel (a
    helper or import the graded cells use but only another cell defines), for the terminal
    ``check``; [] when the notebook cannot be read (the grader says why)."""
    try:
        cells = _code_cells(read_notebook(path))
    except NotebookError:
        return []
    return kernel_notes(cells, functions, {}, Executed({}, {}))


def run_cli(path, timeout: float = CHECK_TIMEOUT) -> tuple:
    """``(output, exit status)`` of ``python -m lmgrade check PATH``."""
    env = dict(os.environ)
    env[CHECK_CELL_ENV] = "1"           # the check cell prints the notebook's remarks itself
    # The child must import this lmlib even when the kernel found it through sys.path.
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in [env.get("PYTHONPATH")] if p])
    try:
        proc = subprocess.run([sys.executable, "-m", "lmgrade", "check", str(path)],
                              capture_output=True, text=True, timeout=timeout, env=env,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return (f"the grader did not finish within {timeout:g} s and was stopped", 2)
    out = proc.stdout.rstrip("\n")
    err = proc.stderr.strip()
    if err and (proc.returncode not in (0, 1) or not out or "Traceback" in err):
        # The grader itself failed (not the notebook): show how, briefly.
        tail = "\n".join(f"  {line}" for line in err.splitlines()[-6:])
        out = "\n".join(filter(None, [out, f"the grader failed (exit status "
                                           f"{proc.returncode}):", tail]))
    return out, proc.returncode


def _graded_copy(path: Path, notebook_name: str) -> Path:
    """A copy named as the grader expects (``exNN...``), for a renamed notebook."""
    folder = Path(tempfile.mkdtemp(prefix="check-"))
    target = folder / notebook_name
    target.write_bytes(path.read_bytes())
    return target


def check_text(exercise_id: str, namespace: dict, cwd=None, environ=None) -> tuple:
    """``(text, exit status)``: everything the check cell prints, and the grader's status."""
    from .exercises import EXERCISES, REGISTRY_ERRORS

    exercise = EXERCISES.get(exercise_id)
    if exercise is None:
        problem = REGISTRY_ERRORS.get(exercise_id, f"no exercise called {exercise_id!r}")
        return f"{exercise_id}: grader error: {problem}", 2
    found = find_notebook(exercise_id, exercise.notebook, namespace, cwd, environ)
    lines = [f"! {found.note}"] if found.note else []
    if found.path is None:
        return "\n".join(lines), 2
    path = found.path
    try:
        cells = _code_cells(read_notebook(path))
    except NotebookError as exc:
        cells = []
        lines.append(f"! {exc}")
    lines += [f"! {n}" for n in kernel_notes(cells, exercise.functions, namespace,
                                              executed(namespace))]
    if exercise_id_of(path) != exercise_id:
        lines.append(f"! this notebook is {path.name}, but the grader matches notebooks to "
                     f"exercises by the exercise id in the file name: name it "
                     f"{exercise.notebook} (or anything holding {exercise_id}) before you "
                     "submit it")
        path = _graded_copy(path, exercise.notebook)
    if lines:
        lines.append("")
    out, status = run_cli(path)
    lines.append(out)
    return "\n".join(lines), status


def check(exercise_id: str, namespace: dict) -> None:
    """Grade this notebook's saved file as the grader does, and print the table.

    Prints what ``python -m lmgrade check NOTEBOOK`` prints, preceded by remarks
    when the notebook's kernel and the saved file disagree.  Never raises (so a notebook
    runs top to bottom); the output is deterministic.
    """
    try:
        text, _ = check_text(exercise_id, namespace)
    except Exception as exc:  # noqa: BLE001 - the check cell must not stop the notebook
        text = f"{exercise_id}: the check could not run: {type(exc).__name__}: {exc}"
    print(text)
