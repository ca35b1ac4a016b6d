"""Grade notebooks in the sandbox: one notebook (``check``) or a batch of submissions.

A submission is a student's folder of notebooks, a single notebook, or one student's
files in an LMS download (:mod:`lmgrade.collect`); each notebook is matched to an
exercise by the id anywhere in its file name (``ex03_ekf_update.ipynb``, Canvas's
``smithjohn_12345_678901_ex03_ekf_update.ipynb``).  Both kinds count towards the same
maximum (every exercise): a single notebook is a folder holding one notebook.  For each
submission the grader writes ``results.json`` (Gradescope's schema) and ``feedback.txt`` (for the student: the
instructor's hidden tests are summed up without their names), an instructor copy
``instructor/<name>/feedback.txt`` with every name, and one row of ``grades.csv``
(after a "Points Possible" row with each exercise's maximum; columns in
:func:`grades_csv`), ``mapping.csv`` (folder -> path -> student) and, with a roster, the
LMS import files.  Rows and folders are in a canonical order and named from the path
alone, so any argument order writes the same files.  All files are written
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
import hashlib
import html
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

from . import variants
from .collect import Collected, detect_layout
from .collect import collect as collect_download
from .hidden import load_hidden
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


def registry(hidden=None, only=None):
    """``(EXERCISES, REGISTRY_ERRORS, [])`` with the hidden tests of ``hidden`` loaded.

    Raises :class:`~lmgrade.hidden.HiddenTestsError` when ``hidden`` is given but cannot
    be used (:func:`lmgrade.hidden.load_hidden`): nothing is graded then.  The third item
    is always empty (it once held the hidden files' load errors) and is kept for callers
    that unpack three.  ``only``: the exercise ids to grade (an assignment's), default all;
    everything downstream (the maximum, the feedback, the columns) follows these dicts.
    """
    from .exercises import EXERCISES, REGISTRY_ERRORS

    if hidden:
        load_hidden(hidden)
    if only is not None:
        return ({k: v for k, v in EXERCISES.items() if k in only},
                {k: v for k, v in REGISTRY_ERRORS.items() if k in only}, [])
    return EXERCISES, REGISTRY_ERRORS, []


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
    result.notes += variants.notebook_notes(path)     # a notebook stating another term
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
    result.errors += crash_messages(exercise.id, result.tests)
    hidden = [t for t in result.tests if t.hidden and _crashed(t)]
    # For the instructor only (instructor/<name>/feedback.txt): what the hidden tests hit.
    result.hidden_details = [f"hidden test {t.name}: {(t.message.splitlines() or [''])[0]}"
                             for t in hidden]
    return result


_CRASHES = ("timed out", "the worker", "not run: this exercise's", "not run: this submission's",
            "not run: `", "the sandbox", "the reply")


def _crashed(t: TestResult) -> bool:
    return t.grader_error or t.message.startswith(_CRASHES)


def crash_messages(ex_id: str, tests) -> list:
    """One line per kind of crash among ``tests``, naming the visible tests it hit.

    A hidden test is never named, and neither its message nor the worker's exit status
    is shown (a student could choose the status to read a hidden input back): its
    crashes fold into one line, "a crash in exercise exNN's hidden tests".
    """
    lines, crashes, hidden = [], {}, False
    for t in tests:
        if not _crashed(t):
            continue
        if t.hidden:
            hidden = True
        elif t.grader_error:
            lines.append(f"grader error in test {t.name}: {t.message.splitlines()[0]}")
        else:
            crashes.setdefault(t.message.splitlines()[0], []).append(t.name)
    lines += [f"{message} (in {', '.join(names)})" for message, names in crashes.items()]
    if hidden:
        lines.append(f"a crash in exercise {ex_id}'s hidden tests")
    return lines


# --- a submission ---------------------------------------------------------------------

@dataclass
class SubmissionResult:
    name: str                                         # the output folder (after writing)
    path: str                                         # the exact path(s) given
    exercises: dict = field(default_factory=dict)     # id -> ExerciseResult (graded ones)
    errors: list = field(default_factory=list)        # submission-level problems
    attempted: list = field(default_factory=list)     # ids that count towards the maximum
    flags: list = field(default_factory=list)         # for the instructor: copied code
    sandbox: str = ""                                 # the protection mode in force
    original: str = ""                                # the name as submitted (Unicode kept)
    student: object = None                            # its roster.Student, when matched
    issues: list = field(default_factory=list)        # identity problems (roster, names)
    maximum: float | None = None                      # the maximum as graded (hidden incl.)
    lms_id: str = ""                                  # the id the download gave, if any
    email: str = ""
    layout: str = ""                                  # the download's layout, "" if none
    claimed: object = None                            # a duplicate's student (not given)
    feedback_as: str = ""                             # its path in the LMS's feedback upload
    lms_late: bool = False                            # the LMS marked it late (Canvas)
    # --- B2: what similarity and assignments need
    notebooks: dict = field(default_factory=dict)     # id -> the notebook graded
    assignment: str = ""                              # the assignment graded, if any
    late: object = None                               # assignments.Lateness, or None

    @property
    def score_before_penalty(self) -> float:
        return float(sum(r.score for r in self.exercises.values()))

    @property
    def score(self) -> float:
        from .assignments import penalised

        return penalised(self.score_before_penalty, self.late)
    # --- end B2

    def max_score(self, exercises: dict) -> float:
        if self.maximum is not None:
            return self.maximum
        return float(sum(exercises[e].max_score for e in self.attempted if e in exercises))


def notebooks_in(folder: Path) -> list:
    """The notebook files under ``folder`` (checkpoints left out), sorted."""
    return sorted(p for p in Path(folder).rglob("*.ipynb")
                  if ".ipynb_checkpoints" not in p.parts)


def _notebooks_by_exercise(files) -> tuple:
    """``({exercise id: [paths]}, [paths whose name holds no exercise id])``."""
    found: dict = {}
    unknown = []
    for path in files:
        ex_id = exercise_id_of(path)
        if ex_id:
            found.setdefault(ex_id, []).append(path)
        else:
            unknown.append(path)
    return found, unknown


def submission_name(path) -> str:
    """The name a path gives its submission: a folder's name, a notebook's stem (NFC)."""
    path = Path(path)
    name = path.stem if path.suffix == ".ipynb" and not path.is_dir() else path.name
    return unicodedata.normalize("NFC", printable(name, newlines=False))


def grade_submission(path, *, exercises, registry_errors, timeout=None, limits=None,
                     sandbox="auto", fresh=False, solutions=None, files=None,
                     name=None) -> SubmissionResult:
    """Grade every notebook of one submission (never raises).

    Every exercise counts towards the maximum, whether the submission is a folder or a
    single notebook (which is graded as a folder holding it).  ``fresh``: start a new
    sandbox for this submission (no state shared with the previous one).  ``solutions``:
    the folder of worked notebooks that copy flags compare with (None: lmlib only).
    ``files``: the submission's notebooks, when a download gives them (a Canvas student's
    files share one folder with everyone's); default: the notebooks under ``path``.
    Notebooks are matched to exercises by the id anywhere in their file names
    (``smithjohn_12345_678901_ex03_ekf_update.ipynb`` is ex03).
    (``solutions`` is unused here: copy flags compare the whole batch, :func:`grade_batch`.)
    """
    path = Path(path)
    sub = SubmissionResult(name=name or submission_name(path), path=str(path))
    sub.original = sub.name
    all_ids = sorted(set(exercises) | set(registry_errors))
    sub.attempted = all_ids
    box = _sandbox(sandbox, limits)
    sub.sandbox = box.mode
    if fresh:
        box.recycle()
    plan = {}
    if files is not None or path.is_dir():
        listed = [Path(f) for f in files] if files is not None else notebooks_in(path)
        found, unknown = _notebooks_by_exercise(listed)
        for p in unknown:
            sub.errors.append(f"{p.name} was not graded: its name holds no exercise id "
                              f"({', '.join(all_ids)})")
        from .exercises import EXERCISES as EVERY
        from .exercises import REGISTRY_ERRORS as EVERY_BROKEN

        # A notebook of another assignment's exercise is simply not graded now: only an id
        # the course does not know at all is worth a message.
        for ex_id in sorted(set(found) - set(all_ids) - set(EVERY) - set(EVERY_BROKEN)):
            sub.errors.append(f"{', '.join(p.name for p in found[ex_id])} was not graded: "
                              f"{ex_id} is not an exercise here ({', '.join(all_ids)})")
        for ex_id in all_ids:
            # A regular file before anything else of the same id (a folder named .ipynb).
            candidates = sorted(found.get(ex_id, []), key=lambda p: not p.is_file())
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
            sub.errors.append(f"cannot tell which exercise {path.name} is: its name must hold "
                              f"an exercise id ({', '.join(all_ids)})")
        else:
            plan = {ex_id: path}
    else:
        sub.errors.append(f"{path} does not exist")
    missing = [e for e in all_ids if e not in plan]
    for ex_id in registry_errors:
        sub.exercises[ex_id] = ExerciseResult(ex_id, "?", errors=[
            f"grader error: {registry_errors[ex_id]}"], max_override=0.0)
    for ex_id in missing:
        if ex_id in exercises:
            r = ExerciseResult(ex_id, exercises[ex_id].title,
                               _failed_all(exercises[ex_id], "not run: no notebook"))
            r.errors.append(f"{NO_NOTEBOOK} (expected a notebook whose name holds {ex_id}, "
                            f"such as {exercises[ex_id].notebook})")
            sub.exercises[ex_id] = r
    sub.notebooks = dict(plan)                        # B2: similarity and lateness read it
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


# Never in a folder name: path separators, and what Windows refuses (for a zip of the
# output opened there).
_UNSAFE = set('/\\:*?"<>|')


def safe_name(name: str) -> str:
    """A folder name for ``name``: NFC, with every letter, mark, digit, punctuation and
    symbol of any script kept; only separators (spaces included), control characters and
    ``/\\:*?"<>|`` become ``_``; no leading dot; at most :data:`MAX_NAME` characters;
    ``"submission"`` if nothing is left.
    """
    name = unicodedata.normalize("NFC", printable(name, newlines=False))
    kept = "".join("_" if unicodedata.category(ch)[0] in "ZC" or ch in _UNSAFE else ch
                   for ch in name)
    kept = re.sub(r"_+", "_", kept).strip("._ ")[:MAX_NAME].strip("._ ")
    return kept or "submission"


def path_hash(path) -> str:
    """8 hex digits naming ``path`` (normalised as given): the same path, the same digits."""
    return hashlib.sha256(os.path.normpath(str(path)).encode("utf-8", "surrogateescape")
                          ).hexdigest()[:8]


def output_names(subs) -> list:
    """A distinct, safe folder name per submission: never a reserved output name, never
    longer than :data:`MAX_NAME` characters, unique without regard to case.

    Names that would collide (two ``alice`` folders from two sections) all get a short
    hash of their path, ``alice-3f2a9c01``: the folder depends on the path alone, never
    on the order the submissions were given in.
    """
    bases = [safe_name(sub.original or sub.name) for sub in subs]
    counts: dict = {}
    for base in bases:
        counts[base.casefold()] = counts.get(base.casefold(), 0) + 1
    names, used = [], set()
    for sub, base in zip(subs, bases):
        name = base
        if counts[base.casefold()] > 1 or base.casefold() in RESERVED:
            name = f"{base[:MAX_NAME - 9]}-{path_hash(sub.path)}"
        k = 1
        while name.casefold() in used:          # the same path given twice
            k += 1
            name = f"{base[:MAX_NAME - 12]}-{path_hash(sub.path)}-{k}"
        used.add(name.casefold())
        names.append(name)
    return names


def canonical_key(item: Collected) -> tuple:
    """The rows' order: name (NFC, case-folded), then path, then files."""
    return (unicodedata.normalize("NFC", item.name).casefold(), os.path.normpath(item.path),
            item.files or ())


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
    text += "".join("\n" + line for line in _late_lines(sub))          # B2
    if sub.sandbox:
        text += "\n" + MODE_NOTES.get(sub.sandbox, f"sandbox: {sub.sandbox}")
    # Gradescope's schema has no top-level maximum: it goes where extra fields belong.
    data = {"score": sub.score, "output": printable(text), "visibility": "visible",
            "stdout_visibility": "hidden", "tests": tests,
            "extra_data": {"max_score": sub.max_score(exercises)}}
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
    parts = [f"Submission: {sub.original or sub.name}"]
    if sub.student is not None:
        parts.append(f"Student: {sub.student.name} ({sub.student.id})")
    parts += [f"! {e}" for e in sub.errors]
    if instructor:
        parts += [f"! flag: {f}" for f in sub.flags]
        parts += [f"! identity: {i}" for i in sub.issues]
        parts += [f"! {ex_id}: {d}" for ex_id, r in sorted(sub.exercises.items())
                  for d in getattr(r, "hidden_details", [])]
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
    parts += _late_lines(sub)                                           # B2
    parts.append(f"Total: {fmt_points(sub.score)} / {fmt_points(sub.max_score(exercises))}")
    if sub.sandbox:
        parts.append(MODE_NOTES.get(sub.sandbox, f"sandbox: {sub.sandbox}"))
    return printable("\n".join(parts)) + "\n"


NO_NOTEBOOK = "no notebook for this exercise"


def _late_lines(sub: SubmissionResult) -> list:
    """B2: the feedback's lines about lateness (none without an assignment)."""
    if not sub.assignment:
        return []
    from .assignments import feedback_lines

    return [f"Assignment: {sub.assignment}"] + feedback_lines(
        sub.late, fmt_points(sub.score_before_penalty), fmt_points(sub.score))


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

#: grades.csv's columns before the exercises' and after them (see :func:`grades_csv`).
IDENTITY_COLUMNS = ("submission", "name", "student", "id", "email", "path")
RESULT_COLUMNS = ("total", "max", "errors", "flags", "issues")


def _identity(sub: SubmissionResult) -> list:
    st = sub.student
    return [sub.name, printable(sub.original, newlines=False),
            st.name if st else "", st.id if st else "", st.email if st else sub.email,
            printable(sub.path, newlines=False)]


def grades_csv(subs, exercises: dict, registry_errors: dict) -> str:
    """The gradebook: a "Points Possible" row with each exercise's maximum, then a row
    per submission.

    Columns: ``submission`` (its output folder), ``name`` (as submitted, Unicode kept),
    ``student``, ``id`` and ``email`` (from the roster: empty when unmatched), ``path``
    (the exact path graded), a score per exercise, ``total``, ``max``, ``errors``,
    ``flags`` (copied code) and ``issues`` (identity problems: not in the roster, a
    duplicate).  The rows are in :func:`canonical_key`'s order.
    """
    ids = sorted(set(exercises) | set(registry_errors))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    # With an assignment, the late policy's columns follow (lmgrade.assignments).
    from .assignments import ROW_COLUMNS, row_fields

    late_columns = list(ROW_COLUMNS) if any(s.assignment for s in subs) else []
    writer.writerow([*IDENTITY_COLUMNS, *ids, *RESULT_COLUMNS, *late_columns])
    maxima = [fmt_points(exercises[e].max_score) if e in exercises else "0" for e in ids]
    full = fmt_points(sum(exercises[e].max_score for e in ids if e in exercises))
    writer.writerow([POINTS_POSSIBLE, "", "", "", "", "", *maxima, full, full, "", "", "",
                     *([""] * (len(late_columns) - 1)), *([full] if late_columns else [])])
    for sub in subs:
        row = _identity(sub)
        for ex_id in ids:
            r = sub.exercises.get(ex_id)
            row.append(fmt_points(r.score) if r is not None else
                       ("0" if ex_id in sub.attempted else ""))
        row += [fmt_points(sub.score), fmt_points(sub.max_score(exercises)),
                printable(error_summary(sub), newlines=False),
                printable("; ".join(sub.flags), newlines=False),
                printable("; ".join(sub.issues), newlines=False)]
        if late_columns:
            row += row_fields(sub.late, fmt_points(sub.score_before_penalty))
        writer.writerow(row)
    return buf.getvalue()


def mapping_csv(subs) -> str:
    """``mapping.csv``: output folder -> exact path -> name as submitted -> student, with
    the download's layout and whether the LMS marked it late (Canvas's ``_LATE``)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["folder", "path", "name", "student", "id", "layout", "lms_late", "issues"])
    for sub in subs:
        st = sub.student
        writer.writerow([sub.name, printable(sub.path, newlines=False),
                         printable(sub.original, newlines=False), st.name if st else "",
                         st.id if st else "", sub.layout or "folder",
                         "yes" if sub.lms_late else "",
                         printable("; ".join(sub.issues), newlines=False)])
    return buf.getvalue()


LMS = ("canvas", "moodle")


def lms_csv(subs, lms: str, column: str = "Notebooks") -> str:
    """The gradebook as ``lms`` imports it: one row per matched student, one grade column.

    Canvas: ``Student, ID, SIS User ID, SIS Login ID, Section, <column>``, the ID being
    Canvas's (the roster's) and a "Points Possible" row first.  Moodle: an identifier
    column (``Email address`` when the roster gives emails, else ``ID number``) and the
    grade column.  Submissions without a student (unmatched, duplicate) are left out:
    they are in grades.csv's ``issues`` column and printed by ``grade``.
    """
    if lms not in LMS:
        raise ValueError(f"lms must be one of {', '.join(LMS)}, got {lms!r}")
    matched = sorted((s for s in subs if s.student is not None), key=lambda s: s.student.id)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    full = max((s.maximum or 0.0 for s in matched), default=0.0)
    if lms == "canvas":
        writer.writerow(["Student", "ID", "SIS User ID", "SIS Login ID", "Section", column])
        writer.writerow(["Points Possible", "", "", "", "", fmt_points(full)])
        for s in matched:
            st = s.student
            writer.writerow([st.name, st.id, st.sis_id, st.login, st.section,
                             fmt_points(s.score)])
    else:
        by_email = all(s.student.email for s in matched) and bool(matched)
        writer.writerow(["Email address" if by_email else "ID number", column])
        for s in matched:
            writer.writerow([s.student.email if by_email else s.student.id,
                             fmt_points(s.score)])
    return buf.getvalue()


def feedback_html(text: str, title: str) -> str:
    """The student's feedback.txt as a self-contained HTML page (for an LMS upload)."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title></head>\n<body>\n<pre>"
            f"{html.escape(text)}</pre>\n</body>\n</html>\n")


