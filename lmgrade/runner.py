"""Run an exercise's tests against a ``student`` and report the results.

Used by both the in-process check cell (:mod:`lmgrade.local`) and the
sandboxed grader (:mod:`lmgrade.grade`), so a student sees the same table in
the notebook as the instructor's grader produces.
"""

from __future__ import annotations

import inspect
import warnings
from dataclasses import dataclass, field

import numpy as np

from . import codec, variants
from .spec import Failure, SandboxError, StudentError

MAX_MESSAGE = 6000
MAX_OUTPUT_LINES = 20
MAX_OUTPUT_CHARS = 2000


@dataclass
class TestResult:
    name: str
    points: float
    score: float
    passed: bool
    message: str = ""
    hidden: bool = False
    output: str = ""
    grader_error: bool = False
    doc: str = ""


@dataclass
class ExerciseResult:
    exercise: str
    title: str
    tests: list = field(default_factory=list)
    errors: list = field(default_factory=list)     # problems with the submission itself
    notes: list = field(default_factory=list)      # informational lines shown above the table
    max_override: float | None = None              # when the exercise could not be loaded

    @property
    def score(self) -> float:
        return float(sum(t.score for t in self.tests))

    @property
    def max_score(self) -> float:
        if self.max_override is not None:
            return self.max_override
        return float(sum(t.points for t in self.tests))

    @property
    def passed_all(self) -> bool:
        return bool(self.tests) and all(t.passed for t in self.tests) and not self.errors


def fmt_points(x: float) -> str:
    return f"{x:g}"


def _clip(text: str, limit: int = MAX_MESSAGE) -> str:
    return text if len(text) <= limit else text[:limit] + " ... (truncated)"


def describe_student_error(err: StudentError) -> str:
    """The feedback for an exception raised by (or about) the student's code."""
    if err.kind in ("MissingFunction", "ForbiddenFunction", "BadReturnValue"):
        return err.message
    if err.kind == "WorkerCrash":
        return err.message
    if err.kind == "ArgumentModified":
        return modified_argument_message(err.message)
    if err.kind == "CheckTimeout":
        return "timed out (an infinite loop, or far too slow)"
    if err.kind == "NotImplementedError":
        return (f"not implemented yet ({err.message}): replace the "
                "`raise NotImplementedError` line with your code")
    text = f"your code raised {err.kind}: {err.message}"
    if err.kind == "MemoryError":
        text += "\n  hint: the memory limit was reached (an enormous array?)"
    elif err.kind == "OSError" and "too large" in err.message:
        text += "\n  hint: your code wrote more than the output limit (print less)"
    elif err.kind in ("SystemExit", "KeyboardInterrupt"):
        text += "\n  hint: graded functions must return a value, not exit"
    if err.traceback:
        text += "\n  traceback (your code):\n" + "\n".join(
            "    " + line for line in err.traceback.rstrip().splitlines())
    return text


def modified_argument_message(name: str) -> str:
    """The failure for a graded call that changed one of its arguments in place.

    ``name`` is the argument's parameter name (from the worker's reply, see
    :func:`lmgrade._calls.changed_argument`).  The caller's array is the student's map,
    prior or scan in a real program: changing it is a bug even when the returned value
    is right.
    """
    name = str(name)[:80]
    return (f"the call changed its argument `{name}`: its values after the call differ from "
            f"the values passed\n  hint: your function changed its argument `{name}` in place; "
            f"copy it first ({name} = np.array({name}, dtype=float))")


def signature_problems(exercise, defined: dict) -> list:
    """Messages for graded functions that are missing or take other parameters than lmlib's."""
    import lmlib

    problems = []
    for name in exercise.functions:
        info = defined.get(name)
        if info is None:
            problems.append(f"function `{name}` is not defined in the graded cells "
                            "(missing, renamed, or moved out of a cell marked `# graded`)")
            continue
        if not info.get("callable", False):
            problems.append(f"`{name}` is defined but is not a function")
            continue
        ref = getattr(lmlib, name, None)
        if ref is None or info.get("required") is None:
            continue
        from ._calls import _required

        want = _required(inspect.signature(ref))
        if info["required"] != want:
            problems.append(f"`{name}` requires the arguments ({', '.join(info['required'])}) "
                            f"but should take ({', '.join(want)}), as lmlib's {name} does")
    return problems


