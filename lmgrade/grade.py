"""Grade notebooks in the sandbox: one notebook (``check``) or a batch of submissions.

A submission is a student's folder of notebooks, or a single notebook; each notebook
is matched to an exercise by the id at the start of its file name (``ex03*.ipynb``).
Both kinds count towards the same maximum (every exercise): a single notebook is a
folder holding one notebook.  For each submission the grader writes
``results.json`` (Gradescope's schema) and ``feedback.txt`` (for the student: the
instructor's hidden tests are summed up without their names), an instructor copy
``instructor/<name>/feedback.txt`` with every name, and one row of ``grades.csv``
(after a "Points Possible" row with each exercise's maximum).  All files are written
to a temporary folder and renamed into place only after every submission has been
graded, with no timestamps: grading the same submissions twice writes the same bytes.

Integrity is the sandbox's (:mod:`lmgrade.sandbox`): nothing a submission
runs can reach the grader's files, the tests or another submission, so there is no
tamper guard.  :func:`grade_batch` refuses to run without one unless asked
explicitly (``sandbox="none"``, the CLI's ``--no-sandbox``).
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import io
import json
import multiprocessing
import os
import re
import shutil
import tempfile
import time
import unicodedata
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from .notebook import NotebookError, exercise_id_of, graded_cells
from .runner import (
    ExerciseResult,
    TestResult,
    fmt_points,
    format_table,
    run_tests,
    signature_problems,
    test_feedback,
)
from .sandbox import (
    MODE_NOTES,
    Budget,
    Limits,
    Sandbox,
    SandboxStudent,
    SandboxUnavailable,
    Session,
    check_uid_isolation,
    resolve_mode,
    shared_sandbox,
)
from .spec import SandboxError

LMLIB_DIR = Path(importlib.util.find_spec("lmlib").origin).resolve().parent


def registry(hidden=None):
    """``(EXERCISES, REGISTRY_ERRORS, hidden_problems)`` with hidden tests loaded."""
    from .exercises import EXERCISES, REGISTRY_ERRORS, load_hidden

    problems = load_hidden(hidden) if hidden else []
    return EXERCISES, REGISTRY_ERRORS, problems


# --- one notebook ---------------------------------------------------------------------

def _failed_all(exercise, reason: str) -> list:
    return [TestResult(t.name, t.points, 0.0, False, reason, t.hidden, doc=t.doc)
            for t in exercise.tests]


def _setup_message(err: dict) -> str:
    text = f"the graded cells failed to run: {err.get('kind')}: {err.get('message')}"
    if err.get("kind") == "WorkerCrash":
        text = f"the graded cells failed to run: {err.get('message')}"
    if err.get("traceback"):
        text += "\n" + err["traceback"].rstrip()
    return text


def _sandbox(sandbox, limits) -> Sandbox:
    if isinstance(sandbox, Sandbox):
        return sandbox
    return shared_sandbox(sandbox, limits)


def grade_notebook(exercise, path, *, timeout=None, limits=None, tests=None,
                   sandbox="auto", budget=None) -> ExerciseResult:
    """Run ``exercise``'s tests (default: all, hidden too) on the graded cells of ``path``.

    Parameters
    ----------
    exercise : Exercise
    path : path of the notebook
    timeout : float, optional
        CPU seconds per test (default: each test's own); the wall-clock backstop is
        ``limits.wall(timeout)``.
    limits : Limits, optional
    tests : list of GradedTest, optional
    sandbox : {"auto", "bwrap", "uid", "none"} or Sandbox
        The protection mode (:func:`lmgrade.sandbox.resolve_mode`), or a
        :class:`~lmgrade.sandbox.Sandbox` to reuse.
    budget : Budget, optional
        The submission's waiting and time-out budget (shared by its exercises).

    Returns
    -------
    ExerciseResult
        With an extra attribute ``sandbox``: the mode that was in force.
    """
    limits = limits or Limits()
    if timeout is not None:
        # Running the graded cells only defines functions: the per-test limit (at least
        # 5 s) is plenty, and an infinite loop at import is caught as quickly.
        limits = dataclasses.replace(limits, setup_timeout=max(float(timeout), 5.0))
    box = _sandbox(sandbox, limits)
    result = ExerciseResult(exercise.id, exercise.title)
    result.sandbox = box.mode
    chosen = exercise.tests if tests is None else tests
    try:
        cells, notes = graded_cells(path)
    except NotebookError as exc:
        result.errors.append(str(exc))
        result.tests = _failed_all(exercise, "not run: the notebook could not be read")
        result.tests = [t for t in result.tests if any(t.name == c.name for c in chosen)]
        return result
    result.notes += notes
    budget = budget if budget is not None else Budget(limits)
    refusal = budget.refusal()         # the submission's allowance is spent: run nothing
    if refusal:
        result.errors.append(refusal)
        result.tests = run_tests(exercise, None, tests=chosen, skip_reason=refusal)
        return result
    session = Session(exercise, cells, limits=limits, sandbox=box, budget=budget)
    try:
        session.start()
        setup_output = session.take_output()
        if session.setup_error is not None:
            message = _setup_message(session.setup_error)
            if setup_output.strip():
                message += "\n" + "\n".join(f"| {line}" for line in
                                            setup_output[:2000].splitlines()[:20])
            result.errors.append(message)
            result.tests = run_tests(exercise, None, tests=chosen,
                                     skip_reason="not run: the graded cells failed (see above)")
            return result
        result.errors += signature_problems(exercise, session.defined)
        started = time.monotonic()

        def begin(seconds):
            # A notebook whose every test loops or sleeps must not hold up the batch: after
            # a few timed-out calls (counted, so a regrade under load does the same; per
            # function in the session) or the submission's waiting allowance, the
            # remaining tests fail at once.
            if limits.budget is not None and time.monotonic() - started > limits.budget:
                raise SandboxError(f"not run: this exercise's time budget "
                                   f"({limits.budget:g} s) was used up by earlier tests")
            refusal = budget.refusal()
            if refusal:
                raise SandboxError(refusal)
            session.begin_test(seconds)

        result.tests = run_tests(exercise, SandboxStudent(session), tests=chosen,
                                 timeout=timeout, begin=begin, take_output=session.take_output)
    finally:
        session.close()
    crashes: dict = {}
    for t in result.tests:
        if t.grader_error:
            result.errors.append(f"grader error in test {t.name}: {t.message.splitlines()[0]}")
        elif t.message.startswith(("timed out", "the worker", "not run: this exercise's",
                                   "not run: this submission's", "not run: `",
                                   "the sandbox", "the reply")):
            crashes.setdefault(t.message.splitlines()[0], []).append(t.name)
    for message, names in crashes.items():
        result.errors.append(f"{message} (in {', '.join(names)})")
    return result


# --- a submission ---------------------------------------------------------------------

@dataclass
class SubmissionResult:
    name: str
    path: str
    exercises: dict = field(default_factory=dict)     # id -> ExerciseResult (graded ones)
    errors: list = field(default_factory=list)        # submission-level problems
    attempted: list = field(default_factory=list)     # ids that count towards the maximum
    flags: list = field(default_factory=list)         # for the instructor: copied code
    sandbox: str = ""                                 # the protection mode in force

    @property
    def score(self) -> float:
        return float(sum(r.score for r in self.exercises.values()))

    def max_score(self, exercises: dict) -> float:
        return float(sum(exercises[e].max_score for e in self.attempted if e in exercises))


def _notebooks_by_exercise(folder: Path) -> dict:
    found: dict = {}
    for path in sorted(folder.rglob("*.ipynb")):
        if ".ipynb_checkpoints" in path.parts or not (path.is_file() or path.is_symlink()):
            continue
        ex_id = exercise_id_of(path)
        if ex_id:
            found.setdefault(ex_id, []).append(path)
    return found


def submission_name(path) -> str:
    path = Path(path)
    return path.stem if path.suffix == ".ipynb" else path.name


def grade_submission(path, *, exercises, registry_errors, timeout=None, limits=None,
                     sandbox="auto", fresh=False, solutions=None) -> SubmissionResult:
    """Grade every notebook of one submission (never raises).

    Every exercise counts towards the maximum, whether the submission is a folder or a
    single notebook (which is graded as a folder holding it).  ``fresh``: start a new
    sandbox for this submission (no state shared with the previous one).  ``solutions``:
    the folder of worked notebooks that copy flags compare with (None: lmlib only).
    """
    path = Path(path)
    sub = SubmissionResult(name=submission_name(path), path=str(path))
    all_ids = sorted(set(exercises) | set(registry_errors))
    sub.attempted = all_ids
    box = _sandbox(sandbox, limits)
    sub.sandbox = box.mode
    if fresh:
        box.recycle()
    if path.is_dir():
        found = _notebooks_by_exercise(path)
        plan = {}
        for ex_id in all_ids:
            candidates = found.get(ex_id, [])
            if not candidates:
                continue
            exact = [p for p in candidates if ex_id in exercises
                     and p.name == exercises[ex_id].notebook]
            plan[ex_id] = (exact or candidates)[0]
            if len(candidates) > 1:
                sub.errors.append(f"{ex_id}: several notebooks ({', '.join(p.name for p in candidates)}); "
                                  f"graded {plan[ex_id].name}")
    elif path.is_file() or path.is_symlink():
        ex_id = exercise_id_of(path)
        if ex_id is None or ex_id not in all_ids:
            sub.errors.append(f"cannot tell which exercise {path.name} is: its name must start "
                              f"with an exercise id ({', '.join(all_ids)})")
            plan = {}
        else:
            plan = {ex_id: path}
    else:
        sub.errors.append(f"{path} does not exist")
        plan = {}
    missing = [e for e in all_ids if e not in plan]
    for ex_id in registry_errors:
        sub.exercises[ex_id] = ExerciseResult(ex_id, "?", errors=[
            f"grader error: {registry_errors[ex_id]}"], max_override=0.0)
    for ex_id in missing:
        if ex_id in exercises:
            r = ExerciseResult(ex_id, exercises[ex_id].title,
                               _failed_all(exercises[ex_id], "not run: no notebook"))
            r.errors.append(f"{NO_NOTEBOOK} (expected a file named {ex_id}*.ipynb)")
            sub.exercises[ex_id] = r
    from .similarity import copy_flags

    budget = Budget(limits or Limits())          # waiting and time-outs, whole submission
    for ex_id, nb_path in sorted(plan.items()):
        if ex_id in registry_errors:
            continue
        try:
            sub.exercises[ex_id] = grade_notebook(exercises[ex_id], nb_path, timeout=timeout,
                                                  limits=limits, sandbox=box, budget=budget)
        except SandboxUnavailable:
            raise
        except Exception as exc:  # noqa: BLE001 - every submission gets its row
            r = ExerciseResult(ex_id, exercises[ex_id].title,
                               _failed_all(exercises[ex_id], "not graded: grader error"))
            r.errors.append(f"grader error: {type(exc).__name__}: {exc}")
            sub.exercises[ex_id] = r
        try:
            sub.flags += copy_flags(exercises[ex_id], nb_path, solutions)
        except Exception:  # noqa: BLE001 - a flag is a hint, never a reason to fail
            pass
    return sub


# --- outputs ----------------------------------------------------------------------------

RESERVED = {"grades.csv", "instructor", "points possible"}
MAX_NAME = 100
_ANSI = re.compile(r"\x1b(\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)?|[@-Z\\-_])")


def printable(text: str, *, newlines: bool = True) -> str:
    """``text`` without ANSI escape sequences and control characters (tabs kept;
    newlines kept when ``newlines``, else turned into spaces)."""
    text = _ANSI.sub("", str(text))
    out = []
    for ch in text:
        if ch == "\n":
            out.append("\n" if newlines else " ")
        elif ch == "\t":
            out.append(ch)
        elif unicodedata.category(ch) in ("Cc", "Cf", "Cs", "Co"):
            continue                # controls, bidi overrides, surrogates, private use
        else:
            out.append(ch)
    return "".join(out)


def _safe_name(name: str) -> str:
    name = re.sub(r"[^\w.-]+", "_", printable(name, newlines=False), flags=re.ASCII)
    name = name.strip("._")[:MAX_NAME].strip("._") or "submission"
    return name


def output_names(subs) -> list:
    """A distinct, safe folder name per submission: never a reserved output name, never
    longer than :data:`MAX_NAME` characters, unique without regard to case."""
    used, names = set(), []
    for sub in subs:
        base = _safe_name(sub.name)
        name, k = base, 1
        while name.lower() in used or name.lower() in RESERVED:
            k += 1
            name = f"{base[:MAX_NAME - 6]}-{k}"
        used.add(name.lower())
        names.append(name)
    return names


def results_json(sub: SubmissionResult, exercises: dict) -> str:
    tests = []
    for ex_id, r in sorted(sub.exercises.items()):
        for t in r.tests:
            if t.hidden:
                output = "hidden test: " + ("passed" if t.passed else "failed")
            else:
                output = "\n".join(test_feedback(t)) or (t.doc if t.passed else "")
            tests.append({"name": f"{ex_id} {t.name}", "score": t.score, "max_score": t.points,
                          "status": "passed" if t.passed else "failed",
                          "output": printable(output),
                          "visibility": "hidden" if t.hidden else "visible"})
    problems = list(sub.errors) + [f"{ex_id}: {e}" for ex_id, r in sorted(sub.exercises.items())
                                   for e in r.errors]
    text = "\n".join(problems) if problems else "All notebooks were graded."
    if sub.sandbox:
        text += "\n" + MODE_NOTES.get(sub.sandbox, f"sandbox: {sub.sandbox}")
    data = {"score": sub.score, "max_score": sub.max_score(exercises),
            "output": printable(text), "visibility": "visible",
            "stdout_visibility": "hidden", "tests": tests}
    return json.dumps(data, indent=1, ensure_ascii=True) + "\n"


def _without_hidden_names(r: ExerciseResult) -> ExerciseResult:
    """``r`` with the instructor's hidden tests folded into one unnamed line."""
    hidden = [t for t in r.tests if t.hidden]
    if not hidden:
        return r
    shown = [t for t in r.tests if not t.hidden]
    passed = sum(t.passed for t in hidden)
    summary = TestResult(f"instructor's tests ({passed} of {len(hidden)} passed)",
                         sum(t.points for t in hidden), sum(t.score for t in hidden),
                         passed == len(hidden), "", True)
    return dataclasses.replace(r, tests=shown + [summary])


def feedback_text(sub: SubmissionResult, exercises: dict, *, instructor: bool = False) -> str:
    """The readable feedback; ``instructor=False`` (the student's copy) hides the names
    and messages of the instructor's hidden tests."""
    parts = [f"Submission: {sub.name}"]
    parts += [f"! {e}" for e in sub.errors]
    if instructor and sub.flags:
        parts += [f"! flag: {f}" for f in sub.flags]
    for ex_id, r in sorted(sub.exercises.items()):
        parts.append("")
        if r.errors and r.errors[0].startswith(NO_NOTEBOOK):
            parts.append(f"{ex_id}: {r.title}\n  ! {r.errors[0]}\n"
                         f"Score: 0 / {fmt_points(r.max_score)}")
        elif instructor:
            parts.append(format_table(r, reveal_hidden=True))
        else:
            parts.append(format_table(_without_hidden_names(r), reveal_hidden=False))
    parts.append("")
    parts.append(f"Total: {fmt_points(sub.score)} / {fmt_points(sub.max_score(exercises))}")
    if sub.sandbox:
        parts.append(MODE_NOTES.get(sub.sandbox, f"sandbox: {sub.sandbox}"))
    return printable("\n".join(parts)) + "\n"


NO_NOTEBOOK = "no notebook for this exercise"


def error_summary(sub: SubmissionResult) -> str:
    """The errors column: one short item per problem, missing notebooks folded into one."""
    items = list(sub.errors)
    missing = []
    for ex_id, r in sorted(sub.exercises.items()):
        for e in r.errors:
            if e.startswith(NO_NOTEBOOK):
                missing.append(ex_id)
            else:
                items.append(f"{ex_id}: {e.splitlines()[0]}")
    if missing:
        items.append(f"no notebook for {', '.join(missing)}")
    return "; ".join(items)


POINTS_POSSIBLE = "Points Possible"


def grades_csv(subs, exercises: dict, registry_errors: dict) -> str:
    """The gradebook: a "Points Possible" row with each exercise's maximum, then a row
    per submission (score per exercise, total, maximum, errors, copy flags)."""
    ids = sorted(set(exercises) | set(registry_errors))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["submission", *ids, "total", "max", "errors", "flags"])
    maxima = [fmt_points(exercises[e].max_score) if e in exercises else "0" for e in ids]
    full = fmt_points(sum(exercises[e].max_score for e in ids if e in exercises))
    writer.writerow([POINTS_POSSIBLE, *maxima, full, full, "", ""])
    for sub in subs:
        row = [printable(sub.name, newlines=False)]
        for ex_id in ids:
            r = sub.exercises.get(ex_id)
            row.append(fmt_points(r.score) if r is not None else
                       ("0" if ex_id in sub.attempted else ""))
        row += [fmt_points(sub.score), fmt_points(sub.max_score(exercises)),
                printable(error_summary(sub), newlines=False),
                printable("; ".join(sub.flags), newlines=False)]
        writer.writerow(row)
    return buf.getvalue()


