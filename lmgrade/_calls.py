"""What happens on the student's side of a call: run the function, make its result plain.

This module is imported by the sandbox worker (before any student code runs) and by
the in-process check, so both deliver results the same way: through
:mod:`lmgrade.codec`.  It must not import the exercises or the grader: the
worker process never holds a test or an expected value.
"""

from __future__ import annotations

import copy
import inspect
import sys
import traceback
import types

from . import codec

MAX_MESSAGE = 2000


def error_dict(kind: str, message: str, tb: str = "") -> dict:
    return {"kind": str(kind), "message": str(message)[:MAX_MESSAGE], "traceback": str(tb)}


def describe_exception(exc: BaseException, is_student_file) -> dict:
    """``exc`` as plain data, its traceback trimmed to frames of the student's code."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if is_student_file(f.filename)]
    if isinstance(exc, SyntaxError) and exc.filename and is_student_file(exc.filename):
        tb = "".join(traceback.format_exception_only(type(exc), exc))
    else:
        tb = "".join(traceback.format_list(frames)) if frames else ""
        tb += "".join(traceback.format_exception_only(type(exc), exc))
    try:
        message = str(exc)
    except BaseException:  # a student exception whose __str__ itself fails
        message = "<the exception's message could not be shown>"
    return error_dict(type(exc).__name__, message, tb[-4000:])


def _required(sig) -> list:
    """Names of the parameters a caller must pass (no default, not ``*args``/``**kw``)."""
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD,
             inspect.Parameter.KEYWORD_ONLY)
    return [p.name for p in sig.parameters.values()
            if p.kind in kinds and p.default is inspect.Parameter.empty]


def defined_functions(namespace: dict, names) -> dict:
    """For each expected name: None if missing, else ``{"callable", "signature", "params"}``."""
    out = {}
    for name in names:
        obj = namespace.get(name)
        if obj is None:
            out[name] = None
            continue
        info = {"callable": callable(obj), "signature": None, "params": None, "required": None}
        if callable(obj):
            try:
                sig = inspect.signature(obj)
                info["signature"] = str(sig)
                info["params"] = [p.name for p in sig.parameters.values()]
                info["required"] = _required(sig)
            except (TypeError, ValueError):
                pass
        out[name] = info
    return out


# The node types a symbolic answer may use: sympy's class names (and the SymPy
# singletons) that :func:`from_tree` rebuilds.  Anything else is refused.
_FUNCTIONS = ("sin", "cos", "tan", "cot", "sec", "csc", "asin", "acos", "atan", "atan2",
              "sinh", "cosh", "tanh", "exp", "log", "Abs", "sign", "sqrt")
_OPERATORS = ("Add", "Mul", "Pow")
_CONSTANTS = ("Pi", "Exp1", "ImaginaryUnit", "Zero", "One", "NegativeOne", "Half")
MAX_TREE_NODES = 20000


def to_tree(expr, _count=None) -> list:
    """A sympy expression or Matrix as plain data: nested ``[kind, ...]`` lists.

    ``["Matrix", rows, cols, [entries]]``, ``["Symbol", name]``, ``["Integer", n]``,
    ``["Rational", p, q]``, ``["Float", repr]``, ``["Add"|"Mul"|"Pow"|func, args...]``,
    ``["Pi"]`` and the other singletons.  Runs on the student's side; the grader
    rebuilds the tree with :func:`from_tree` (no eval) and substitutes there.
    """
    import sympy

    count = _count if _count is not None else [0]
    count[0] += 1
    if count[0] > MAX_TREE_NODES:
        raise codec.CodecError(f"the expression has more than {MAX_TREE_NODES} nodes")
    if isinstance(expr, sympy.MatrixBase):
        rows, cols = expr.shape
        return ["Matrix", int(rows), int(cols), [to_tree(e, count) for e in expr]]
    if not isinstance(expr, sympy.Basic):
        raise codec.CodecError(f"expected a sympy Matrix or expression, got "
                               f"{type(expr).__name__}")
    if isinstance(expr, sympy.Symbol):
        return ["Symbol", str(expr.name)]
    if isinstance(expr, sympy.Integer):
        return ["Integer", str(int(expr))]
    if isinstance(expr, sympy.Rational):
        return ["Rational", str(int(expr.p)), str(int(expr.q))]
    if isinstance(expr, sympy.Float):
        return ["Float", repr(float(expr))]
    kind = type(expr).__name__
    if kind in _CONSTANTS:
        return [kind]
    if kind in _OPERATORS or kind in _FUNCTIONS:
        return [kind] + [to_tree(a, count) for a in expr.args]
    raise codec.CodecError(f"the expression uses {kind}, which the grader does not read "
                           f"(allowed: + * ** and {', '.join(_FUNCTIONS)})")


def from_tree(tree, symbols: dict, _count=None):
    """Rebuild :func:`to_tree`'s output with sympy; symbols are made by name, as real.

    Only whitelisted node kinds are built, each from its parts, so nothing the
    student sends is evaluated as code.  Raises :class:`codec.CodecError`.
    """
    import sympy

    count = _count if _count is not None else [0]
    count[0] += 1
    if count[0] > MAX_TREE_NODES:
        raise codec.CodecError(f"the expression has more than {MAX_TREE_NODES} nodes")
    if not isinstance(tree, list) or not tree or not isinstance(tree[0], str):
        raise codec.CodecError("malformed expression tree")
    kind, args = tree[0], tree[1:]
    try:
        if kind == "Matrix":
            rows, cols, entries = args
            if rows * cols != len(entries) or rows > 100 or cols > 100:
                raise codec.CodecError("malformed matrix")
            return sympy.Matrix(int(rows), int(cols),
                                [from_tree(e, symbols, count) for e in entries])
        if kind == "Symbol":
            name = str(args[0])
            if name not in symbols:
                symbols[name] = sympy.Symbol(name)
            return symbols[name]
        if kind == "Integer":
            return sympy.Integer(int(str(args[0])[:400]))
        if kind == "Rational":
            return sympy.Rational(int(str(args[0])[:400]), int(str(args[1])[:400]))
        if kind == "Float":
            return sympy.Float(float(args[0]))
        if kind in _CONSTANTS:
            return getattr(sympy.S, kind)
        parts = [from_tree(a, symbols, count) for a in args]
        if kind == "Add":
            return sympy.Add(*parts)
        if kind == "Mul":
            return sympy.Mul(*parts)
        if kind == "Pow":
            return sympy.Pow(*parts)
        if kind in _FUNCTIONS:
            return getattr(sympy, kind)(*parts)
    except codec.CodecError:
        raise
    except (TypeError, ValueError, IndexError, OverflowError) as exc:
        raise codec.CodecError(f"malformed expression tree ({kind}): {exc}") from None
    raise codec.CodecError(f"expression node {kind!r} is not allowed")


def substitute_tree(tree, subs: dict):
    """The tree's expression with its symbols replaced BY NAME by ``subs``, as floats."""
    import numpy as np

    symbols: dict = {}
    expr = from_tree(tree, symbols)
    unknown = sorted(set(symbols) - set(subs))
    if unknown:
        raise codec.CodecError(
            "the expression uses symbol(s) " + ", ".join(unknown) + " which are not among "
            "the expected names " + ", ".join(sorted(subs)))
    mapping = {sym: float(subs[name]) for name, sym in symbols.items()}
    value = expr.subs(mapping)
    import sympy

    try:
        if isinstance(value, sympy.MatrixBase):
            return np.array(value.evalf().tolist(), dtype=float)
        return np.array(float(value.evalf()))
    except (TypeError, ValueError) as exc:
        raise codec.CodecError(f"the substituted expression is not a real number: {exc}") from None


