"""How an exercise's tests are written: the contract between exercise authors and the grader.

An exercise module (``lmlib/grading/exercises/exNN_*.py``) declares one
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
    """One test: ``func(student)`` passes by returning, fails by raising :class:`Failure`."""

    exercise: str
    name: str
    points: float
    func: Callable
    hidden: bool = False
    timeout: float = 10.0
    doc: str = ""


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

    def test(self, points: float, *, hidden: bool = False, timeout: float = 10.0):
        """Decorator: register ``func(student)`` as a test worth ``points``."""

        def register(func):
            self.tests.append(GradedTest(self.id, func.__name__, float(points), func, hidden,
                                         float(timeout), (func.__doc__ or "").strip()))
            return func

        return register

    @property
    def max_score(self) -> float:
        return float(sum(t.points for t in self.tests))


def seeded(label: str) -> np.random.Generator:
    """A random generator seeded from a label, so each test draws the same inputs every run."""
    seed = int.from_bytes(hashlib.sha256(label.encode()).digest()[:8], "little")
    return np.random.default_rng(seed)


def _fmt(value) -> str:
    arr = np.asarray(value, dtype=object)
    if arr.dtype == object:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return repr(value)
    return np.array2string(np.asarray(arr), precision=6, suppress_small=True, separator=", ")


def _describe_inputs(inputs) -> str:
    if not inputs:
        return ""
    return "\n  inputs: " + ", ".join(f"{k}={_fmt(v)}" for k, v in inputs.items())


def as_result_array(got, what: str, shape=None, inputs=None) -> np.ndarray:
    """The student's value as a float array of ``shape``, or a :class:`Failure` saying why not."""
    try:
        arr = np.asarray(got, dtype=float)
    except (TypeError, ValueError):
        raise Failure(f"{what}: expected numbers, got {got!r}{_describe_inputs(inputs)}") from None
    if shape is not None and arr.shape != tuple(shape):
        raise Failure(f"{what}: expected shape {tuple(shape)}, got shape {arr.shape}"
                      f"{_describe_inputs(inputs)}")
    if not np.all(np.isfinite(arr)):
        raise Failure(f"{what}: contains NaN or infinity: {_fmt(arr)}{_describe_inputs(inputs)}")
    return arr


def expect_close(got, expected, *, what: str, inputs=None, atol: float = 1e-8,
                 rtol: float = 1e-6, hint: str | None = None) -> None:
    """Fail unless ``got`` has ``expected``'s shape and matches it within ``atol + rtol |expected|``."""
    want = np.asarray(expected, dtype=float)
    arr = as_result_array(got, what, want.shape, inputs)
    if not np.allclose(arr, want, atol=atol, rtol=rtol):
        msg = (f"{what}: expected {_fmt(want)}, got {_fmt(arr)}"
               f" (largest difference {np.max(np.abs(arr - want)):.3g})" + _describe_inputs(inputs))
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
        if err.kind != kind:
            raise Failure(f"{what}: expected {kind}, got {err.kind}: {err.message}"
                          + _describe_inputs(inputs) + (f"\n  hint: {hint}" if hint else "")
                          ) from None
        return err
    raise Failure(f"{what}: expected {kind}, but the call returned {_fmt(got)}"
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
# Arguments and results cross as plain data only (see lmlib.grading.codec): numbers,
# strings, bools, None, lists, tuples, dicts with str keys, numpy arrays.