# --- the batch ----------------------------------------------------------------------------

_POOL_STATE = {}


def _init_pool(hidden, mode, solutions):
    from . import sandbox

    sandbox.forget_sandboxes()          # never share the parent's sandbox
    _POOL_STATE["registry"] = registry(hidden)
    _POOL_STATE["mode"] = mode
    _POOL_STATE["solutions"] = solutions


def _grade_in_pool(path, timeout, limits, fresh):
    exercises, registry_errors, _ = _POOL_STATE["registry"]
    return grade_submission(path, exercises=exercises, registry_errors=registry_errors,
                            timeout=timeout, limits=limits, sandbox=_POOL_STATE["mode"],
                            fresh=fresh, solutions=_POOL_STATE["solutions"])


MAX_POOL_RESTARTS = 3


def _grade_pool(paths, jobs, timeout, hidden, limits, mode, fresh, exercises, solutions) -> list:
    """Grade ``paths`` in ``jobs`` processes; a process that dies is replaced and the
    submissions it held are graded again (at most :data:`MAX_POOL_RESTARTS` times)."""
    ctx = multiprocessing.get_context("fork")
    done: dict = {}
    tries = dict.fromkeys(range(len(paths)), 0)
    while len(done) < len(paths):
        pending = [i for i in range(len(paths)) if i not in done]
        with ProcessPoolExecutor(max_workers=min(jobs, len(pending)), mp_context=ctx,
                                 initializer=_init_pool, initargs=(hidden, mode, solutions)) as pool:
            futures = {pool.submit(_grade_in_pool, paths[i], timeout, limits, fresh): i
                       for i in pending}
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    done[i] = fut.result()
                except BrokenProcessPool:
                    tries[i] += 1
                except Exception as exc:  # noqa: BLE001 - every submission gets its row
                    done[i] = _error_row(paths[i], exercises,
                                         f"grader error: {type(exc).__name__}: {exc}")
        for i in pending:
            if i not in done and tries[i] >= MAX_POOL_RESTARTS:
                done[i] = _error_row(paths[i], exercises,
                                     f"grader error: the grading process died "
                                     f"{MAX_POOL_RESTARTS} times while this submission "
                                     "was being graded")
    return [done[i] for i in range(len(paths))]


