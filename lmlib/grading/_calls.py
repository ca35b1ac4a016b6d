"""What happens on the student's side of a call: run the function, make its result plain.

This module is imported by the sandbox worker (before any student code runs) and by
the in-process check, so both deliver results the same way: through
:mod:`lmlib.grading.codec`.  It must not import the exercises or the grader: the
worker process never holds a test or an expected value.
"""

from __future__ import annotations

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


def _substitute(expr, subs: dict):
    """A sympy expression or Matrix with its symbols replaced BY NAME, as floats."""
    import numpy as np
    import sympy

    if not isinstance(expr, (sympy.Basic, sympy.MatrixBase)):
        raise codec.CodecError(f"expected a sympy Matrix or expression, got "
                               f"{type(expr).__name__}")
    by_name = {}
    for sym in expr.free_symbols:
        by_name.setdefault(sym.name, []).append(sym)
    unknown = sorted(set(by_name) - set(subs))
    if unknown:
        raise codec.CodecError(
            "the expression uses symbol(s) " + ", ".join(unknown) + " which are not among "
            "the expected names " + ", ".join(sorted(subs)))
    mapping = {sym: float(subs[name]) for name, syms in by_name.items() for sym in syms}
    value = expr.subs(mapping)
    try:
        if isinstance(value, sympy.MatrixBase):
            return np.array(value.evalf().tolist(), dtype=float)
        return np.array(float(value.evalf()))
    except (TypeError, ValueError) as exc:
        raise codec.CodecError(f"the substituted expression is not a real number: {exc}") from None


class MissingName(Exception):
    pass


def perform(namespace: dict, name: str, args, kwargs, attrs=None, subs=None, check_obj=None):
    """Call ``namespace[name](*args, **kwargs)``; returns ``("ok", plain)`` or ``("error", dict)``.

    ``attrs``: take these attributes of the returned object, as a dict.
    ``subs``: the result is a sympy expression; substitute these values by symbol name.
    ``check_obj``: optional callable(obj) -> message or None, run on the function first
    (the in-process check uses it to spot lmlib's own function).
    """
    fn = namespace.get(name)
    if fn is None or not callable(fn):
        what = "is not defined" if fn is None else f"is a {type(fn).__name__}, not a function"
        return "error", error_dict(
            "MissingFunction",
            f"`{name}` {what} in the graded cells of your notebook "
            f"(was it renamed, or moved out of a cell tagged `graded`?)")
    if check_obj is not None:
        problem = check_obj(fn)
        if problem:
            return "error", error_dict("ForbiddenFunction", problem)
    try:
        result = fn(*args, **kwargs)
        if attrs is not None:
            result = {a: getattr(result, a) for a in attrs}
        if subs is not None:
            result = _substitute(result, subs)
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
# the in-process check (anything outside lmlib.grading and the Python installation).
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
    return (name == "lmlib" or name.startswith("lmlib.")) and not name.startswith("lmlib.grading")


def remove_forbidden(dotted_names, exercise_id: str) -> list:
    """Delete lmlib's versions of the graded functions from every lmlib module.

    Every binding of a forbidden object in any ``lmlib.*`` module is removed (the
    same function is often re-exported: ``lmlib.wrap_angle`` is
    ``lmlib.angles.wrap_angle`` and ``lmlib.sensor.wrap_angle``), and each touched
    module gets a ``__getattr__`` so that ``from lmlib import wrap_angle`` fails with
    an ImportError that says why.  Returns the removed ``module.name`` strings.
    """
    import importlib

    targets = [obj for obj in (resolve(d) for d in dotted_names)
               if obj is not None and not isinstance(obj, types.ModuleType)]
    removed = []
    for modname, module in sorted(sys.modules.items()):
        if module is None or not _is_lmlib_module(modname):
            continue
        blocked = [k for k, v in vars(module).items()
                   if not k.startswith("__") and any(v is t for t in targets)]
        if not blocked:
            continue
        for k in blocked:
            delattr(module, k)
            removed.append(f"{modname}.{k}")
        previous = vars(module).get("__getattr__")

        def __getattr__(name, _mod=modname, _blocked=frozenset(blocked), _prev=previous):
            if name in _blocked:
                raise ImportError(
                    f"{_mod}.{name} is not available in exercise {exercise_id}: this exercise "
                    f"grades your own {name}, so write it yourself (lmlib's other functions "
                    f"may be used)")
            if _prev is not None:
                return _prev(name)
            raise AttributeError(f"module {_mod!r} has no attribute {name!r}")

        module.__getattr__ = __getattr__
    # importlib.reload would re-run the module and bring the functions back.
    real_reload = importlib.reload

    def reload(module):
        if _is_lmlib_module(getattr(module, "__name__", "")):
            raise ImportError(f"reloading {module.__name__} is not allowed while grading")
        return real_reload(module)

    importlib.reload = reload
    return removed
