"""An in-process stand-in for the grader's sandboxed student, for the exercise authors' tests.

It runs the ``graded`` cells of a notebook in a fresh namespace and exposes the
same calls as the sandbox proxy (``student.<name>(...)``, ``student.call``,
``student.evaluate_symbolic``), converting return values to plain data and the
student's exceptions to :class:`StudentError`.  It has none of the sandbox's
isolation: use it only on trusted code (the solutions and the mutants here).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from lmgrade._calls import changed_argument
from lmgrade.notebook import is_graded
from lmgrade.spec import Failure, StudentError


def graded_source(notebook: Path) -> str:
    """The concatenated source of the notebook's graded cells, as the grader picks them."""
    nb = json.loads(Path(notebook).read_text())
    parts = []
    for cell in nb["cells"]:
        if is_graded(cell):   # the grader's own rule: a `# graded` first line or the tag
            src = cell["source"]
            parts.append(src if isinstance(src, str) else "".join(src))
    return "\n\n".join(parts)


def _plain(value):
    """Plain data: numbers, strings, lists and arrays only, as the sandbox sends back."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if value is None or isinstance(value, str):
        return value
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return repr(value)


class LocalStudent:
    """Student functions from a namespace, called in-process with the proxy's interface."""

    crashed = False          # the runner asks; an in-process student never crashes a worker

    def __init__(self, namespace: dict):
        self._ns = namespace

    @classmethod
    def from_source(cls, source: str) -> LocalStudent:
        ns: dict = {"__name__": "student"}
        exec(compile(source, "<student>", "exec"), ns)
        return cls(ns)

    @classmethod
    def from_notebook(cls, notebook: Path, extra_source: str = "") -> LocalStudent:
        return cls.from_source(graded_source(notebook) + "\n\n" + extra_source)

    def has(self, name) -> bool:
        return callable(self._ns.get(name))

    def _function(self, name):
        fn = self._ns.get(name)
        if not callable(fn):
            raise Failure(f"function {name!r} is not defined")
        return fn

    def _run(self, name, args, kw):
        fn = self._function(name)
        args, kw = copy.deepcopy(args), copy.deepcopy(kw)     # the test's own values stay
        before = copy.deepcopy((args, kw))
        try:
            result = fn(*args, **kw)
        except Exception as err:  # the student's error, as the sandbox reports it
            raise StudentError(type(err).__name__, str(err)) from None
        changed = changed_argument(fn, before[0], before[1], args, kw)   # as the worker does
        if changed is not None:
            raise StudentError("ArgumentModified", changed)
        return result

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kw: _plain(self._run(name, args, kw))

    def call(self, name, *args, attrs=(), **kw):
        obj = self._run(name, args, kw)
        out = {}
        for attr in attrs:
            if not hasattr(obj, attr):
                raise Failure(f"{name} returned an object without attribute {attr!r}")
            out[attr] = _plain(getattr(obj, attr))
        return out

    def evaluate_symbolic(self, name, values, *args, **kw):
        import sympy

        expr = self._run(name, args, kw)
        if not isinstance(expr, sympy.MatrixBase):
            raise Failure(f"{name} must return a sympy Matrix, got {type(expr).__name__}")
        subs = {s: values[s.name] for s in expr.free_symbols if s.name in values}
        missing = sorted(s.name for s in expr.free_symbols if s.name not in values)
        if missing:
            raise Failure(f"{name}: the Matrix has symbols {missing} that are not among "
                          f"{sorted(values)}")
        return np.array(expr.subs(subs).evalf(), dtype=float)


def run_exercise(exercise, student) -> tuple[float, dict]:
    """Run every test of ``exercise`` against ``student`` with the grader's runner.

    Returns ``(score, {test: message or None})``: the same verdicts as the grader,
    ``requires`` included (a test whose required tests failed earns nothing).  A
    grader error (a test that broke on the student's answer) raises AssertionError.
    """
    from lmgrade.runner import run_tests

    results = run_tests(exercise, student)
    broken = {r.name: r.message for r in results if r.grader_error}
    assert not broken, f"grader errors: {broken}"
    return (float(sum(r.score for r in results)),
            {r.name: (None if r.passed else r.message) for r in results})