# --- the batch ----------------------------------------------------------------------------

_POOL_STATE = {}


def _init_pool(hidden, mode, solutions, only=None):
    from . import sandbox

    sandbox.forget_sandboxes()          # never share the parent's sandbox
    _POOL_STATE["registry"] = registry(hidden, only)
    _POOL_STATE["mode"] = mode
    _POOL_STATE["solutions"] = solutions


def _grade_item(item: Collected, exercises, registry_errors, **kw) -> SubmissionResult:
    sub = grade_submission(item.path, exercises=exercises, registry_errors=registry_errors,
                           files=item.files, name=item.name, **kw)
    sub.original, sub.layout = item.name, item.layout
    sub.lms_id, sub.email, sub.feedback_as = item.lms_id, item.email, item.feedback_as
    sub.lms_late = item.late
    if item.layout == "canvas":          # one folder holds everyone's: name the files
        sub.path = " | ".join(item.files)
    return sub


def _grade_in_pool(item, timeout, limits, fresh):
    exercises, registry_errors, _ = _POOL_STATE["registry"]
    return _grade_item(item, exercises, registry_errors, timeout=timeout, limits=limits,
                       sandbox=_POOL_STATE["mode"], fresh=fresh,
                       solutions=_POOL_STATE["solutions"])


MAX_POOL_RESTARTS = 3


