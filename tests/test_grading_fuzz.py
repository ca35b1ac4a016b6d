"""No answer a student can give turns into a grader error, and raising everywhere earns nothing.

Every test of every registered exercise (ex09 and later included: the exercises are
read from the registry, the answers from ``solutions/``) is fed answers that a
careless or hostile student's function can return across the sandbox: ``None``, NaN,
infinity, text, dicts, empty and ragged lists, tuples one item short or long, arrays
with an extra axis or transposed, and the solution's own answer with each of these
substitutions made inside it (so that the tests' deeper checks are reached, too).
Each must come out as a pass or a fail with a message: never a "grader error" (an
exception in the test's own code), and never an exception out of the runner.

The tests run in-process (``tests/mutants/_harness.LocalStudent`` and a wrapper
that rewrites its answers); the values are the plain data the sandbox would send.
"""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import numpy as np
import pytest
from mutants._harness import LocalStudent, graded_source

from lmgrade.exercises import EXERCISES
from lmgrade.runner import ExerciseResult, format_table, run_tests
from lmgrade.spec import SandboxError, StudentError

ROOT = Path(__file__).resolve().parents[1]
IDS = sorted(EXERCISES)


def _map_numbers(value, fn):
    """``value`` with every number (in lists, tuples, dicts and arrays) replaced by ``fn(x)``."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf":
            return np.vectorize(fn, otypes=[object])(value).astype(float) if value.size else value
        return value
    if isinstance(value, (list, tuple)):
        return type(value)(_map_numbers(v, fn) for v in value)
    if isinstance(value, dict):
        return {k: _map_numbers(v, fn) for k, v in value.items()}
    if isinstance(value, (bool, np.bool_)) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return fn(value)
    return value


def _map_arrays(value, fn):
    """``value`` with every array (and list of numbers) replaced by ``fn(array)``."""
    if isinstance(value, np.ndarray):
        return fn(value)
    if isinstance(value, dict):
        return {k: _map_arrays(v, fn) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is not None and arr.ndim >= 1 and arr.dtype.kind == "f" and arr.size:
            return fn(arr)
        return type(value)(_map_arrays(v, fn) for v in value)
    return value


def _first_to(value, new):
    """The first item of a tuple or list answer replaced (the others kept), else ``new``."""
    if isinstance(value, (list, tuple)) and value:
        return type(value)([new, *value[1:]])
    if isinstance(value, dict) and value:
        key = next(iter(value))
        return {**value, key: new}
    return new


#: name -> rewrite of the solution's answer.  Constants ignore the answer.
REWRITES = {
    "None": lambda v: None,
    "nan": lambda v: float("nan"),
    "inf": lambda v: float("inf"),
    "text": lambda v: "not a number",
    "dict": lambda v: {"answer": 1.0},
    "empty list": lambda v: [],
    "ragged list": lambda v: [[1.0, 2.0], [3.0]],
    "deeply nested": lambda v: [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1.0]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]],
    "zero": lambda v: 0,
    "minus one": lambda v: -1,
    "huge int": lambda v: 10**400,
    "true": lambda v: True,
    "tuple of Nones": lambda v: (None,) * (len(v) if isinstance(v, (list, tuple)) else 2),
    "one item short": lambda v: v[:-1] if isinstance(v, (list, tuple)) and v else (),
    "one item more": lambda v: (tuple(v) + (0.0,)) if isinstance(v, (list, tuple)) else (v, 0.0),
    "numbers to NaN": lambda v: _map_numbers(v, lambda x: float("nan")),
    "numbers to inf": lambda v: _map_numbers(v, lambda x: float("inf")),
    "numbers to 1e300": lambda v: _map_numbers(v, lambda x: 1e300),
    "numbers to 1e308": lambda v: _map_numbers(v, lambda x: 1e308),     # overflows when scaled
    "numbers to 1e-320": lambda v: _map_numbers(v, lambda x: 1e-320),   # subnormal
    "numbers negated": lambda v: _map_numbers(v, lambda x: -x),
    "numbers to 0": lambda v: _map_numbers(v, lambda x: 0),
    "extra axis": lambda v: _map_arrays(v, lambda a: a[None]),
    "transposed": lambda v: _map_arrays(v, lambda a: a.T if a.ndim > 1 else a[:, None]),
    "flattened": lambda v: _map_arrays(v, lambda a: a.reshape(-1)),
    "empty arrays": lambda v: _map_arrays(v, lambda a: np.zeros((0,) + a.shape[1:])),
    "first item None": lambda v: _first_to(v, None),
    "first item text": lambda v: _first_to(v, "x"),
    "first item NaN": lambda v: _first_to(v, float("nan")),
}


class RewritingStudent:
    """The solution's functions, each answer rewritten before the test sees it."""

    crashed = False

    def __init__(self, base: LocalStudent, rewrite, cache: dict):
        self._base, self._rewrite, self._cache = base, rewrite, cache

    def has(self, name):
        return self._base.has(name)

    def _answer(self, key, compute):
        try:
            k = pickle.dumps(key)
        except Exception:  # noqa: BLE001 - unpicklable arguments: no cache
            return compute()
        if k not in self._cache:
            try:
                self._cache[k] = ("ok", compute())
            except StudentError as err:
                self._cache[k] = ("raise", err)
        kind, value = self._cache[k]
        if kind == "raise":
            raise value
        return self._rewrite(copy.deepcopy(value))

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        base = getattr(self._base, name)
        return lambda *a, **kw: self._answer((name, a, kw), lambda: base(*a, **kw))

    def call(self, name, *args, attrs=(), **kw):
        return self._answer(("call", name, args, tuple(attrs), kw),
                            lambda: self._base.call(name, *args, attrs=attrs, **kw))

    def evaluate_symbolic(self, name, values, *args, **kw):
        return self._answer(("symbolic", name, values, args, kw),
                            lambda: self._base.evaluate_symbolic(name, values, *args, **kw))


