"""The notebook's check cell: run an exercise's public tests on the notebook's own functions.

This runs in the student's kernel, without a sandbox: it is a help for the student,
not the grade.  Values still travel through the same plain-data codec as in the
sandbox, so a function that passes here returns the same numbers to the grader.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading

from . import _calls, codec
from .runner import ExerciseResult, format_table, run_tests, signature_problems
from .spec import StudentError

_GRADING_DIR = os.path.dirname(os.path.abspath(__file__))
_PYTHON_DIRS = tuple({os.path.realpath(p) for p in (sys.prefix, sys.base_prefix,
                                                     sys.exec_prefix)})


def _is_student_file(filename: str) -> bool:
    if not filename or filename.startswith("<frozen"):
        return False
    path = os.path.realpath(filename) if os.path.isabs(filename) else filename
    return not (path.startswith(_GRADING_DIR) or path.startswith(_PYTHON_DIRS))


LOCAL_TIMEOUT_FACTOR = 5.0
# A graded function whose __module__ is one of these is lmlib's, not the student's.
LMLIB_MODULES = ("lmlib.angles", "lmlib.sensor", "lmlib.ekf", "lmlib.gating", "lmlib.jacobians",
                 "lmlib.initialization", "lmlib.association", "lmlib.fusion", "lmlib.mapper")


class CheckTimeout(BaseException):
    """Raised by the alarm when a test runs past its time in the check cell."""


@contextlib.contextmanager
def blocked(forbidden, exercise_id: str):
    """While the student's function runs, lmlib's forbidden functions raise ImportError.

    The same rule as the sandbox's, for the common case of a call through a module
    (``lmlib.sensor.range_bearing(...)``); the grader's own lmlib calls, made outside
    this block, are unaffected.  Everything is put back afterwards.
    """
    saved = []
    for modname, module in list(sys.modules.items()):
        if module is None or not _calls._is_lmlib_module(modname):
            continue
        for key, value in list(vars(module).items()):
            if not key.startswith("__") and any(value is f for f in forbidden):
                saved.append((module, key, value))

    def stub_for(modname, key):
        def stub(*args, **kwargs):
            raise ImportError(f"{modname}.{key} is not available in exercise {exercise_id}: "
                              f"this exercise grades your own {key}, so write it yourself")
        return stub

    try:
        for module, key, _ in saved:
            setattr(module, key, stub_for(module.__name__, key))
        yield
    finally:
        for module, key, value in saved:
            setattr(module, key, value)


class InProcessStudent:
    """The ``student`` of the check cell: the notebook's own functions."""

    crashed = False

    def __init__(self, namespace: dict, exercise):
        self._ns = namespace
        forbidden = [_calls.resolve(d) for d in exercise.forbidden]
        self._forbidden = [f for f in forbidden if f is not None]
        self._exercise = exercise

    def _check_obj(self, fn):
        module = getattr(fn, "__module__", None) or ""
        if any(fn is f for f in self._forbidden) or module.startswith(LMLIB_MODULES):
            name = getattr(fn, "__name__", "this function")
            return (f"this is lmlib's own {name}, imported into the notebook: exercise "
                    f"{self._exercise.id} grades your version, so write it yourself")
        return None

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self.call(name, *args, **kwargs)

    def _perform(self, name, args, kwargs, attrs=None, subs=None):
        args, kwargs = codec.roundtrip(tuple(args)), codec.roundtrip(dict(kwargs))
        with blocked(self._forbidden, self._exercise.id):
            status, value = _calls.perform(self._ns, name, args, kwargs, attrs, subs,
                                           check_obj=self._check_obj)
        if status == "ok":
            return codec.loads(json.dumps(value, allow_nan=False).encode())
        raise StudentError(value["kind"], value["message"], value.get("traceback", ""))

    def call(self, name, *args, attrs=None, **kwargs):
        return self._perform(name, args, kwargs, attrs=attrs)

    def evaluate_symbolic(self, name, subs: dict, *args, **kwargs):
        return self._perform(name, args, kwargs,
                             subs={str(k): float(v) for k, v in subs.items()})

    def has(self, name) -> bool:
        return callable(self._ns.get(name))


def _alarm_hooks():
    """begin/end hooks that interrupt a test after its time limit (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        return None, None
    previous = {}

    def on_alarm(signum, frame):
        raise CheckTimeout()

    def begin(seconds):
        # Generous (the notebook's output must not depend on the machine's load): this
        # only stops an infinite loop from hanging the kernel.
        previous["handler"] = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, LOCAL_TIMEOUT_FACTOR * seconds)

    def end():
        signal.setitimer(signal.ITIMER_REAL, 0)
        if "handler" in previous:
            signal.signal(signal.SIGALRM, previous.pop("handler"))

    return begin, end


def run_local(exercise_id: str, namespace: dict) -> ExerciseResult:
    from .exercises import EXERCISES, REGISTRY_ERRORS

    exercise = EXERCISES.get(exercise_id)
    if exercise is None:
        problem = REGISTRY_ERRORS.get(exercise_id, f"no exercise called {exercise_id!r}")
        return ExerciseResult(exercise_id, "?", errors=[f"grader error: {problem}"],
                              max_override=0.0)
    _calls.set_student_file_predicate(_is_student_file)
    student = InProcessStudent(namespace, exercise)
    public = [t for t in exercise.tests if not t.hidden]
    result = ExerciseResult(exercise.id, exercise.title)
    result.errors = signature_problems(exercise,
                                       _calls.defined_functions(namespace, exercise.functions))
    begin, end = _alarm_hooks()
    result.tests = run_tests(exercise, student, tests=public, begin=begin, end=end)
    return result


def check(exercise_id: str, namespace: dict) -> None:
    """Run ``exercise_id``'s public tests on the functions in ``namespace`` and print a table.

    Never raises (so a notebook runs top to bottom); the output is deterministic.
    """
    try:
        print(format_table(run_local(exercise_id, namespace)))
    except Exception as exc:  # noqa: BLE001 - the check cell must not stop the notebook
        print(f"{exercise_id}: the check could not run: {type(exc).__name__}: {exc}")