def _grade_pool(items, jobs, timeout, hidden, limits, mode, fresh, exercises, solutions,
                only=None) -> list:
    """Grade ``items`` in ``jobs`` processes; a process that dies is replaced and the
    submissions it held are graded again (at most :data:`MAX_POOL_RESTARTS` times)."""
    ctx = multiprocessing.get_context("fork")
    done: dict = {}
    tries = dict.fromkeys(range(len(items)), 0)
    while len(done) < len(items):
        pending = [i for i in range(len(items)) if i not in done]
        with ProcessPoolExecutor(max_workers=min(jobs, len(pending)), mp_context=ctx,
                                 initializer=_init_pool,
                                 initargs=(hidden, mode, solutions, only)) as pool:
            futures = {pool.submit(_grade_in_pool, items[i], timeout, limits, fresh): i
                       for i in pending}
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    done[i] = fut.result()
                except BrokenProcessPool:
                    tries[i] += 1
                except Exception as exc:  # noqa: BLE001 - every submission gets its row
                    done[i] = _error_row(items[i], exercises,
                                         f"grader error: {type(exc).__name__}: {exc}")
        for i in pending:
            if i not in done and tries[i] >= MAX_POOL_RESTARTS:
                done[i] = _error_row(items[i], exercises,
                                     f"grader error: the grading process died "
                                     f"{MAX_POOL_RESTARTS} times while this submission "
                                     "was being graded")
    return [done[i] for i in range(len(items))]


