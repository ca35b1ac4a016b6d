"""Grade notebooks in the sandbox: one notebook (``check``) or a batch of submissions.

A submission is a student's folder of notebooks, or a single notebook; each notebook
is matched to an exercise by the id at the start of its file name (``ex03*.ipynb``).
For each submission the grader writes ``results.json`` (Gradescope's schema) and
``feedback.txt``, and one row of ``grades.csv``.  Files are written only after every
submission has been graded, with no timestamps: grading the same submissions twice
writes the same bytes.

Integrity, besides the sandbox itself (:mod:`lmlib.grading.sandbox`): when the grader
runs as root each grading slot's workers run under a private unprivileged uid (so
they cannot write the repository, the tests or the output folder, and everything
they leave running is killed); when it does not, the lmlib package and the
hidden-test folder are hashed before and after each submission, and a submission
during which they changed is reported, given 0, and the files are restored.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import multiprocessing
import os
import re
import time
from concurrent.futures import ProcessPoolExecutor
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
from .sandbox import Limits, SandboxStudent, Session
from .spec import SandboxError

LMLIB_DIR = Path(__file__).resolve().parents[1]
BASE_UID = 200000


def private_uid() -> int:
    """The unprivileged uid (and gid) of this grading process's workers.

    Derived from the process id, so two graders running at the same time (two pytest
    sessions, a batch and a check) never share a uid: each kills every process of its
    own uid after each exercise, and must not touch the other's workers.
    """
    return BASE_UID + os.getpid()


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


def grade_notebook(exercise, path, *, timeout=None, limits=None, uid="auto", gid=None,
                   tests=None) -> ExerciseResult:
    """Run ``exercise``'s tests (default: all, hidden too) on the graded cells of ``path``.

    ``uid="auto"``: drop to the unprivileged :func:`private_uid` when running as root;
    None: never drop.
    """
    limits = limits or Limits()
    if timeout is not None:
        # Running the graded cells only defines functions: the per-test limit (at least
        # 5 s) is plenty, and an infinite loop at import is caught as quickly.
        limits = dataclasses.replace(limits, setup_timeout=max(float(timeout), 5.0))
    if uid == "auto":
        uid = private_uid() if os.geteuid() == 0 else None
    if uid is not None and gid is None:
        gid = uid
    result = ExerciseResult(exercise.id, exercise.title)
    chosen = exercise.tests if tests is None else tests
    try:
        cells, notes = graded_cells(path)
    except NotebookError as exc:
        result.errors.append(str(exc))
        result.tests = _failed_all(exercise, "not run: the notebook could not be read")
        result.tests = [t for t in result.tests if any(t.name == c.name for c in chosen)]
        return result
    result.notes += notes
    session = Session(exercise, cells, limits=limits, uid=uid, gid=gid)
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
            # A notebook whose every test loops forever must not hold up the batch for
            # (tests x timeout) seconds: past the budget, the remaining tests fail at once.
            if time.monotonic() - started > limits.budget:
                raise SandboxError(f"not run: this exercise's time budget "
                                   f"({limits.budget:g} s) was used up by earlier tests")
            session.begin_test(seconds)

        result.tests = run_tests(exercise, SandboxStudent(session), tests=chosen,
                                 timeout=timeout, begin=begin, take_output=session.take_output)
    finally:
        session.close()
    crashes: dict = {}
    for t in result.tests:
        if t.grader_error:
            result.errors.append(f"grader error in test {t.name}: {t.message.splitlines()[0]}")
        elif t.message.startswith(("timed out", "the worker", "not run: this exercise's")):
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


def _tree_digest(paths) -> dict:
    digest = {}
    for root in paths:
        root = Path(root)
        if not root.exists():
            continue
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file()
                                                     and "__pycache__" not in p.parts)
        for p in files:
            try:
                digest[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
            except OSError:
                digest[str(p)] = "unreadable"
    return digest


class Guard:
    """Hashes (and keeps a copy of) the grader's files, to detect and undo tampering."""

    def __init__(self, paths):
        self.paths = [Path(p) for p in paths if p]
        self.copy = {}
        for root in self.paths:
            files = [root] if root.is_file() else [p for p in root.rglob("*") if p.is_file()
                                                   and "__pycache__" not in p.parts]
            for p in files:
                try:
                    self.copy[str(p)] = p.read_bytes()
                except OSError:
                    pass
        self.digest = _tree_digest(self.paths)

    def changed(self) -> list:
        now = _tree_digest(self.paths)
        keys = sorted(set(now) | set(self.digest))
        return [k for k in keys if now.get(k) != self.digest.get(k)]

    def restore(self, changed) -> None:
        for key in changed:
            path = Path(key)
            try:
                if key in self.copy:
                    path.write_bytes(self.copy[key])
                elif path.exists():
                    path.unlink()
            except OSError:
                pass


