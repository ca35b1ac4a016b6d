"""The student view of lmlib: only what an exercise's student may call.

The sandboxed worker imports lmlib from a copy that this module writes, never from
the repository or site-packages.  The primary rule is an allow-list
(:mod:`lmgrade.allowed`): for exercise ``exNN`` the view holds

* the public lmlib names the exercise allows (functions of earlier exercises that
  its notebook and solution import), and
* by closure over the source (:func:`allowed_closure`), every definition they
  refer to: their private helpers, constants, result types, through imports,
  re-exports, module attributes (``sensor._inverse``) and lazy imports,

and nothing else of lmlib: no other public function, no private kernel of an asked
function (``association._innovations``, ``jacobians._H``, ``gating._d2_2x2`` and
``sensor._inverse`` were routes to ex06, ex02, ex04 and ex01), no labs, no package
data, no ``lmgrade``.  A second line of defence cuts, even from the closure,

* the functions the exercise asks for and every entry of its ``forbidden`` list,
  every definition that bears an asked function's name, every function that returns
  an asked function's value on probe inputs (:func:`computing_routes`), the compiled
  kernels (``ALWAYS_REMOVED``), and by closure whatever refers to those
  (:func:`removed_definitions`);

an allow-list that needs one of these is refused (:func:`build_view` raises), as is
one that names an asked function.

This is a transformation of the source (``ast``), not an unbinding in loaded
modules: the removed code is absent from the files the worker can read.  Every
module is written, those with nothing kept as stubs, with a module ``__getattr__``
so that ``from lmlib import ekf_update`` fails with an ImportError that says why
(asked in this exercise, or not on its allow-list).  ``tests/test_grading_attacks.py``
checks, for every exercise, that no callable left in the view returns the
reference value of an asked function on a probe input, and that each view holds
its allow-list only.
"""

from __future__ import annotations

import ast
import base64
import hashlib
import importlib.util
import json
import os
import shutil
import sys
from pathlib import Path
from typing import NamedTuple

LMLIB_DIR = Path(importlib.util.find_spec("lmlib").origin).resolve().parent
SKIP_DIRS = {"__pycache__"}
# Left out of every view: the compiled kernels re-implement the course's formulas on
# plain floats (wrap, the inverse model, H, d^2, the EKF step) under their own
# signatures, so probing cannot match them, and no exercise needs them.
ALWAYS_REMOVED = ("lmlib._compiled",)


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


# --- routes found by what they compute ------------------------------------------------

def probe_inputs(name: str) -> list:
    """Argument tuples on which lmlib's ``name`` is evaluated to find other routes to it."""
    import numpy as np

    pose = np.array([0.7, -0.4, 0.9])
    landmark = np.array([3.1, 2.2])
    z = np.array([2.5, 0.6])
    R = np.diag([0.04, 0.01])
    mu, Sigma = np.array([2.0, 1.7]), np.array([[0.3, 0.05], [0.05, 0.2]])
    means = np.array([[2.0, 1.7], [4.0, -1.0], [0.5, 3.0]])
    covs = np.array([Sigma, 0.5 * np.eye(2), np.eye(2)])
    table = {
        "wrap_angle": [(7.0,), (np.array([7.0, -4.0, 3.5]),)],
        "range_bearing": [(pose, landmark)],
        "inverse_range_bearing": [(pose, z)],
        "landmark_jacobian": [(pose, landmark)],
        "inverse_jacobians": [(pose, z)],
        "ekf_update": [(mu, Sigma, pose, z, R)],
        "mahalanobis2": [(np.array([0.3, -0.2]), Sigma)],
        "chi2_gate": [(0.95,), (0.95, 2)],
        "init_landmark": [(pose, z, R)],
        "innovations": [(pose, z, means, covs, R)],
        "associate": [(pose, z, means, covs, R, 9.21)],
        "fuse_gaussians": [(mu, Sigma, landmark, 0.5 * np.eye(2))],
        "difference_d2": [(mu, Sigma, landmark, 0.5 * np.eye(2))],
    }
    return table.get(name, [])


def _arrays(value) -> list:
    import numpy as np

    if isinstance(value, (tuple, list)) and not isinstance(value, np.ndarray):
        out = []
        for v in value:
            out += _arrays(v)
        return out
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return []
    return [arr]