def _substitute(expr, subs: dict):
    """The in-process route (the notebook's check): the same tree, the same substitution."""
    return substitute_tree(codec.from_plain(codec.to_plain(to_tree(expr))), subs)


class MissingName(Exception):
    pass


def _same(a, b, depth: int = 0) -> bool:
    """Are two argument values (plain data, as the codec delivers them) equal, NaN equal to NaN?"""
    import numpy as np

    if depth > 64:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        try:
            return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
        except (TypeError, ValueError):
            return bool(np.all(a == b))
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (type(a) is type(b) and len(a) == len(b)
                and all(_same(x, y, depth + 1) for x, y in zip(a, b)))
    if isinstance(a, dict) or isinstance(b, dict):
        return (isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys()
                and all(_same(a[k], b[k], depth + 1) for k in a))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001 - a value whose comparison fails is not the same
        return False


def changed_argument(fn, before_args, before_kwargs, args, kwargs):
    """The name of the first argument that ``fn``'s call changed in place, or None.

    ``before_*`` are deep copies taken before the call, ``args``/``kwargs`` what was
    passed.  Positional arguments are named by ``fn``'s signature where it has one.
    """
    names = []
    try:
        params = [p for p in inspect.signature(fn).parameters.values()
                  if p.kind in (inspect.Parameter.POSITIONAL_ONLY,
                                inspect.Parameter.POSITIONAL_OR_KEYWORD)]
        names = [p.name for p in params]
    except (TypeError, ValueError):
        pass
    for k, (old, new) in enumerate(zip(before_args, args)):
        if not _same(old, new):
            return names[k] if k < len(names) else f"argument {k + 1}"
    for key, old in before_kwargs.items():
        if not _same(old, kwargs.get(key)):
            return str(key)
    return None