class RaisingStudent:
    """Every function raises ``error`` (a StudentError or a SandboxError), whatever it is asked."""

    crashed = False

    def __init__(self, error):
        self._error = error

    def has(self, name):
        return True

    def _raise(self, *args, **kw):
        raise self._error

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return self._raise

    call = evaluate_symbolic = _raise


def built_in(exercise) -> list:
    """The exercise's own tests (not an instructor's hidden ones another test file loaded)."""
    return [t for t in exercise.tests
            if getattr(t.func, "__module__", "").startswith("lmgrade.exercises.ex")]


@pytest.fixture(scope="module")
def solutions():
    """A LocalStudent per exercise, from its solution notebook, and an answer cache."""
    out = {}
    for ex_id in IDS:
        nb = ROOT / "solutions" / EXERCISES[ex_id].notebook
        out[ex_id] = (LocalStudent.from_source(graded_source(nb)), {})
    return out


def _check(exercise, results):
    broken = {r.name: r.message for r in results if r.grader_error}
    assert not broken, broken
    assert len(results) == len(built_in(exercise))
    for r in results:
        assert r.passed or r.message.strip(), f"{r.name} failed without a message"
    # The table (the notebook's check and feedback.txt) can always be printed.
    table = format_table(ExerciseResult(exercise.id, exercise.title, tests=results))
    assert table.splitlines()[-1].startswith("Score:")


@pytest.mark.parametrize("ex_id", IDS)
def test_every_test_survives_every_rewritten_answer(solutions, ex_id):
    exercise = EXERCISES[ex_id]
    base, cache = solutions[ex_id]
    for label, rewrite in REWRITES.items():
        student = RewritingStudent(base, rewrite, cache)
        try:
            results = run_tests(exercise, student, tests=built_in(exercise))
        except BaseException as exc:  # noqa: BLE001
            pytest.fail(f"{label}: the runner raised {type(exc).__name__}: {exc}")
        try:
            _check(exercise, results)
        except AssertionError as exc:
            raise AssertionError(f"answers rewritten as {label!r}: {exc}") from None


@pytest.mark.parametrize("ex_id", IDS)
@pytest.mark.parametrize("error", [
    StudentError("ValueError", "raised for every input"),
    StudentError("TypeError", "unsupported operand"),
    StudentError("NotImplementedError", "write this function"),
    SandboxError("the worker process crashed"),
], ids=["ValueError", "TypeError", "NotImplementedError", "SandboxError"])
def test_raising_everywhere_earns_nothing(ex_id, error):
    """A submission whose every function raises (ValueError included) scores 0 in every exercise.

    Before the ``requires`` rule, the tests that check a ValueError paid on their own:
    such a submission scored 10/106 over the eight exercises.
    """
    exercise = EXERCISES[ex_id]
    results = run_tests(exercise, RaisingStudent(error), tests=built_in(exercise))
    _check(exercise, results)
    passed = [r.name for r in results if r.passed]
    assert not passed and sum(r.score for r in results) == 0, passed


def test_requires_names_tests_of_the_same_exercise_and_every_raise_test_has_one():
    """Every test whose only check is a raise (its source calls expect_raises and no value
    check) names the value tests it needs; every required name is a test of the exercise."""
    import inspect

    value_checks = ("expect_close", "expect_true", "_compare", "_check", "as_scalar",
                    "as_int", "as_result_array", "unpack", "expect_spd", "_call")
    for exercise in EXERCISES.values():
        names = {t.name for t in exercise.tests}
        for t in built_in(exercise):
            assert set(t.requires) <= names - {t.name}, (exercise.id, t.name, t.requires)
            src = inspect.getsource(t.func)
            body = src.split('"""')[-1] if src.count('"""') >= 2 else src
            if "expect_raises" in body and not any(v in body for v in value_checks):
                assert t.requires, f"{exercise.id} {t.name} checks only a raise: add requires="


def test_no_built_in_test_is_hidden():
    """Students see every built-in test in their check; 'hidden' means the instructor's folder."""
    hidden = [(e.id, t.name) for e in EXERCISES.values() for t in built_in(e) if t.hidden]
    assert not hidden, hidden