def _error_row(item: Collected, exercises, message) -> SubmissionResult:
    s = SubmissionResult(item.name, item.path, original=item.name, layout=item.layout,
                         lms_id=item.lms_id, email=item.email)
    s.errors.append(message)
    s.attempted = sorted(exercises)
    return s


def submissions_of(paths, layout: str = "auto") -> list:
    """The submissions ``paths`` hold, one :class:`~lmgrade.collect.Collected` each, in a
    canonical order (name, case-folded, then path), whatever the order of ``paths``.

    A path that is a Canvas, Moodle or Gradescope download (:func:`detect_layout`; or
    any folder, with ``layout`` given) stands for all its students; any other path is
    one submission (a student's folder, or one notebook).  A path given twice counts once.
    """
    items, seen = [], set()
    for p in paths:
        p = Path(p)
        if layout != "auto" or (p.is_dir() and detect_layout(p) is not None):
            found = collect_download(p, layout)
        else:
            found = [Collected(submission_name(p), str(p), None, "")]
        for item in found:
            key = (os.path.normpath(item.path), item.files)
            if key not in seen:
                seen.add(key)
                items.append(item)
    return sorted(items, key=canonical_key)


def _path_keys(item: Collected) -> set:
    """The normalised paths a submission answers to: as given, and each of its files."""
    parts = [*item.path.split(" | "), *(item.files or ())]
    return {os.path.normcase(os.path.abspath(p)) for p in parts if p}


