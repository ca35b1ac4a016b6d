"""How an exercise's tests are written: the contract between exercise authors and the grader.

An exercise module (``lmgrade/exercises/exNN_*.py``) declares one
:class:`Exercise` and registers its tests with :meth:`Exercise.test`::

    EXERCISE = Exercise(
        id="ex03", notebook="ex03_ekf_update.ipynb", title="The EKF landmark update",
        functions=("ekf_update",),
        forbidden=("lmlib.ekf_update", "lmlib.ekf.ekf_update", "lmlib.ekf._update"),
    )

    @EXERCISE.test(points=2)
    def linear_gaussian_posterior(student):
        \"\"\"The update equals the exact posterior of a linearised model.\"\"\"
        rng = seeded("ex03.linear")
        ...                                   # build inputs with numpy
        got = student.ekf_update(mu, Sigma, pose, z, R)   # runs in the sandbox
        want = lmlib.ekf_update(mu, Sigma, pose, z, R)    # runs here, in the grader
        expect_close(got[0], want[0], what="mu_new", inputs=dict(mu=mu, z=z))

A test passes when it returns, and fails with the message of the :class:`Failure`
it raises (the ``expect_*`` helpers raise it with the inputs, the expected and the
received values, and a hint).  ``student.<name>(...)`` calls the student's function
in a separate, resource-limited process; only plain numbers, strings, lists and
arrays cross, never objects, so nothing the student returns can pretend to be equal.

Rules every test follows (``tests/test_grading_fuzz.py`` and
``tests/test_grading_conventions.py`` check them):

* any answer (``None``, NaN, text, a wrong shape) ends in a pass or a :class:`Failure`
  with a message, never in an exception of the test's own code: convert the student's
  values with :func:`as_result_array` (or ``_checks.as_scalar`` / ``unpack``) first;
* a failure lists, in ``inputs=``, every argument needed to re-run the call, and checks
  causes before effects (``y`` before ``mu_new``), so that the hint names the cause;
* a test that only checks that bad input raises declares ``requires=`` (the value
  tests of the same function): raising for everything must earn nothing;
* built-in tests are public (no ``hidden=True``): students see all of them in their
  check; ``hidden`` is for the instructor's ``--hidden`` folder.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


class Failure(AssertionError):
    """A test's verdict that the student's code is wrong; its message is shown to the student."""


@dataclass(frozen=True)
class GradedTest:
    """One test: ``func(student)`` passes by returning, fails by raising :class:`Failure`.

    It earns ``points`` only if every test named in ``requires`` passed too.
    """

    exercise: str
    name: str
    points: float
    func: Callable
    hidden: bool = False
    timeout: float = 10.0
    doc: str = ""
    requires: tuple = ()
    why: str = ""


@dataclass
class Exercise:
    """An exercise: its notebook, the functions it grades, and its tests.

    Attributes
    ----------
    id : str
        ``"ex01"`` ... ``"ex08"``: the gradebook column.
    notebook : str
        File name of the notebook in ``exercises/`` and ``solutions/``.
    title : str
    functions : tuple of str
        Names the student must define; the grader reports each one missing.
    forbidden : tuple of str
        Dotted names of lmlib objects the student may not call in this exercise
        (lmlib's own versions of the graded functions); they are removed from the
        sandbox before the student's code runs.
    """

    id: str
    notebook: str
    title: str
    functions: tuple
    forbidden: tuple = ()
    tests: list = field(default_factory=list)

    def test(self, points: float, *, requires=(), why: str = "", hidden: bool = False,
             timeout: float = 10.0):
        """Decorator: register ``func(student)`` as a test worth ``points``.

        Parameters
        ----------
        points : float
        requires : tuple of str
            Names of other tests of this exercise that must pass for this one to pay.
            A test that only checks that bad input raises ``ValueError`` requires the
            value tests of the same function: a function that raises for every input
            passes it alone, and must not earn its points (the runner applies this).
        why : str
            Why the points wait for ``requires``, shown when they are withheld (e.g.
            :data:`BAD_INPUT` for a test that only checks that bad input raises).
        hidden : bool
            Only for the instructor's ``--hidden`` test files (:func:`load_hidden`
            marks every test they add hidden anyway).  Built-in tests are never hidden:
            they are public, and students see all of them in the notebook's check.
        timeout : float
            Default wall-clock seconds for the test.
        """
        if isinstance(requires, str):
            requires = (requires,)

        def register(func):
            self.tests.append(GradedTest(self.id, func.__name__, float(points), func, hidden,
                                         float(timeout), (func.__doc__ or "").strip(),
                                         tuple(requires), str(why)))
            return func

        return register

    @property
    def max_score(self) -> float:
        return float(sum(t.points for t in self.tests))


#: The ``why=`` of a test that only checks that bad input raises (it requires the value tests).
BAD_INPUT = "rejecting bad input counts once the function computes the right values"


def seeded(label: str) -> np.random.Generator:
    """A random generator seeded from a label, so each test draws the same inputs every run."""
    seed = int.from_bytes(hashlib.sha256(label.encode()).digest()[:8], "little")
    return np.random.default_rng(seed)


#: Significant digits of the numbers in feedback: enough to re-run a case (the tests'
#: knife edges sit at relative margins of 1e-6 and more), short enough to read.
INPUT_DIGITS = 10
VALUE_DIGITS = 8
_MAX_ITEMS = 2000


def _number(x, digits: int) -> str:
    x = float(x)
    if x != x:
        return "nan"
    if x in (float("inf"), float("-inf")):
        return "inf" if x > 0 else "-inf"
    return repr(float(f"{x:.{digits}g}"))


def _literal(value, digits: int, depth: int = 0) -> str:
    if depth > 12:
        return "..."
    if value is None or isinstance(value, (bool, np.bool_)):
        return repr(None if value is None else bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return _number(value, digits)
    if isinstance(value, (complex, np.complexfloating)):
        return repr(complex(value))
    if isinstance(value, str):
        return repr(value if len(value) <= 200 else value[:200] + "...")
    if isinstance(value, np.ndarray):
        if value.size > _MAX_ITEMS:
            return f"<array of shape {value.shape}, {value.dtype}>"
        if value.ndim == 0:
            return _literal(value[()], digits, depth + 1)
        return _literal(list(value), digits, depth + 1)
    if isinstance(value, (list, tuple)):
        items = list(value)
        shown = [_literal(v, digits, depth + 1) for v in items[:_MAX_ITEMS]]
        if len(items) > _MAX_ITEMS:
            shown.append(f"... ({len(items)} items)")
        if isinstance(value, tuple):
            return "(" + ", ".join(shown) + ("," if len(shown) == 1 else "") + ")"
        return "[" + ", ".join(shown) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_literal(k, digits, depth + 1)}: {_literal(v, digits, depth + 1)}"
                               for k, v in list(value.items())[:_MAX_ITEMS]) + "}"
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a hostile __repr__
        return f"<a value of type {type(value).__name__}>"
    return text if len(text) <= 200 else text[:200] + "..."


def show(value, digits: int = VALUE_DIGITS) -> str:
    """``value`` as a Python literal for feedback: ints as ints, floats to ``digits``
    significant digits, arrays as nested lists (no ``array(...)``); never raises."""
    try:
        return _literal(value, digits)
    except Exception:  # noqa: BLE001 - feedback must never turn into a grader error
        return f"<a value of type {type(value).__name__}>"


_fmt = show


def _describe_inputs(inputs) -> str:
    """The ``inputs:`` line(s) of a failure: every argument needed to re-run the case."""
    if not inputs:
        return ""
    parts = [f"{k}={show(v, INPUT_DIGITS)}" for k, v in inputs.items()]
    if sum(len(p) + 2 for p in parts) <= 110:
        return "\n  inputs: " + ", ".join(parts)
    return "\n  inputs:" + "".join(f"\n    {p}" for p in parts)


def _not_numbers(got, depth: int = 0) -> bool:
    """True when ``got`` holds something other than numbers (None, text, a dict...)."""
    if depth > 32:
        return True
    if isinstance(got, np.ndarray):
        return got.dtype.kind not in "biuf"
    if isinstance(got, (list, tuple)):
        return any(_not_numbers(v, depth + 1) for v in got)
    return not isinstance(got, (int, float, np.integer, np.floating, np.bool_))


def as_result_array(got, what: str, shape=None, inputs=None, allow_inf: bool = False) -> np.ndarray:
    """The student's value as a float array of ``shape``, or a :class:`Failure` saying why not.

    Numbers, lists of numbers and numeric arrays only: ``None``, text and dicts are
    refused by name (``numpy.asarray`` would turn ``None`` into NaN and ``"1.5"``
    into 1.5); NaN always, and infinity unless ``allow_inf``, fail.
    """
    arr = None
    if not _not_numbers(got):
        try:
            arr = np.asarray(got, dtype=float)
        except (TypeError, ValueError, OverflowError):
            arr = None
    if arr is None:
        kind = type(got).__name__
        raise Failure(f"{what}: expected numbers, got {show(got)} (a {kind})"
                      f"{_describe_inputs(inputs)}") from None
    if shape is not None and arr.shape != tuple(shape):
        raise Failure(f"{what}: expected shape {tuple(shape)}, got shape {arr.shape}"
                      f"{_describe_inputs(inputs)}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if np.any(bad):
        what_bad = "NaN" if allow_inf else "NaN or infinity"
        raise Failure(f"{what}: contains {what_bad}: {show(arr)}{_describe_inputs(inputs)}")
    return arr


def _int_like(arr: np.ndarray, expected):
    """``arr`` as ints when the expected values are ints (counts, labels) and it is whole."""
    if np.asarray(expected).dtype.kind not in "iu":
        return arr
    if arr.size and not (np.all(np.isfinite(arr)) and np.all(arr == np.round(arr))
                         and np.max(np.abs(arr)) < 2.0**53):
        return arr
    return arr.astype(np.int64)


def expect_close(got, expected, *, what: str, inputs=None, atol: float = 1e-8,
                 rtol: float = 1e-6, hint: str | None = None) -> None:
    """Fail unless ``got`` has ``expected``'s shape and matches it within ``atol + rtol |expected|``."""
    want = np.asarray(expected, dtype=float)
    arr = as_result_array(got, what, want.shape, inputs)
    if not np.allclose(arr, want, atol=atol, rtol=rtol):
        diff = np.max(np.abs(arr - want)) if arr.size else 0.0
        msg = (f"{what}: expected {show(_int_like(want, expected))}, got "
               f"{show(_int_like(arr, expected))} (largest difference {diff:.3g})"
               + _describe_inputs(inputs))
        if hint:
            msg += f"\n  hint: {hint}"
        raise Failure(msg)