def same_value(got, want) -> bool:
    """Does ``got`` hold ``want``'s main output (its first array) to round-off?"""
    import numpy as np

    ref = _arrays(want)
    if not ref:
        return False
    for arr in _arrays(got):
        if arr.shape == ref[0].shape and np.all(np.isfinite(arr)) and \
                np.allclose(arr, ref[0], rtol=1e-9, atol=1e-12):
            return True
    return False


def _required_count(fn) -> int | None:
    import inspect

    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    if any(p.kind == p.KEYWORD_ONLY and p.default is p.empty for p in sig.parameters.values()):
        return None
    return sum(1 for p in sig.parameters.values() if p.kind in kinds and p.default is p.empty)


def candidates(modules) -> list:
    """``(module name, attribute, function)`` for every function defined in ``modules``."""
    import inspect

    out = []
    for modname, module in modules:
        for attr, obj in sorted(vars(module).items()):
            fn = getattr(obj, "py_func", obj)          # a numba dispatcher's Python function
            if inspect.isfunction(fn) and fn.__module__ == modname:
                out.append((modname, attr, obj))
    return out


def computing_routes(functions, modules, reference) -> set:
    """Dotted names of functions in ``modules`` that return what ``reference``'s asked
    functions return, on their probe inputs (``reference``: the trusted lmlib).

    The probe inputs are numbers and arrays only (never a path), anything the candidates
    print is discarded, and they run in an empty temporary working directory: every public
    and private function of lmlib is called here, so one that writes a file named by its
    argument (``7.0``) must find nothing of the grader's there. tests/test_grading_attacks.py
    checks that building every view leaves lmlib's own files unchanged.
    """
    import contextlib
    import io
    import tempfile

    here = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="lmlib-probe-") as scratch, \
            contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        os.chdir(scratch)
        try:
            return _computing_routes(functions, modules, reference)
        finally:
            os.chdir(here)


def _computing_routes(functions, modules, reference) -> set:
    import copy
    import warnings

    found = set()
    for name in functions:
        ref = getattr(reference, name, None)
        inputs = probe_inputs(name)
        if ref is None or not inputs:
            continue
        wants = []
        for args in inputs:
            try:
                wants.append((args, ref(*copy.deepcopy(args))))
            except Exception:  # noqa: BLE001
                continue
        for modname, attr, fn in candidates(modules):
            fn = getattr(fn, "py_func", fn)       # probe a numba kernel without compiling it
            count = _required_count(fn)
            for args, want in wants:
                if count != len(args):
                    continue
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        got = fn(*copy.deepcopy(args))
                except Exception:  # noqa: BLE001 - a route must work on the probe
                    continue
                if same_value(got, want):
                    found.add(f"{modname}.{attr}")
    return found


def _lmlib_modules(skip=()) -> list:
    import importlib

    import lmlib

    out = []
    for mod in _modules().values():
        if mod.name.rsplit(".", 1)[-1] == "__main__":
            continue                    # a script: importing it would run it
        if mod.name in skip:
            continue                    # left out whole anyway
        try:
            out.append((mod.name, importlib.import_module(mod.name)))
        except Exception:  # noqa: BLE001 - a module that does not import is not a route
            continue
    return out, lmlib


def removed_definitions(functions, forbidden, modules=None, *, probe=True) -> tuple:
    """``(removed, modules)``: the set of ``(module, name)`` definitions cut from the view.

    Seeds: the asked functions, the ``forbidden`` names and (``probe``) every lmlib
    function that returns an asked function's value on its probe inputs
    (:func:`computing_routes`); then the closure over references.
    """
    modules = modules or _modules()
    bindings = _bindings(modules)
    removed = set()
    seeds = [f"lmlib.{f}" for f in functions] + list(forbidden) + list(ALWAYS_REMOVED)
    # Any definition that bears an asked function's name, in any module (a kernel
    # ``lmlib._compiled.landmark_jacobian``, a helper in a new module).
    for mod in modules.values():
        for stmt in mod.tree.body:
            if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) \
                    and stmt.name in functions:
                seeds.append(f"{mod.name}.{stmt.name}")
    if probe:
        loaded, reference = _lmlib_modules(skip=set(seeds) & set(modules))
        seeds += sorted(computing_routes(functions, loaded, reference))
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