def run_tests(exercise, student, *, tests=None, timeout=None, begin=None, end=None,
              take_output=None, skip_reason=None) -> list:
    """Run ``tests`` (default: all of ``exercise``'s) and return a :class:`TestResult` each.

    ``begin(seconds)`` / ``end()`` wrap each test (the sandbox uses them for the
    wall-clock deadline and to restart a crashed worker); ``take_output()`` returns
    what the student's code printed during the test.  ``skip_reason``: fail every
    test with this message without running it (the graded cells did not run).
    """
    results = []
    chosen = list(exercise.tests if tests is None else tests)
    # A term's variant (lmgrade.variants): the tests' values stay the lesson's, converted
    # around the student's functions; a failure also says what the function really received.
    student, annotate = variants.for_run(exercise, student)
    for test in chosen:
        seconds = float(timeout if timeout is not None else test.timeout)
        if skip_reason is not None:
            results.append(TestResult(test.name, test.points, 0.0, False, skip_reason,
                                      test.hidden, doc=test.doc))
            continue
        message, grader_error = "", False
        try:
            if begin is not None:
                begin(seconds)
            # A student's inf or huge value may overflow the test's own arithmetic: that
            # is a failed comparison (the value checks see it), not a warning or an error.
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                test.func(student)
            passed = True
        except Failure as exc:
            passed, message = False, annotate(str(exc))
        except StudentError as exc:
            # under a term, the call that raised is shown in the term's units as well
            passed, message = False, annotate(describe_student_error(exc))
        except SandboxError as exc:
            passed, message = False, exc.reason
        except codec.CodecError as exc:
            passed, message, grader_error = False, f"grader error: cannot send: {exc}", True
        except Exception as exc:  # noqa: BLE001 - a broken test must not stop the others
            passed, grader_error = False, True
            message = f"grader error in this test: {type(exc).__name__}: {exc}"
        except BaseException as exc:
            if type(exc).__name__ != "CheckTimeout":
                raise
            passed, message = False, "timed out (an infinite loop, or far too slow)"
        finally:
            if end is not None:
                end()
        if passed and getattr(student, "crashed", False):
            # The test swallowed a SandboxError: a crash never earns points.
            passed, message = False, "the worker process crashed during this test"
        output = take_output() if take_output is not None else ""
        results.append(TestResult(test.name, test.points, test.points if passed else 0.0,
                                  passed, _clip(message), test.hidden, output, grader_error,
                                  test.doc))
    apply_requirements(chosen, results)
    return results


def apply_requirements(tests, results) -> None:
    """Take the points of a passed test whose ``requires`` did not all pass (in place).

    A test that only checks that bad input raises ``ValueError`` is passed by a
    function that raises for every input: it pays only together with the value
    tests it names.  A required test that was not run counts as not passed.  The
    message gives the test's own ``why`` (the bad-input sentence only where the test
    is about bad input), so that the feedback is specific to the test.
    """
    passed = {r.name for r in results if r.passed}
    for test, r in zip(tests, results):
        needs = [name for name in getattr(test, "requires", ()) if name not in passed]
        if r.passed and needs:
            r.passed, r.score = False, 0.0
            why = getattr(test, "why", "")
            r.message = ("the check itself passed, but its points are earned only together with "
                         f"{', '.join(needs)}, which did not pass"
                         + (f": {why}" if why else " (this test builds on them)"))


def _output_lines(output: str) -> list:
    text = output[:MAX_OUTPUT_CHARS]
    lines = text.splitlines()
    clipped = len(lines) > MAX_OUTPUT_LINES or len(output) > MAX_OUTPUT_CHARS
    lines = lines[:MAX_OUTPUT_LINES]
    out = ["your code printed:"] + ["| " + (line if len(line) <= 160 else line[:160] + " ...")
                                    for line in lines]
    if clipped:
        out.append(f"| ... ({len(output)} characters in all, truncated)")
    return out


def test_feedback(t: TestResult, *, reveal_hidden: bool = True) -> list:
    """The lines explaining one test's result (empty for a pass without output)."""
    if t.hidden and not reveal_hidden:
        return []
    lines = t.message.splitlines() if (t.message and not t.passed) else []
    if t.output.strip() and not t.passed:
        lines += _output_lines(t.output)
    return lines


def format_table(result: ExerciseResult, *, reveal_hidden: bool = True) -> str:
    """The check table: a line per test (status, points, name), its feedback, the score.

    A failure whose message is the same as an earlier test's (an import error, a
    ``NameError`` or "not implemented yet" in every test) is printed once, at its
    first test; later tests refer to it.
    """
    lines = [f"{result.exercise}: {result.title}"]
    for text in result.errors + result.notes:
        first, *rest = text.splitlines() or [""]
        lines.append(f"  ! {first}")
        lines += [f"    {line}" for line in rest]
    width = max([len(t.name) for t in result.tests] + [10])
    seen: dict = {}
    for t in result.tests:
        status = "PASS" if t.passed else "FAIL"
        pts = f"{fmt_points(t.score)}/{fmt_points(t.points)}"
        label = t.name + (" [hidden]" if t.hidden else "")
        lines.append(f"  {status}  {label:<{width + 9}} {pts:>7}")
        feedback = test_feedback(t, reveal_hidden=reveal_hidden)
        key = "\n".join(feedback)
        if feedback and key in seen:
            feedback = [f"the same failure as {seen[key]} (above)"]
        elif feedback:
            seen[key] = t.name
        lines += ["        " + line for line in feedback]
    lines.append(f"Score: {fmt_points(result.score)} / {fmt_points(result.max_score)}")
    return "\n".join(lines)