def given_times(items, submitted_at, students=None) -> list:
    """Per item of ``items`` (in their order), ``(datetime, source)`` from ``submitted_at``
    (see :func:`grade_batch`) or the download's metadata, else None.

    Raises
    ------
    ValueError
        A key names no submission of the batch (or a roster student who has none), or
        several; two keys name one submission; a time has no zone. Every such problem is
        named in the one message.
    """
    from .collect import TimeEntry, parse_time, read_submission_times

    if submitted_at is None:
        entries, source, where = [], "lms", "submitted_at"
    elif isinstance(submitted_at, (str, os.PathLike)):
        entries = read_submission_times(submitted_at)
        source, where = f"lms ({Path(submitted_at).name})", str(submitted_at)
    elif hasattr(submitted_at, "items"):
        entries = [TimeEntry(str(k), parse_time(v, f"submitted_at[{str(k)!r}]"), 0)
                   for k, v in submitted_at.items()]
        source, where = "lms", "submitted_at"
    else:
        raise TypeError("submitted_at must be a mapping {submission or student: datetime} "
                        f"or the path of a CSV file, got {type(submitted_at).__name__}")
    matched = [None] * len(items)
    if students and entries:
        from .roster import assign

        keys = [dict(lms_id=i.lms_id, email=i.email, name=i.name) for i in items]
        matched = [m.student for m in assign(keys, students)]
    paths = [_path_keys(i) for i in items]
    out: list = [None] * len(items)
    by_item: dict = {}
    problems = []
    for entry in entries:
        key, folded = entry.key, entry.key.casefold()
        at = f"{where}" + (f" line {entry.line}" if entry.line else "")
        path = os.path.normcase(os.path.abspath(key))
        hits = [k for k, item in enumerate(items)
                if path in paths[k] or key == item.lms_id
                or (item.email and folded == item.email.casefold())
                or (matched[k] is not None and (
                    key in (matched[k].id, matched[k].sis_id, matched[k].login)
                    or (matched[k].email and folded == matched[k].email.casefold())))]
        if not hits:
            student = next((s for s in students or () if key in (s.id, s.sis_id, s.login)
                            or (s.email and folded == s.email.casefold())), None)
            problems.append(
                f"{at}: {student.name} ({student.id}) has no submission in this batch"
                if student else
                f"{at}: no submission or student {key!r} in this batch (give a "
                "submission's path, or its student's LMS id, roster id or email)")
            continue
        if len(hits) > 1:
            problems.append(f"{at}: {key!r} names {len(hits)} submissions: "
                            + ", ".join(items[k].path for k in hits))
            continue
        k = hits[0]
        if k in by_item:
            problems.append(f"{at}: {items[k].path} has a time already ({by_item[k]})")
            continue
        by_item[k] = at
        if entry.when is not None:
            out[k] = (entry.when, source)
    if problems:
        raise ValueError("submission times: " + "; ".join(problems))
    for k, item in enumerate(items):
        if out[k] is None and item.submitted_at is not None:
            out[k] = (item.submitted_at, f"lms ({item.layout} metadata)")
    return out


