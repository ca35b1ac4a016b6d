"""The student view of lmlib: lmlib's source with an exercise's answers cut out.

The sandboxed worker imports lmlib from a copy that this module writes, never from
the repository.  For exercise ``exNN`` the copy lacks:

* the functions the exercise asks for and every entry of its ``forbidden`` list
  (a dotted name such as ``lmlib.mapper._ekf_step``; a module name such as
  ``lmlib.robust`` means every definition *made* in that module, while the names it
  merely imports stay, so ``from .mapper import LESSON_GATE`` still works);
* by closure, every top-level function, class or assignment of any lmlib module that
  refers to something removed (``map_landmarks`` calls ``_update``, so it goes
  when ``_update`` goes; a class goes with any method that calls it), and every
  import of a removed name.  New modules are handled the same way without listing;
* ``lmlib/grading`` entirely (the tests, the solutions' location, the grader).

This is a transformation of the source (``ast``), not an unbinding in loaded
modules: the removed code is absent from the files the worker can read.  Each
module that lost names gets a module ``__getattr__`` so that ``from lmlib import
ekf_update`` fails with an ImportError that says why.  ``tests/test_grading_view.py``
checks, for every exercise, that no callable left in the view returns the
reference value of an asked function on a probe input.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path
from typing import NamedTuple

LMLIB_DIR = Path(__file__).resolve().parents[1]
SKIP_DIRS = {"grading", "__pycache__"}


class Module(NamedTuple):
    name: str            # dotted, e.g. "lmlib.ekf"
    rel: Path            # path relative to the view's root, e.g. lmlib/ekf.py
    tree: ast.Module
    is_package: bool


def _modules(root: Path = LMLIB_DIR) -> dict:
    out = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root.parent)
        if SKIP_DIRS & set(rel.parts[1:-1]) or SKIP_DIRS & {rel.parts[-1]}:
            continue
        parts = list(rel.with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        name = ".".join(parts)
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        except SyntaxError:
            continue                    # a half-written module is simply not in the view
        out[name] = Module(name, rel, tree, is_pkg)
    return out


def _absolute(module: Module, level: int, target: str | None) -> str:
    if level == 0:
        return target or ""
    base = module.name.split(".")
    if not module.is_package:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def _bound_names(stmt) -> set:
    """Names a top-level statement binds in its module."""
    if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return {stmt.name}
    if isinstance(stmt, (ast.Import, ast.ImportFrom)):
        return {(a.asname or a.name).split(".")[0] for a in stmt.names if a.name != "*"}
    names = set()
    for node in ast.walk(stmt):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
    return names


def _references(stmt) -> tuple:
    """``(names, attributes)`` a statement reads."""
    names, attrs = set(), set()
    for node in ast.walk(stmt):
        if isinstance(node, ast.Name) and not isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.Attribute):
            attrs.add(node.attr)
    return names, attrs


class _Import(NamedTuple):
    module: str          # absolute module the name comes from
    name: str | None     # attribute of that module, or None for "import the module"


def _bindings(modules: dict) -> dict:
    """``{module: {bound name: _Import}}`` for names bound by imports."""
    out = {}
    for mod in modules.values():
        table = {}
        for stmt in mod.tree.body:
            if isinstance(stmt, ast.ImportFrom):
                source = _absolute(mod, stmt.level, stmt.module)
                for a in stmt.names:
                    if a.name == "*":
                        continue
                    sub = f"{source}.{a.name}"
                    table[a.asname or a.name] = (_Import(sub, None) if sub in modules
                                                 else _Import(source, a.name))
            elif isinstance(stmt, ast.Import):
                for a in stmt.names:
                    if a.asname:
                        table[a.asname] = _Import(a.name, None)
        out[mod.name] = table
    return out


def _origin(modules, bindings, module: str, name: str, depth: int = 0):
    """``(module, name)`` where ``module.name`` is defined, following re-exports."""
    if depth > 20 or module not in modules:
        return None
    imp = bindings[module].get(name)
    if imp is None:
        sub = f"{module}.{name}"
        return (sub, None) if sub in modules else (module, name)
    if imp.name is None:
        return (imp.module, None)
    return _origin(modules, bindings, imp.module, imp.name, depth + 1)


def removed_definitions(functions, forbidden, modules=None) -> tuple:
    """``(removed, modules)``: the set of ``(module, name)`` definitions cut from the view."""
    modules = modules or _modules()
    bindings = _bindings(modules)
    removed = set()
    seeds = [f"lmlib.{f}" for f in functions] + list(forbidden)
    for dotted in seeds:
        if dotted in modules:                       # a whole module's own definitions
            mod = modules[dotted]
            for stmt in mod.tree.body:
                if not isinstance(stmt, (ast.Import, ast.ImportFrom)):
                    removed |= {(dotted, n) for n in _bound_names(stmt)
                                if not n.startswith("__")}
            continue
        module, _, name = dotted.rpartition(".")
        found = _origin(modules, bindings, module, name)
        if found is not None and found[1] is not None:
            removed.add(found)
    removed_names = {n for _, n in removed}
    changed = True
    while changed:
        changed = False
        for mod in modules.values():
            for stmt in mod.tree.body:
                if isinstance(stmt, (ast.Import, ast.ImportFrom)):
                    continue
                bound = {n for n in _bound_names(stmt) if not n.startswith("__")}
                if not bound or all((mod.name, n) in removed for n in bound):
                    continue
                names, attrs = _references(stmt)
                hit = False
                for n in names - bound:
                    o = _origin(modules, bindings, mod.name, n)
                    if o is not None and o in removed:
                        hit = True
                        break
                # An attribute read (module.attr, self.attr) is matched by name alone: a
                # false positive only removes more, never less.
                if hit or attrs & removed_names:
                    new = {(mod.name, n) for n in bound} - removed
                    if new:
                        removed |= new
                        removed_names |= {n for _, n in new}
                        changed = True
    return removed, modules


def _getattr_source(module: str, names, exercise_id: str) -> str:
    listed = ", ".join(repr(n) for n in sorted(names))
    why = (f"is not available in exercise {exercise_id}: this exercise grades your own "
           "version (lmlib code that computes it is left out while grading), so write it "
           "yourself")
    return (
        f"\n\n_LMLIB_REMOVED = frozenset({{{listed}}})\n\n\n"
        "def __getattr__(name):\n"
        "    if name in _LMLIB_REMOVED:\n"
        f"        raise ImportError({module!r} + '.' + name + ' ' + {why!r})\n"
        f"    raise AttributeError('module ' + {module!r} + ' has no attribute ' + repr(name))\n")


def _transform(mod: Module, removed, modules, bindings, exercise_id: str) -> str:
    body, lost = [], set()
    for stmt in mod.tree.body:
        if isinstance(stmt, (ast.Import, ast.ImportFrom)):
            keep = []
            for a in stmt.names:
                bound = (a.asname or a.name).split(".")[0]
                o = None
                if isinstance(stmt, ast.ImportFrom) and a.name != "*":
                    o = _origin(modules, bindings, mod.name, bound)
                if o is not None and o in removed:
                    lost.add(bound)
                else:
                    keep.append(a)
            if keep:
                stmt.names = keep
                body.append(stmt)
            continue
        bound = {n for n in _bound_names(stmt) if not n.startswith("__")}
        if bound and any((mod.name, n) in removed for n in bound):
            lost |= bound
            continue
        body.append(stmt)
    gone = {n for m, n in removed if m == mod.name} | lost
    # __all__ may list removed names (``from lmlib import *`` would then fail).
    for stmt in body:
        if isinstance(stmt, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__"
                                                for t in stmt.targets) \
                and isinstance(stmt.value, (ast.List, ast.Tuple)):
            stmt.value.elts = [e for e in stmt.value.elts
                               if not (isinstance(e, ast.Constant) and e.value in gone)]
    tree = ast.Module(body=body, type_ignores=[])
    text = ast.unparse(tree) + "\n"
    if gone and not any(isinstance(s, ast.FunctionDef) and s.name == "__getattr__" for s in body):
        text += _getattr_source(mod.name, gone, exercise_id)
    return text


class View(NamedTuple):
    exercise: str
    files: dict          # relative path (str) -> bytes
    removed: frozenset   # dotted names removed


def build_view(exercise) -> View:
    """The student view of lmlib for ``exercise`` (an :class:`~lmlib.grading.spec.Exercise`)."""
    removed, modules = removed_definitions(exercise.functions, exercise.forbidden)
    bindings = _bindings(modules)
    files = {}
    for mod in modules.values():
        files[str(mod.rel)] = _transform(mod, removed, modules, bindings,
                                         exercise.id).encode("utf-8")
    # Package data (lmlib/data/*.json ...): copied as is; nothing under grading/.
    for path in sorted(LMLIB_DIR.rglob("*")):
        rel = path.relative_to(LMLIB_DIR.parent)
        if not path.is_file() or path.suffix in (".py", ".pyc") or SKIP_DIRS & set(rel.parts):
            continue
        files[str(rel)] = path.read_bytes()
    return View(exercise.id, files, frozenset(f"{m}.{n}" for m, n in removed))


_CACHE: dict = {}


def view_for(exercise) -> View:
    """:func:`build_view`, cached per exercise (and its forbidden list) in this process."""
    key = (exercise.id, tuple(exercise.functions), tuple(exercise.forbidden))
    if key not in _CACHE:
        _CACHE[key] = build_view(exercise)
    return _CACHE[key]


def write_view(view: View, root: Path) -> None:
    """Write ``view`` as ``root/lmlib/...`` (replacing whatever ``root/lmlib`` held)."""
    root = Path(root)
    target = root / "lmlib"
    staging = root / ".lmlib-next"
    shutil.rmtree(staging, ignore_errors=True)
    for rel, data in view.files.items():
        path = staging / Path(rel).relative_to("lmlib")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    for p in [staging, *staging.rglob("*")]:
        p.chmod(0o755 if p.is_dir() else 0o644)
    shutil.rmtree(target, ignore_errors=True)
    staging.rename(target)