def _error_row(path, exercises, message) -> SubmissionResult:
    s = SubmissionResult(submission_name(path), str(path))
    s.errors.append(message)
    s.attempted = sorted(exercises)
    return s


def grade_batch(paths, out_dir, *, jobs=1, timeout=None, hidden=None, limits=None,
                sandbox="auto", fresh=True, solutions=None) -> list:
    """Grade every submission in ``paths`` and write ``out_dir``; returns the results.

    Parameters
    ----------
    paths : list of submission folders or notebooks
    out_dir : output folder (created private, 0700)
    jobs : submissions graded in parallel (one process each)
    timeout : CPU seconds per test (default: each test's own)
    hidden : folder of instructor-only test files
    limits : Limits
    sandbox : {"auto", "bwrap", "uid", "none"}
        ``"auto"`` uses bubblewrap when it runs here, else the private-uid mode when
        root; when neither is possible it raises :class:`SandboxUnavailable` rather
        than run untrusted code unprotected: pass ``"none"`` explicitly for that.
        The mode in force is in each result's ``sandbox`` and in results.json's
        ``output``.
    fresh : start a new sandbox for each submission (students never share one).
    solutions : folder of the worked notebooks that the ``flags`` column compares with
        (default: the repository's ``solutions/`` next to lmlib, else lmlib's own code only)

    The instructor's hidden tests are loaded for this batch only: the registry is
    restored afterwards, so a long-lived process (a notebook, the test suite) that
    grades several batches never carries one batch's hidden tests into the next.
    """
    from .exercises import _LOADED_HIDDEN, EXERCISES

    saved_tests = {ex_id: list(ex.tests) for ex_id, ex in EXERCISES.items()}
    saved_loaded = set(_LOADED_HIDDEN)
    try:
        return _grade_batch(paths, out_dir, jobs=jobs, timeout=timeout, hidden=hidden,
                            limits=limits, sandbox=sandbox, fresh=fresh, solutions=solutions)
    finally:
        for ex_id, tests in saved_tests.items():
            EXERCISES[ex_id].tests[:] = tests
        _LOADED_HIDDEN.clear()
        _LOADED_HIDDEN.update(saved_loaded)