def check_out_dir(out_dir, force: bool = False) -> None:
    """Refuse a non-empty ``out_dir`` unless ``force`` and it is an earlier grading output.

    Raises
    ------
    ValueError
        ``out_dir`` is a file, or not empty without ``force``, or (with ``force``) holds
        no ``grades.csv`` (it would not be this grader's to clean).
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out must be a folder, got the file {out_dir}")
    if not out_dir.is_dir() or not any(out_dir.iterdir()):
        return
    if not force:
        raise ValueError(f"out folder {out_dir} is not empty: pass --force (force=True) to "
                         "replace an earlier grading output there, or choose a new folder")
    if not (out_dir / "grades.csv").is_file():
        raise ValueError(f"out folder {out_dir} is not empty and holds no grades.csv: it is "
                         "not an earlier grading output, so it is not cleaned even with --force")


def grade_batch(paths, out_dir, *, jobs=1, timeout=None, hidden=None, limits=None,
                sandbox="auto", fresh=True, solutions=None, roster=None, force=False,
                lms=(), layout="auto", assignment=None, submitted_at=None,
                similarity=True) -> list:
    """Grade every submission in ``paths`` and write ``out_dir``; returns the results.

    Parameters
    ----------
    paths : list of submission folders or notebooks, or LMS download folders
        (:func:`submissions_of`); graded and written in a canonical order, so any
        order of ``paths`` gives the same files.
    out_dir : output folder (created private, 0700); must be new or empty, unless
        ``force`` (then an earlier output there is replaced entirely)
    jobs : submissions graded in parallel (one process each)
    timeout : CPU seconds per test (default: each test's own)
    hidden : folder (or file) of instructor-only tests; a missing, empty or broken one
        raises :class:`~lmgrade.hidden.HiddenTestsError` before anything is graded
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
    roster : path of the class roster CSV (:func:`lmgrade.roster.read_roster`), or a
        sequence of :class:`~lmgrade.roster.Student`; rows then carry the student's id,
        and unmatched or duplicate submissions an issue.
    force : replace an earlier grading output in ``out_dir``.
    lms : LMS names (``"canvas"``, ``"moodle"``) to write an importable CSV for
        (``canvas.csv``, ``moodle.csv``; needs ``roster``).
    layout : the download layout of ``paths`` (``"auto"``: recognised LMS downloads).
    assignment : lmgrade.assignments.Assignment, optional
        Grade only its exercises and apply its late policy (see :mod:`lmgrade.assignments`).
    submitted_at : mapping or path, optional
        The submission times the LMS reported: ``{key: datetime}`` (``submitted_from``
        ``lms``) or the path of a CSV (:func:`lmgrade.collect.read_submission_times`;
        ``submitted_from`` ``lms (<file name>)``). A key is a submission's path (as given,
        or one of its files) or its student's LMS id, roster id or email. A submission not
        in it is dated by the download's own metadata (Gradescope's ``:created_at:``,
        ``lms (gradescope metadata)``), else by its files' modification times. A key that
        names no submission of the batch, or a time without a zone, raises ValueError
        before anything is graded.
    similarity : bool
        Compare the submissions with the solutions, lmlib and each other
        (:mod:`lmgrade.similarity`): ``similarity.csv`` and the ``flags`` column.

    The instructor's hidden tests are loaded for this batch only: the registry is
    restored afterwards, so a long-lived process (a notebook, the test suite) that
    grades several batches never carries one batch's hidden tests into the next.
    """
    from .exercises import _LOADED_HIDDEN, EXERCISES

    saved_tests = {ex_id: list(ex.tests) for ex_id, ex in EXERCISES.items()}
    saved_loaded = set(_LOADED_HIDDEN)
    try:
        return _grade_batch(paths, out_dir, jobs=jobs, timeout=timeout, hidden=hidden,
                            limits=limits, sandbox=sandbox, fresh=fresh, solutions=solutions,
                            roster=roster, force=force, lms=tuple(lms), layout=layout,
                            assignment=assignment, submitted_at=submitted_at,
                            similarity=similarity)
    finally:
        for ex_id, tests in saved_tests.items():
            EXERCISES[ex_id].tests[:] = tests
        _LOADED_HIDDEN.clear()
        _LOADED_HIDDEN.update(saved_loaded)


def _roster(roster):
    from .roster import read_roster

    if roster is None or isinstance(roster, (list, tuple)):
        return roster
    return read_roster(roster)


def _grade_batch(paths, out_dir, *, jobs, timeout, hidden, limits, sandbox, fresh,
                 solutions, roster, force, lms, layout, assignment=None, submitted_at=None,
                 similarity=True) -> list:
    from .roster import assign
    from .similarity import default_solutions

    check_out_dir(out_dir, force)
    for name in lms:
        if name not in LMS:
            raise ValueError(f"lms must be among {', '.join(LMS)}, got {name!r}")
    students = _roster(roster)
    if lms and students is None:
        raise ValueError("lms export needs a roster (--roster): the LMS imports by its ids")
    if solutions is None:
        solutions = default_solutions()            # None where lmlib is installed alone
    elif not Path(solutions).is_dir():
        raise ValueError(f"solutions must be a folder of worked notebooks, got {str(solutions)!r}")
    else:
        solutions = Path(solutions)
    only = None if assignment is None else tuple(assignment.exercises)
    if similarity:
        from .similarity import engine_problem

        if engine_problem():
            raise ValueError(engine_problem())
    # The hidden tests first: a missing or broken folder stops here, before any grading.
    # ``exercises`` is the set graded (an assignment's, with ``only``): it sets the maximum.
    exercises, registry_errors, _ = registry(hidden, only)
    items = submissions_of(paths, layout)
    times = given_times(items, submitted_at, students)      # bad times stop here, too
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
    if jobs > 1 and len(items) > 1:
        probe.close()
    paths = [Path(p) for p in paths]
    if mode == "uid":           # the private uid must not read submissions, tests or output
        check_uid_isolation([*paths, out_dir, *([hidden] if hidden else [])])
    # The student views are built once, here, and inherited by the pool's processes.
    from .view import view_for

    for ex in exercises.values():
        view_for(ex)
    if jobs <= 1 or len(items) <= 1:
        subs = [_grade_item(item, exercises, registry_errors, timeout=timeout, limits=limits,
                            sandbox=mode, fresh=fresh, solutions=solutions)
                for item in items]
    else:
        subs = _grade_pool(items, jobs, timeout, hidden, limits, mode, fresh, exercises,
                           solutions, only)
    for sub in subs:
        sub.maximum = sub.max_score(exercises)      # while the hidden tests are loaded
    if students is not None:
        keys = [dict(lms_id=s.lms_id, email=s.email, name=s.original) for s in subs]
        for sub, m in zip(subs, assign(keys, students)):
            sub.student, sub.claimed = m.student, m.claimed
            if m.issue:
                sub.issues.append(m.issue)
    # The late policy, then copy similarity (its flags are filled in write_outputs, once
    # the output names are known).
    if assignment is not None:
        from .assignments import SubmissionTime, lateness, submission_files, submission_time

        for sub, given, item in zip(subs, times, items):     # subs are in items' order
            sub.assignment = assignment.name
            if item.time_note and not given:
                sub.issues.append(item.time_note)
            when = SubmissionTime(*given) if given else submission_time(
                submission_files(sub.path, sub.notebooks))
            sub.late = None if when is None else lateness(assignment, when)
            if sub.late is not None and sub.layout == "canvas" and not given and (
                    sub.lms_late != (sub.late.late_days > 0)):
                sub.issues.append(
                    f"Canvas marks this submission {'late' if sub.lms_late else 'on time'}, "
                    "but its files' times say otherwise: give the LMS's time with "
                    "--submitted-at FILE (its files' times were used)")
    report = None
    if similarity:
        from .similarity import compare_batch

        report = compare_batch([s.notebooks for s in subs], exercises, solutions=solutions)
    write_outputs(subs, Path(out_dir), exercises, registry_errors, lms=lms, similarity=report)
    return subs


def write_outputs(subs, out_dir: Path, exercises, registry_errors, *, lms=(),
                  similarity=None) -> None:
    """Write every file into a temporary folder beside ``out_dir``, then move them in.

    ``out_dir`` is created 0700.  Whatever an earlier run left in it is removed first
    (:func:`check_out_dir` has refused a folder that is not an earlier output), so no
    stale student folder survives: the folder holds this batch's files only.  With
    ``similarity`` (a :class:`lmgrade.similarity.SimilarityReport`), ``similarity.csv`` is
    written and its flags are added to each submission's.
    """
    out_dir = Path(out_dir)
    check_out_dir(out_dir, force=True)          # never clean a folder that is not ours
    out_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(out_dir, 0o700)
    names = output_names(subs)
    for sub, name in zip(subs, names):
        base = safe_name(sub.original or sub.name)
        if name != base and base.casefold() not in RESERVED:
            sub.issues.append(f"another submission has the same name ({base}): this one's "
                              f"folder is {name}")
        sub.name = name
    if similarity is not None:                                          # B2
        from .similarity import flag_texts

        for sub, texts in zip(subs, flag_texts(similarity, names)):
            sub.flags += texts
    staging = Path(tempfile.mkdtemp(prefix=".grading-", dir=out_dir))
    try:
        for sub in subs:
            folder = staging / sub.name
            folder.mkdir()
            (folder / "results.json").write_text(results_json(sub, exercises), encoding="utf-8")
            text = feedback_text(sub, exercises)
            (folder / "feedback.txt").write_text(text, encoding="utf-8")
            page = feedback_html(text, f"Feedback: {sub.original or sub.name}")
            (folder / "feedback.html").write_text(page, encoding="utf-8")
            if sub.feedback_as:
                # Zip this folder's contents for the LMS's bulk feedback upload.
                target = staging / "lms_feedback" / sub.layout / sub.feedback_as
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_text(page, encoding="utf-8")
            inst = staging / "instructor" / sub.name
            inst.mkdir(parents=True)
            (inst / "feedback.txt").write_text(feedback_text(sub, exercises, instructor=True),
                                               encoding="utf-8")
        (staging / "mapping.csv").write_text(mapping_csv(subs), encoding="utf-8")
        for name in lms:
            (staging / f"{name}.csv").write_text(lms_csv(subs, name), encoding="utf-8")
        (staging / "grades.csv").write_text(grades_csv(subs, exercises, registry_errors),
                                            encoding="utf-8")
        for old in out_dir.iterdir():
            if old == staging:
                continue
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old)
            else:
                old.unlink()
        if similarity is not None:                                      # B2
            from .similarity import similarity_csv

            (staging / "similarity.csv").write_text(similarity_csv(similarity, names),
                                                    encoding="utf-8")
        for entry in sorted(staging.iterdir(), key=lambda p: p.name == "grades.csv"):
            os.replace(entry, out_dir / entry.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