# --- the allow-list: what the view holds ------------------------------------------------

def _local_imports(mod: Module, stmt) -> dict:
    """``{bound name: _Import}`` for imports inside a definition's body (lazy imports)."""
    table = {}
    for node in ast.walk(stmt):
        if isinstance(node, ast.ImportFrom) and node is not stmt:
            source = _absolute(mod, node.level, node.module)
            for a in node.names:
                if a.name != "*":
                    table[a.asname or a.name] = _Import(source, a.name)
        elif isinstance(node, ast.Import) and node is not stmt:
            for a in node.names:
                table[(a.asname or a.name).split(".")[0]] = _Import(a.asname and a.name
                                                                    or a.name.split(".")[0], None)
    return table


def _definitions(mod: Module) -> dict:
    """``{name: statement}`` of the module's own top-level definitions (not imports)."""
    out = {}
    for stmt in mod.tree.body:
        if isinstance(stmt, (ast.Import, ast.ImportFrom)):
            continue
        for n in _bound_names(stmt):
            out.setdefault(n, stmt)
    return out


def dependencies(modules, bindings, module: str, name: str) -> set:
    """``(module, name)`` definitions that ``module.name``'s statement refers to.

    Names read in the statement (its body, defaults, decorators and annotations),
    resolved through the module's imports (re-exports followed) and its own top-level
    definitions, attributes read on an lmlib module (``sensor._inverse``), and lazy
    imports inside the body.  A local variable that shadows a module-level name counts
    as a reference too: a false positive only keeps more, and the probe of
    :func:`removed_definitions` still cuts whatever computes an asked function.
    """
    mod = modules[module]
    stmt = _definitions(mod).get(name)
    if stmt is None:
        return set()
    own = _definitions(mod)
    lazy = _local_imports(mod, stmt)
    out = set()
    module_aliases = {}
    names, _attrs = _references(stmt)
    for n in names:
        imp = lazy.get(n) or bindings[mod.name].get(n)
        if imp is not None:
            if imp.name is None:
                if imp.module in modules:
                    module_aliases[n] = imp.module
                continue
            found = _origin(modules, bindings, imp.module, imp.name)
        elif n in own:
            found = (mod.name, n)
        else:
            continue                    # a builtin, a parameter, a third-party name
        if found is None:
            continue
        if found[1] is None:
            module_aliases[n] = found[0]
        else:
            out.add(found)
    # ``from . import sensor`` then ``sensor._inverse(...)``: the attribute is the reference.
    for node in ast.walk(stmt):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id in module_aliases:
            found = _origin(modules, bindings, module_aliases[node.value.id], node.attr)
            if found is not None and found[1] is not None:
                out.add(found)
    out.discard((module, name))
    return out


def allowed_closure(names, modules, bindings) -> set:
    """``(module, name)`` of every definition the public ``names`` need (them included)."""
    todo, kept = [], set()
    for name in names:
        found = _origin(modules, bindings, "lmlib", name)
        if found is None or found[1] is None or found[1] not in _definitions(modules[found[0]]):
            raise ValueError(f"allowed names must be definitions of lmlib's top level, "
                             f"got {name!r}")
        todo.append(found)
    while todo:
        item = todo.pop()
        if item in kept:
            continue
        kept.add(item)
        todo += sorted(dependencies(modules, bindings, *item) - kept)
    return kept


class View(NamedTuple):
    exercise: str
    files: dict          # relative path (str) -> bytes
    removed: frozenset   # dotted names of lmlib definitions left out
    kept: frozenset = frozenset()    # dotted names of lmlib definitions in the view


INSIDE = "/sandbox/view"     # where the sandbox shows the view (:mod:`.sandbox`)


def _bytecode(files: dict) -> dict:
    """Unchecked hash-based .pyc files for the view's sources.

    The view is read-only in the sandbox, so without these every worker would compile
    lmlib again (a few tenths of a second per exercise); compiled once here, they are
    written with the sources and loaded as they are.
    """
    import importlib.util
    from importlib._bootstrap_external import _code_to_hash_pyc

    out = {}
    for rel, data in files.items():
        if not rel.endswith(".py"):
            continue
        try:
            code = compile(data, f"{INSIDE}/{rel}", "exec", dont_inherit=True)
        except SyntaxError:
            continue
        pyc = importlib.util.cache_from_source(rel)
        out[pyc] = bytes(_code_to_hash_pyc(code, importlib.util.source_hash(data), False))
    return out