def _grade_batch(paths, out_dir, *, jobs, timeout, hidden, limits, sandbox, fresh,
                 solutions) -> list:
    from .similarity import default_solutions

    if solutions is None:
        solutions = default_solutions()            # None where lmlib is installed alone
    elif not Path(solutions).is_dir():
        raise ValueError(f"solutions must be a folder of worked notebooks, got {str(solutions)!r}")
    else:
        solutions = Path(solutions)
    exercises, registry_errors, hidden_problems = registry(hidden)
    mode = resolve_mode(sandbox)
    if mode == "none" and sandbox != "none":
        from .sandbox import bwrap_problem

        raise SandboxUnavailable(
            "refusing to grade untrusted code without a sandbox: "
            f"{bwrap_problem() or 'bubblewrap is not usable'}, and the private-uid mode "
            "needs root. Install bubblewrap, or pass sandbox='none' (--no-sandbox) to grade "
            "without any isolation.")
    # Start (and probe) a sandbox now, so a missing library stops the batch at once with
    # a message naming it, before any submission is graded.
    probe = shared_sandbox(mode, limits)
    probe.ensure()
    if jobs > 1 and len(paths) > 1:
        probe.close()
    paths = [Path(p) for p in paths]
    if mode == "uid":           # the private uid must not read submissions, tests or output
        check_uid_isolation([*paths, out_dir, *([hidden] if hidden else [])])
    # The student views are built once, here, and inherited by the pool's processes.
    from .view import view_for

    for ex in exercises.values():
        view_for(ex)
    if jobs <= 1 or len(paths) <= 1:
        subs = [grade_submission(p, exercises=exercises, registry_errors=registry_errors,
                                 timeout=timeout, limits=limits, sandbox=mode, fresh=fresh,
                                 solutions=solutions)
                for p in paths]
    else:
        subs = _grade_pool(paths, jobs, timeout, hidden, limits, mode, fresh, exercises, solutions)
    for sub in subs:
        sub.errors = hidden_problems + sub.errors
    write_outputs(subs, Path(out_dir), exercises, registry_errors)
    return subs


