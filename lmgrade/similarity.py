"""Copy flags: a graded function whose normalised syntax tree is lmlib's or the solution's.

lmlib is public, so a student can paste its source.  That is not forbidden (and not
zeroed), but an instructor may want to look: :func:`copy_flags` names every graded
function of a notebook whose normalised AST equals that of lmlib's function of the
same name or of the solution notebook's.  Normalised: docstrings, annotations and
comments dropped, the function's own name, its parameters and its local variables
renamed in order of first appearance; calls, attributes, constants and structure kept.
So renaming variables or reformatting does not hide a copy, while any real rewrite
does (this is a hint for a human, not a verdict).
"""

from __future__ import annotations

import ast
import builtins
import functools
import importlib.util
from pathlib import Path

from .notebook import NotebookError, graded_cells

ROOT = Path(__file__).resolve().parents[1]
LMLIB_DIR = Path(importlib.util.find_spec("lmlib").origin).resolve().parent
_BUILTINS = set(dir(builtins))


class _Normalise(ast.NodeTransformer):
    def __init__(self, local_names):
        self.local = local_names
        self.names: dict = {}

    def _rename(self, name):
        if name not in self.local:
            return name
        return self.names.setdefault(name, f"v{len(self.names)}")

    def visit_Name(self, node):
        return ast.copy_location(ast.Name(id=self._rename(node.id), ctx=node.ctx), node)

    def visit_arg(self, node):
        return ast.copy_location(ast.arg(arg=self._rename(node.arg), annotation=None), node)

    def _body(self, node):
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            body = body[1:] or [ast.Pass()]
        node.body = body
        return node

    def visit_FunctionDef(self, node):
        node = self._body(node)
        node.name = self._rename(node.name)
        node.returns = None
        node.decorator_list = []
        self.generic_visit(node)
        return node

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_AnnAssign(self, node):
        if node.value is None:
            return None
        new = ast.Assign(targets=[node.target], value=node.value)
        return self.generic_visit(ast.copy_location(new, node))


def normalise(fn: ast.FunctionDef) -> str:
    """A canonical text of a function's syntax tree (see the module docstring)."""
    local = {fn.name}
    for node in ast.walk(fn):
        if isinstance(node, ast.arg):
            local.add(node.arg)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            local.add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            local.add(node.name)
    local -= _BUILTINS
    tree = _Normalise(local).visit(ast.parse(ast.unparse(fn)).body[0])
    return ast.dump(tree, annotate_fields=False)


def _functions(source: str) -> dict:
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return {}
    return {n.name: n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef,
                                                               ast.AsyncFunctionDef))}


@functools.lru_cache(maxsize=1)
def _lmlib_functions() -> dict:
    out: dict = {}
    for path in sorted(LMLIB_DIR.rglob("*.py")):
        try:
            text = path.read_text(encoding="utf-8")
        except OSError:
            continue
        for name, fn in _functions(text).items():
            out.setdefault(name, set()).add(normalise(fn))
    return out


def default_solutions() -> Path | None:
    """The repository's ``solutions/`` beside lmlib, or None (lmlib installed alone)."""
    folder = ROOT / "solutions"
    return folder if folder.is_dir() else None


@functools.lru_cache(maxsize=64)
def _solution_functions(solutions: Path | None, notebook: str) -> dict:
    if solutions is None:
        return {}
    path = Path(solutions) / notebook
    try:
        cells, _ = graded_cells(path)
    except (NotebookError, OSError):
        return {}
    out: dict = {}
    for _, src in cells:
        for name, fn in _functions(src).items():
            out.setdefault(name, set()).add(normalise(fn))
    return out


def copy_flags(exercise, notebook_path, solutions: Path | None = None) -> list:
    """``["ex03 ekf_update: same code as lmlib's ekf_update", ...]`` for one notebook.

    ``solutions``: the folder of worked notebooks to compare with as well (None: lmlib's
    code only).
    """
    try:
        cells, _ = graded_cells(notebook_path)
    except NotebookError:
        return []
    mine: dict = {}
    for _, src in cells:
        mine.update(_functions(src))
    flags = []
    lm, sol = _lmlib_functions(), _solution_functions(solutions, exercise.notebook)
    for name in exercise.functions:
        fn = mine.get(name)
        if fn is None:
            continue
        norm = normalise(fn)
        if norm in lm.get(name, ()):
            flags.append(f"{exercise.id} {name}: same code as lmlib's {name}")
        elif norm in sol.get(name, ()):
            flags.append(f"{exercise.id} {name}: same code as the solution's {name}")
    return flags