def _missing_source(module: str, asked: set, names, exercise_id: str, allowed) -> str:
    """A module ``__getattr__`` that says why each of ``names`` is not in the view."""
    offered = (f"only {', '.join(sorted(allowed))} of lmlib" if allowed
               else "nothing of lmlib")
    asked_why = (f"is not available in exercise {exercise_id}: this exercise grades your "
                 "own version (lmlib code that computes it is left out while grading), so "
                 "write it yourself")
    other_why = (f"is not available in exercise {exercise_id}: while grading, this "
                 f"exercise's code may use {offered} (and numpy, scipy, sympy)")
    return (
        f"\n\n_LMLIB_ASKED = frozenset({sorted(asked & set(names))!r})\n"
        f"_LMLIB_REMOVED = frozenset({sorted(names)!r})\n\n\n"
        "def __getattr__(name):\n"
        "    if name in _LMLIB_ASKED:\n"
        f"        raise ImportError({module!r} + '.' + name + ' ' + {asked_why!r})\n"
        "    if name in _LMLIB_REMOVED:\n"
        f"        raise ImportError({module!r} + '.' + name + ' ' + {other_why!r})\n"
        f"    raise AttributeError('module ' + {module!r} + ' has no attribute ' + repr(name))\n")


def _emit(mod: Module, kept, modules, bindings, asked: set, exercise_id: str, allowed) -> str:
    """The view's text of ``mod``: its docstring, the imports its kept definitions use,
    those definitions in their order, and a ``__getattr__`` naming what is left out."""
    body, lost = [], set()
    own = _definitions(mod)
    for i, stmt in enumerate(mod.tree.body):
        if i == 0 and isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            body.append(stmt)                                   # the docstring
            continue
        if isinstance(stmt, ast.ImportFrom) and stmt.module == "__future__":
            body.append(stmt)
            continue
        if isinstance(stmt, (ast.Import, ast.ImportFrom)):
            keep = []
            for a in stmt.names:
                bound = (a.asname or a.name).split(".")[0]
                imp = bindings[mod.name].get(bound)
                target = None
                if isinstance(stmt, ast.ImportFrom) and a.name != "*":
                    target = _absolute(mod, stmt.level, stmt.module)
                elif isinstance(stmt, ast.Import):
                    target = a.name
                if target is None or not (target == "lmlib" or target.startswith("lmlib.")):
                    keep.append(a)                               # stdlib, numpy, scipy
                    continue
                o = _origin(modules, bindings, mod.name, bound) if imp is not None else None
                if o is not None and (o in kept or (o[1] is None
                                                    and any(m == o[0] for m, _ in kept))):
                    keep.append(a)
                else:
                    lost.add(bound)
            if keep:
                stmt = ast.ImportFrom(stmt.module, keep, stmt.level) \
                    if isinstance(stmt, ast.ImportFrom) else ast.Import(keep)
                body.append(stmt)
            continue
        bound = {n for n in _bound_names(stmt) if not n.startswith("__")}
        if any(isinstance(t, ast.Name) and t.id == "__all__"
               for t in getattr(stmt, "targets", ())) and isinstance(stmt.value,
                                                                    (ast.List, ast.Tuple)):
            stmt.value.elts = [e for e in stmt.value.elts if isinstance(e, ast.Constant)
                               and (_origin(modules, bindings, mod.name, e.value) in kept)]
            body.append(stmt)
            continue
        if bound and all((mod.name, n) in kept for n in bound):
            body.append(stmt)
        elif not bound and isinstance(stmt, ast.Assign):
            body.append(stmt)                   # ``__version__ = ...``
        else:
            lost |= bound
    lost |= {n for n in own if (mod.name, n) not in kept and not n.startswith("__")}
    tree = ast.Module(body=body, type_ignores=[])
    text = ast.unparse(ast.fix_missing_locations(tree)) + "\n"
    if lost:
        text += _missing_source(mod.name, asked, lost, exercise_id, allowed)
    return text