def write_outputs(subs, out_dir: Path, exercises, registry_errors) -> None:
    """Write every file into a temporary folder beside ``out_dir``, then move them in.

    ``out_dir`` is created 0700.  Only the grader's own names are replaced in it:
    ``grades.csv``, ``instructor/`` and each submission's folder.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(out_dir, 0o700)
    names = output_names(subs)
    for sub, name in zip(subs, names):
        sub.name = name
    staging = Path(tempfile.mkdtemp(prefix=".grading-", dir=out_dir))
    try:
        for sub in subs:
            folder = staging / sub.name
            folder.mkdir()
            (folder / "results.json").write_text(results_json(sub, exercises), encoding="utf-8")
            (folder / "feedback.txt").write_text(feedback_text(sub, exercises),
                                                 encoding="utf-8")
            inst = staging / "instructor" / sub.name
            inst.mkdir(parents=True)
            (inst / "feedback.txt").write_text(feedback_text(sub, exercises, instructor=True),
                                               encoding="utf-8")
        (staging / "grades.csv").write_text(grades_csv(subs, exercises, registry_errors),
                                            encoding="utf-8")
        for entry in sorted(staging.iterdir(), key=lambda p: p.name == "grades.csv"):
            target = out_dir / entry.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            elif target.exists() or target.is_symlink():
                target.unlink()
            os.replace(entry, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