def perform(namespace: dict, name: str, args, kwargs, attrs=None, subs=None, check_obj=None,
            symbolic=False):
    """Call ``namespace[name](*args, **kwargs)``; returns ``("ok", plain)`` or ``("error", dict)``.

    ``attrs``: take these attributes of the returned object, as a dict.
    ``symbolic``: the result is a sympy expression: return it as a plain tree
    (:func:`to_tree`; the sandbox, where the grader substitutes).
    ``subs``: the result is a sympy expression; substitute these values by symbol name
    here (the in-process check), through the same tree.
    ``check_obj``: optional callable(obj) -> message or None, run on the function first
    (the in-process check uses it to spot lmlib's own function).

    A call that returns but has changed one of its arguments in place is an error of kind
    ``"ArgumentModified"`` whose message is the argument's name.
    """
    fn = namespace.get(name)
    if fn is None or not callable(fn):
        what = "is not defined" if fn is None else f"is a {type(fn).__name__}, not a function"
        return "error", error_dict(
            "MissingFunction",
            f"`{name}` {what} in the graded cells of your notebook "
            f"(was it renamed, or moved out of a cell marked `# graded`?)")
    if check_obj is not None:
        problem = check_obj(fn)
        if problem:
            return "error", error_dict("ForbiddenFunction", problem)
    try:
        # Inputs are never modified: a copy taken before the call is compared after it.
        before = copy.deepcopy((tuple(args), dict(kwargs)))
        result = fn(*args, **kwargs)
        changed = changed_argument(fn, before[0], before[1], args, kwargs)
        if changed is not None:
            # The runner words the failure and its hint (lmgrade.runner.modified_argument_message).
            return "error", error_dict("ArgumentModified", changed)
        if attrs is not None:
            result = {a: getattr(result, a) for a in attrs}
        if symbolic:
            result = to_tree(result)
        elif subs is not None:
            result = _substitute(result, subs)
    except codec.CodecError as exc:
        return "error", error_dict("BadReturnValue", f"`{name}` returned a value the grader "
                                   f"cannot read: {exc}")
    except BaseException as exc:  # noqa: BLE001 - SystemExit and the like are the student's too
        return "error", describe_exception(exc, _student_file_predicate())
    try:
        return "ok", codec.to_plain(result)
    except codec.CodecError as exc:
        return "error", error_dict("BadReturnValue", f"`{name}` returned a value the grader "
                                   f"cannot read: {exc}")
    except BaseException as exc:  # noqa: BLE001 - e.g. a student __float__ raising
        return "error", error_dict("BadReturnValue", f"`{name}` returned a value the grader "
                                   f"cannot read: {type(exc).__name__}: {exc}")


# Which frames of a traceback belong to the student: set by the worker (cell labels) or
# the in-process check (anything outside lmgrade and the Python installation).
_predicate = None


def set_student_file_predicate(pred) -> None:
    global _predicate
    _predicate = pred


def _student_file_predicate():
    return _predicate or (lambda filename: True)


def exec_cells(namespace: dict, cells) -> dict | None:
    """Run the graded cells ``[(filename, source), ...]`` in ``namespace``; error dict or None."""
    import linecache

    for filename, source in cells:
        linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
        try:
            code = compile(source, filename, "exec")
            exec(code, namespace)  # noqa: S102 - running the student's code is the point
        except BaseException as exc:  # noqa: BLE001
            return describe_exception(exc, _student_file_predicate())
    return None


def new_namespace() -> dict:
    """A fresh ``__main__``-like module namespace for the student's cells."""
    module = types.ModuleType("__main__")
    sys.modules["__main__"] = module
    return module.__dict__


def resolve(dotted: str):
    """The object named by a dotted path such as ``lmlib.ekf._update``, or None."""
    import importlib

    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def _is_lmlib_module(name: str) -> bool:
    return (name == "lmlib" or name.startswith("lmlib.")) and not name.startswith("lmgrade")