def build_view(exercise) -> View:
    """The student view of lmlib for ``exercise`` (an :class:`~lmgrade.spec.Exercise`).

    Holds exactly the exercise's allowed names (:mod:`lmgrade.allowed`) and the
    definitions they need; a module with nothing kept is a stub whose attributes
    raise an ImportError that says why.

    Raises
    ------
    ValueError
        When the allow-list names an asked function, a name lmlib does not define, or
        a function that needs something that computes an asked function (the
        allow-list and the exercise contradict each other: fix the list).
    """
    from .allowed import allowed_for

    allowed = allowed_for(exercise)
    asked = set(exercise.functions)
    if asked & set(allowed):
        raise ValueError(f"the allow-list of {exercise.id} names what it asks for: "
                         f"{', '.join(sorted(asked & set(allowed)))}")
    modules = _modules()
    bindings = _bindings(modules)
    kept = allowed_closure(allowed, modules, bindings)
    # The second line: whatever computes an asked function (probed), and everything that
    # refers to it, is cut even when the allow-list's closure reached it.
    removed, _ = removed_definitions(exercise.functions, exercise.forbidden, modules)
    clash = kept & removed
    needed = {_origin(modules, bindings, "lmlib", n) for n in allowed}
    if clash & needed:
        raise ValueError(
            f"the allow-list of {exercise.id} names "
            f"{', '.join(sorted(n for _, n in clash & needed))}, which compute(s) or need(s) "
            f"{', '.join(sorted(f'{m}.{n}' for m, n in clash - needed) or ['an asked function'])}")
    kept -= removed
    files = {}
    for mod in modules.values():
        if mod.name.rsplit(".", 1)[-1] == "__main__":
            continue
        files[str(mod.rel)] = _emit(mod, kept, modules, bindings, asked, exercise.id,
                                    allowed).encode("utf-8")
    files.update(_bytecode(files))
    every = {(m.name, n) for m in modules.values() for n in _definitions(m)
             if not n.startswith("__") and not m.name.endswith("__main__")}
    return View(exercise.id, files, frozenset(f"{m}.{n}" for m, n in every - kept),
                frozenset(f"{m}.{n}" for m, n in kept))


_CACHE: dict = {}


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lmlib-grading" / "views"


def _source_key(exercise) -> str:
    """A digest of everything a view depends on: lmlib's sources, this module, the
    exercise's asked and forbidden names, the Python version."""
    h = hashlib.sha256()
    h.update(sys.version.encode())
    h.update(Path(__file__).read_bytes())
    h.update((Path(__file__).parent / "allowed.py").read_bytes())
    from .allowed import allowed_for

    h.update(json.dumps([exercise.id, list(exercise.functions), list(exercise.forbidden),
                         list(allowed_for(exercise))]).encode())
    for path in sorted(LMLIB_DIR.rglob("*")):
        rel = path.relative_to(LMLIB_DIR.parent)
        if path.is_file() and not SKIP_DIRS & set(rel.parts) and path.suffix != ".pyc":
            h.update(str(rel).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _load_cached(path: Path):
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return View(data["exercise"], {k: base64.b64decode(v) for k, v in data["files"].items()},
                    frozenset(data["removed"]), frozenset(data["kept"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _store_cached(path: Path, view: View) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"exercise": view.exercise, "removed": sorted(view.removed),
                                   "kept": sorted(view.kept),
                                   "files": {k: base64.b64encode(v).decode()
                                             for k, v in view.files.items()}}),
                       encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        pass                        # no cache: the view is simply built again next time


def view_for(exercise) -> View:
    """:func:`build_view`, cached per exercise in this process and on disk (in the
    grader user's cache folder, keyed by a digest of lmlib's sources: building a view
    probes lmlib's functions and takes about a second)."""
    from .allowed import allowed_for

    key = (exercise.id, tuple(exercise.functions), tuple(exercise.forbidden),
           allowed_for(exercise))
    if key not in _CACHE:
        digest = _source_key(exercise)
        path = _cache_dir() / f"{exercise.id}-{digest[:32]}.json"
        view = _load_cached(path)
        if view is None:
            view = build_view(exercise)
            _store_cached(path, view)
        _CACHE[key] = view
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