def expect_true(condition: bool, message: str, *, inputs=None, hint: str | None = None) -> None:
    """Fail with ``message`` unless ``condition`` (a plain bool computed in the grader) holds."""
    if not bool(condition):
        msg = message + _describe_inputs(inputs)
        if hint:
            msg += f"\n  hint: {hint}"
        raise Failure(msg)


class StudentError(Exception):
    """The student's function raised an exception in the sandbox.

    ``kind`` is the exception's type name (e.g. ``"ValueError"``), ``message`` its
    text and ``traceback`` the student-side traceback, trimmed to the student's code.
    A test that expects an error catches this; an uncaught one fails the test with
    the student's traceback as feedback.
    """

    def __init__(self, kind: str, message: str, traceback: str = ""):
        super().__init__(f"{kind}: {message}")
        self.kind, self.message, self.traceback = kind, message, traceback


def expect_raises(call: Callable, kind: str, *, what: str, inputs=None,
                  hint: str | None = None) -> StudentError:
    """Fail unless ``call()`` (a student call) raises an exception of type name ``kind``."""
    try:
        got = call()
    except StudentError as err:
        if err.kind in ("NotImplementedError", "ArgumentModified") and kind != err.kind:
            raise                       # the runner says "not implemented yet" (or "changed
            #                             its argument"), as elsewhere
        if err.kind != kind:
            raise Failure(f"{what}: expected {kind}, got {err.kind}: {err.message}"
                          + _describe_inputs(inputs) + (f"\n  hint: {hint}" if hint else "")
                          ) from None
        return err
    raise Failure(f"{what}: expected {kind}, but the call returned {show(got)}"
                  + _describe_inputs(inputs) + (f"\n  hint: {hint}" if hint else ""))


class SandboxError(Exception):
    """The sandbox could not answer: the worker timed out, crashed, or sent garbage.

    Distinct from :class:`StudentError` (the student's function raised) so that
    :func:`expect_raises` never mistakes a crash for the expected exception.  The
    runner fails the test with ``reason`` and starts a fresh worker for the next test.
    """

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


# The ``student`` object a test receives (sandboxed when grading, in-process in the
# notebook's check cell) offers:
#
#   student.<name>(*args, **kwargs)            call the student's function ``name``
#   student.call(name, *args, attrs=None, **kwargs)
#       ``attrs=("means", "covs")``: return ``{attr: getattr(result, attr)}`` as plain data
#   student.evaluate_symbolic(name, subs, *args)
#       ``name(*args)`` returns a sympy Matrix or expression; its symbols are replaced by
#       ``subs[symbol.name]`` (floats) in the worker, and a float array comes back
#   student.has(name)                           is ``name`` defined and callable?
#
# Arguments and results cross as plain data only (see lmgrade.codec): numbers,
# strings, bools, None, lists, tuples, dicts with str keys, numpy arrays.
