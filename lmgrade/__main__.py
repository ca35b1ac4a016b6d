"""Command line: ``python -m lmgrade check NOTEBOOK`` or ``... grade SUBMISSION... --out DIR``.

``check`` runs one notebook's tests in the sandbox and prints the same table as the
notebook's check cell; the exit status is 0 only when every test passes.  Without
bubblewrap (a laptop, macOS) it runs the same worker without namespaces, with the
same student view of lmlib and the same limits, and says so in one line.

``grade`` grades a batch: each SUBMISSION is a student's folder of notebooks, a single
notebook, or an LMS bulk download (Canvas, Moodle, Gradescope: one submission per student;
``collect`` lists them).  It writes DIR/grades.csv, DIR/mapping.csv (folder -> path ->
student) and, per submission, DIR/<name>/results.json (Gradescope's format),
DIR/<name>/feedback.txt and .html, and DIR/instructor/<name>/feedback.txt; with
``--roster`` rows carry the LMS id, with ``--lms`` a Canvas or Moodle import file is
written beside.  It refuses a non-empty DIR without ``--force``, a broken ``--hidden``
before grading, and to run submissions without a sandbox unless given ``--no-sandbox``.

``--term FILE`` (check, grade, release, gradescope) puts a term's variant of the exercises in
force (:mod:`lmgrade.variants`); without it a release's shipped term, else the lesson's.

Each subcommand is a ``_name(args)`` function registered in :func:`build_parser`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _add_sandbox_options(p) -> None:
    p.add_argument("--sandbox", choices=("auto", "bwrap", "uid", "none"), default="auto",
                   help="protection mode (default auto: bubblewrap when it runs here, else a "
                        "private uid when root)")
    p.add_argument("--no-sandbox", dest="sandbox", action="store_const", const="none",
                   help="run the submissions' code without any isolation (trusted code only)")


def _add_term_option(p, what: str) -> None:
    p.add_argument("--term", default=None,
                   help=f"the term file whose variant {what} (see term.example.toml; "
                        "'none': the lesson's conventions; default: the term a release "
                        "ships in lmgrade/term.json, else none)")


def _term_refusal(args) -> str | None:
    """Validate ``--term`` and put it in force for this process and its children (the
    grading pool, the check's child); the message that stops the command, or None."""
    from .variants import TERM_ENV, TermError, active_term

    term = getattr(args, "term", None)
    if term is not None:
        os.environ[TERM_ENV] = term if term.strip() in ("", "none") else str(Path(term).resolve())
    try:
        active_term()
    except TermError as exc:
        return f"error: {exc}"
    return None


def _hidden_refusal(hidden) -> str | None:
    """The message that stops ``check``, ``grade`` and ``gradescope`` alike when the
    ``--hidden`` tests cannot be used (printed to stderr, exit status 2), else None."""
    from .hidden import HiddenTestsError, load_hidden, refusal

    if hidden is None:
        return None
    try:
        load_hidden(hidden)
    except HiddenTestsError as exc:
        return refusal(exc)
    return None


def _check(args) -> int:
    from .grade import grade_notebook, registry
    from .local import CHECK_CELL_ENV, notebook_notes
    from .notebook import exercise_id_of
    from .runner import format_table
    from .sandbox import MODE_NOTES, SandboxUnavailable

    refused = _term_refusal(args) or _hidden_refusal(args.hidden)
    if refused:
        print(refused, file=sys.stderr)
        return 2
    exercises, registry_errors, _ = registry(args.hidden)
    path = Path(args.notebook)
    ex_id = exercise_id_of(path)
    if ex_id in registry_errors:
        print(f"{ex_id}: grader error: {registry_errors[ex_id]}")
        return 2
    if ex_id not in exercises:
        print(f"{path.name}: cannot tell which exercise this is: the file name must hold "
              f"an exercise id ({', '.join(exercises)})")
        return 2
    exercise = exercises[ex_id]
    tests = exercise.tests if args.hidden else [t for t in exercise.tests if not t.hidden]
    try:
        result = grade_notebook(exercise, path, timeout=args.timeout, tests=tests,
                                sandbox=args.sandbox)
    except SandboxUnavailable as exc:
        print(f"cannot check {path.name}: {exc}")
        return 2
    if not os.environ.get(CHECK_CELL_ENV):    # the check cell has printed these already
        result.notes += notebook_notes(path, exercise.functions)

    if result.sandbox == "none":
        print(f"note: {MODE_NOTES['none']}")
    print(format_table(result))
    return 0 if result.passed_all else 1


def _grade(args) -> int:
    from .grade import grade_batch
    from .runner import fmt_points
    from .sandbox import SandboxUnavailable

    refused = _term_refusal(args) or _hidden_refusal(args.hidden)
    if refused:
        print(refused, file=sys.stderr)
        return 2
    lms = ("canvas", "moodle") if args.lms == "both" else ((args.lms,) if args.lms else ())
    try:
        # --- B2: an assignment chooses the exercises and the late policy
        assignment = None
        if args.assignment is not None:
            from .assignments import find_assignment
            from .exercises import EXERCISES, REGISTRY_ERRORS

            assignment = find_assignment(args.assignment, args.assignments,
                                         known=set(EXERCISES) | set(REGISTRY_ERRORS))
        # --- end B2
        if args.submitted_at is not None and assignment is None:
            raise ValueError("--submitted-at needs --assignment: the times are compared "
                             "with its due date")
        subs = grade_batch(args.submissions, args.out, jobs=args.jobs, timeout=args.timeout,
                           hidden=args.hidden, sandbox=args.sandbox, solutions=args.solutions,
                           roster=args.roster, force=args.force, lms=lms, layout=args.layout,
                           assignment=assignment, similarity=args.similarity,
                           submitted_at=args.submitted_at)
    except (SandboxUnavailable, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .similarity import default_solutions

    compared = args.solutions or default_solutions()
    from .exercises import EXERCISES as EVERY

    for sub in subs:
        who = f" [{sub.student.name}, {sub.student.id}]" if sub.student is not None else ""
        maximum = sub.maximum if sub.maximum is not None else sub.max_score(EVERY)
        print(f"{sub.name}: {fmt_points(sub.score)} / {fmt_points(maximum)}{who}")
    issues = [(sub, i) for sub in subs for i in sub.issues]
    if issues:
        print(f"IDENTITY ISSUES ({len(issues)}): check these rows before importing grades "
              "(a row with an issue from the roster has no student id)")
        for sub, issue in issues:
            print(f"  ! {sub.name} ({sub.path}): {issue}")
    if args.roster:
        from .roster import Match, read_roster, without_submission

        roster = read_roster(args.roster)
        absent = without_submission([Match(s.student, "", s.claimed) for s in subs], roster)
        if absent:
            print(f"no submission from {len(absent)} student(s) of the roster: "
                  + ", ".join(f"{s.name} ({s.id})" for s in absent))
    mode = subs[0].sandbox if subs else args.sandbox
    count = f"{len(subs)} submission" + ("" if len(subs) == 1 else "s")
    print(f"wrote {Path(args.out) / 'grades.csv'} and mapping.csv ({count}; sandbox: {mode})")
    for name in lms:
        print(f"wrote {Path(args.out) / (name + '.csv')}: import it in {name.capitalize()}")
    # --- B2
    if args.similarity:
        print(f"wrote {Path(args.out) / 'similarity.csv'}: every graded function compared with "
              "lmlib, the other submissions" + (
                  f" and the solutions (from {compared})" if compared else
                  " (no solutions folder here: pass --solutions to compare with them too)"))
    flagged = sum(bool(s.flags) for s in subs)
    print(f"flags: {flagged} submission" + ("" if flagged == 1 else "s") +
          " with code shared with lmlib, the solution or a classmate (see the flags column)")
    if assignment is not None:
        print(f"assignment {assignment.name}: {', '.join(assignment.exercises)}, due "
              f"{assignment.due.isoformat()}")
    # --- end B2
    return 0


def _collect(args) -> int:
    from .collect import collect, times_csv

    try:
        found = collect(args.download, args.layout)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for c in found:
        ident = ", ".join(f"{k} {v}" for k, v in (("id", c.lms_id), ("email", c.email)) if v)
        when = (f"; submitted {c.submitted_at.isoformat()}" if c.submitted_at else "") + (
            "; marked late" if c.late else "")
        print(f"{c.name} ({c.layout}{'; ' + ident if ident else ''}{when}): "
              f"{len(c.files)} notebook(s)")
        for f in c.files:
            print(f"    {f}")
    if args.times:
        if Path(args.times).exists():
            print(f"error: {args.times} exists: choose a new file for --times", file=sys.stderr)
            return 2
        Path(args.times).write_text(times_csv(found), encoding="utf-8")
        print(f"wrote {args.times}: the submission times the download gives; fill in the "
              "blank ones from the LMS and pass it to `grade --submitted-at`")
    print(f"{len(found)} submission(s); grade them with "
          f"`python -m lmgrade grade {args.download} --out DIR [--roster ROSTER.csv]`")
    return 0


def _release(args) -> int:
    from .release import main as release

    refused = _term_refusal(args)
    if refused:
        print(refused, file=sys.stderr)
        return 2
    return release(args)


def _gradescope(args) -> int:
    from .gradescope import main as gradescope

    refused = _term_refusal(args) or _hidden_refusal(args.hidden)
    if refused:
        print(refused, file=sys.stderr)
        return 2
    return gradescope(args)


def _links(args) -> int:
    from .links import main as links

    return links(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m lmgrade",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="run one notebook's tests in the sandbox")
    p.add_argument("notebook")
    p.add_argument("--timeout", type=float, default=None,
                   help="CPU seconds per test (default: each test's own)")
    p.add_argument("--hidden", default=None, help="folder of extra (hidden) test files")
    _add_term_option(p, "the check grades")
    _add_sandbox_options(p)
    p.set_defaults(run=_check)
    p = sub.add_parser("grade", help="grade a batch of submissions")
    p.add_argument("submissions", nargs="+", help="folders of notebooks, or notebooks")
    p.add_argument("--out", required=True, help="output folder (created private, 0700)")
    p.add_argument("--jobs", type=int, default=1, help="submissions graded in parallel")
    p.add_argument("--timeout", type=float, default=None,
                   help="CPU seconds per test (default: each test's own)")
    p.add_argument("--hidden", default=None,
                   help="folder (or .py file) of instructor-only tests; a missing or broken "
                        "one stops the run before grading")
    p.add_argument("--roster", default=None,
                   help="class roster CSV (Canvas or Moodle export, or id,name,email): rows "
                        "get the student's LMS id; unmatched and duplicate submissions are "
                        "reported")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier grading output in --out (default: refuse a "
                        "non-empty folder)")
    p.add_argument("--lms", choices=("canvas", "moodle", "both"), default=None,
                   help="also write canvas.csv / moodle.csv for the LMS's import (needs "
                        "--roster)")
    p.add_argument("--layout", choices=("auto", "canvas", "moodle", "gradescope", "plain"),
                   default="auto", help="the layout of download folders given (default: "
                                        "Canvas, Moodle and Gradescope downloads are "
                                        "recognised; plain: a folder per student)")
    p.add_argument("--solutions", default=None,
                   help="folder of the worked notebooks the flags column compares with "
                        "(default: the repository's solutions/, when lmlib runs from it)")
    # --- B2
    p.add_argument("--assignment", default=None,
                   help="grade only this assignment's exercises and apply its late policy")
    p.add_argument("--assignments", default=None,
                   help="the assignments file (default: assignments.toml in the repository)")
    p.add_argument("--no-similarity", dest="similarity", action="store_false",
                   help="skip the copy comparison (no similarity.csv, no flags)")
    # --- end B2
    p.add_argument("--submitted-at", dest="submitted_at", default=None, metavar="FILE",
                   help="CSV of the LMS's submission times (columns submission: a path, or "
                        "the student's LMS id, roster id or email; submitted_at: ISO 8601 "
                        "with a zone), for --assignment's late policy; `collect --times` "
                        "writes one to fill in")
    _add_term_option(p, "is graded")
    _add_sandbox_options(p)
    p.set_defaults(run=_grade)
    p = sub.add_parser("collect", help="list the submissions of an LMS bulk download")
    p.add_argument("download", help="the unpacked download folder")
    p.add_argument("--layout", choices=("auto", "canvas", "moodle", "gradescope", "plain"),
                   default="auto")
    p.add_argument("--times", default=None, metavar="FILE",
                   help="write a CSV of the submissions' times (blank where the download "
                        "has none) for `grade --submitted-at`")
    p.set_defaults(run=_collect)
    p = sub.add_parser("release", help="write the course as students get it (no solutions)")
    p.add_argument("--out", required=True, help="new or empty output folder")
    p.add_argument("--url", default=None, help="the public repository (default: _config.yml's)")
    _add_term_option(p, "the notebooks state and the release's check grades")
    p.set_defaults(run=_release)
    p = sub.add_parser("gradescope", help="write Gradescope's autograder zip (setup.sh, run_autograder)")
    p.add_argument("--out", required=True, help="the .zip to write")
    p.add_argument("--hidden", default=None, help="folder of instructor-only test files to include")
    p.add_argument("--exercises", default=None,
                   help="comma-separated exercise ids the assignment grades (default: all)")
    _add_term_option(p, "the autograder grades")
    p.set_defaults(run=_gradescope)
    p = sub.add_parser("links", help="print an nbgitpuller link per exercise for a JupyterHub")
    p.add_argument("--hub", required=True, help="the JupyterHub's URL (https://hub.example.edu)")
    p.add_argument("--repo", default=None,
                   help="the repository students clone (default: _config.yml's repository.url)")
    p.add_argument("--branch", default=None,
                   help="its branch (default: _config.yml's repository.branch)")
    p.add_argument("--interface", choices=("lab", "notebook"), default="lab",
                   help="open the exercise in JupyterLab (default) or the classic notebook")
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.set_defaults(run=_links)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