_SLOT = {"drop": False}


def _drop_uid():
    return (private_uid(), private_uid()) if _SLOT["drop"] else (None, None)


def grade_submission(path, *, exercises, registry_errors, timeout=None, limits=None,
                     guard_paths=()) -> SubmissionResult:
    """Grade every notebook of one submission (never raises)."""
    path = Path(path)
    sub = SubmissionResult(name=path.stem if path.is_file() else path.name, path=str(path))
    uid, gid = _drop_uid()
    guard = Guard(guard_paths) if guard_paths else None
    all_ids = sorted(set(exercises) | set(registry_errors))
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
        sub.attempted = all_ids
        missing = [e for e in all_ids if e not in plan]
    elif path.is_file() or path.is_symlink():
        ex_id = exercise_id_of(path)
        if ex_id is None or ex_id not in all_ids:
            sub.errors.append(f"cannot tell which exercise {path.name} is: its name must start "
                              f"with an exercise id ({', '.join(all_ids)})")
            return sub
        plan, missing = {ex_id: path}, []
        sub.attempted = [ex_id]
    else:
        sub.errors.append(f"{path} does not exist")
        sub.attempted = all_ids
        missing = all_ids
        plan = {}
    for ex_id in registry_errors:
        if ex_id in sub.attempted:
            sub.exercises[ex_id] = ExerciseResult(ex_id, "?", errors=[
                f"grader error: {registry_errors[ex_id]}"], max_override=0.0)
    for ex_id in missing:
        if ex_id in exercises:
            r = ExerciseResult(ex_id, exercises[ex_id].title,
                               _failed_all(exercises[ex_id], "not run: no notebook"))
            r.errors.append(f"{NO_NOTEBOOK} (expected a file named {ex_id}*.ipynb)")
            sub.exercises[ex_id] = r
    for ex_id, nb_path in sorted(plan.items()):
        if ex_id in registry_errors:
            continue
        try:
            sub.exercises[ex_id] = grade_notebook(exercises[ex_id], nb_path, timeout=timeout,
                                                  limits=limits, uid=uid, gid=gid)
        except Exception as exc:  # noqa: BLE001 - every submission gets its row
            r = ExerciseResult(ex_id, exercises[ex_id].title,
                               _failed_all(exercises[ex_id], "not graded: grader error"))
            r.errors.append(f"grader error: {type(exc).__name__}: {exc}")
            sub.exercises[ex_id] = r
    if guard is not None:
        changed = guard.changed()
        if changed:
            guard.restore(changed)
            shown = ", ".join(os.path.relpath(c, LMLIB_DIR.parent) for c in changed[:5])
            sub.errors.append(f"tampering detected: grader files changed while this submission "
                              f"ran ({shown}); they were restored and the submission scores 0")
            for r in sub.exercises.values():
                for t in r.tests:
                    t.score, t.passed = 0.0, False
                    t.message = "scored 0: tampering detected (see the errors)"
    return sub


# --- outputs ----------------------------------------------------------------------------

def _safe_name(name: str) -> str:
    name = re.sub(r"[^\w.-]+", "_", name).strip("._") or "submission"
    return name


def results_json(sub: SubmissionResult, exercises: dict) -> str:
    tests = []
    for ex_id, r in sorted(sub.exercises.items()):
        for t in r.tests:
            if t.hidden:
                output = "hidden test: " + ("passed" if t.passed else "failed")
            else:
                output = "\n".join(test_feedback(t)) or (t.doc if t.passed else "")
            tests.append({"name": f"{ex_id} {t.name}", "score": t.score, "max_score": t.points,
                          "status": "passed" if t.passed else "failed", "output": output,
                          "visibility": "hidden" if t.hidden else "visible"})
    problems = list(sub.errors) + [f"{ex_id}: {e}" for ex_id, r in sorted(sub.exercises.items())
                                   for e in r.errors]
    data = {"score": sub.score, "max_score": sub.max_score(exercises),
            "output": "\n".join(problems) if problems else "All notebooks were graded.",
            "visibility": "visible", "stdout_visibility": "hidden", "tests": tests}
    return json.dumps(data, indent=1, ensure_ascii=True) + "\n"


def feedback_text(sub: SubmissionResult, exercises: dict) -> str:
    parts = [f"Submission: {sub.name}"]
    parts += [f"! {e}" for e in sub.errors]
    for ex_id, r in sorted(sub.exercises.items()):
        parts.append("")
        if r.errors and r.errors[0].startswith(NO_NOTEBOOK):
            parts.append(f"{ex_id}: {r.title}\n  ! {r.errors[0]}\n"
                         f"Score: 0 / {fmt_points(r.max_score)}")
        else:
            parts.append(format_table(r, reveal_hidden=False))
    parts.append("")
    parts.append(f"Total: {fmt_points(sub.score)} / {fmt_points(sub.max_score(exercises))}")
    return "\n".join(parts) + "\n"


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


def grades_csv(subs, exercises: dict, registry_errors: dict) -> str:
    ids = sorted(set(exercises) | set(registry_errors))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["submission", *ids, "total", "max", "errors"])
    for sub in subs:
        row = [sub.name]
        for ex_id in ids:
            r = sub.exercises.get(ex_id)
            row.append(fmt_points(r.score) if r is not None else
                       ("0" if ex_id in sub.attempted else ""))
        row += [fmt_points(sub.score), fmt_points(sub.max_score(exercises)), error_summary(sub)]
        writer.writerow(row)
    return buf.getvalue()


# --- the batch ----------------------------------------------------------------------------

_POOL_STATE = {}


def _init_pool(hidden, drop):
    from . import sandbox

    sandbox._ZYGOTE = None          # never share the parent's fork server
    _SLOT["drop"] = drop
    _POOL_STATE["registry"] = registry(hidden)


def _grade_in_pool(path, timeout, limits, guard_paths):
    exercises, registry_errors, _ = _POOL_STATE["registry"]
    return grade_submission(path, exercises=exercises, registry_errors=registry_errors,
                            timeout=timeout, limits=limits, guard_paths=guard_paths)


def grade_batch(paths, out_dir, *, jobs=1, timeout=None, hidden=None, limits=None,
                drop_privileges=None) -> list:
    """Grade every submission in ``paths`` and write ``out_dir``; returns the results."""
    exercises, registry_errors, hidden_problems = registry(hidden)
    drop = (os.geteuid() == 0) if drop_privileges is None else bool(drop_privileges)
    # With privileges dropped the workers cannot write these files, and a change seen
    # during grading is someone else's edit, which must not be "restored".
    guard_paths = [] if drop else [LMLIB_DIR] + ([Path(hidden)] if hidden else [])
    paths = [Path(p) for p in paths]
    if jobs <= 1 or len(paths) <= 1:
        _SLOT["drop"] = drop
        subs = [grade_submission(p, exercises=exercises, registry_errors=registry_errors,
                                 timeout=timeout, limits=limits, guard_paths=guard_paths)
                for p in paths]
    else:
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_pool,
                                 initargs=(hidden, drop)) as pool:
            futures = [pool.submit(_grade_in_pool, p, timeout, limits, guard_paths)
                       for p in paths]
            subs = []
            for p, fut in zip(paths, futures):
                try:
                    subs.append(fut.result())
                except Exception as exc:  # noqa: BLE001 - every submission gets its row
                    s = SubmissionResult(p.stem if p.suffix else p.name, str(p))
                    s.errors.append(f"grader error: {type(exc).__name__}: {exc}")
                    s.attempted = sorted(exercises)
                    subs.append(s)
    for sub in subs:
        sub.errors = hidden_problems + sub.errors
    write_outputs(subs, Path(out_dir), exercises, registry_errors)
    return subs


def write_outputs(subs, out_dir: Path, exercises, registry_errors) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    used = set()
    for sub in subs:
        base = _safe_name(sub.name)
        name, k = base, 1
        while name in used:
            k += 1
            name = f"{base}-{k}"
        used.add(name)
        sub.name = name
        folder = out_dir / name
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "results.json").write_text(results_json(sub, exercises), encoding="utf-8")
        (folder / "feedback.txt").write_text(feedback_text(sub, exercises), encoding="utf-8")
    (out_dir / "grades.csv").write_text(grades_csv(subs, exercises, registry_errors),
                                        encoding="utf-8")
