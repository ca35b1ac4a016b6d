"""Command line: ``python -m lmgrade check NOTEBOOK`` or ``... grade SUBMISSION... --out DIR``.

``check`` runs one notebook's tests in the sandbox and prints the same table as the
notebook's check cell; the exit status is 0 only when every test passes.  Without
bubblewrap (a laptop, macOS) it runs the same worker without namespaces, with the
same student view of lmlib and the same limits, and says so in one line.

``grade`` grades a batch: each SUBMISSION is a student's folder of notebooks or a
single notebook.  It writes DIR/grades.csv and, per submission, DIR/<name>/results.json
(Gradescope's format) and DIR/<name>/feedback.txt, and DIR/instructor/<name>/feedback.txt.
It refuses to run submissions without a sandbox unless given ``--no-sandbox``.

Each subcommand is a ``_name(args)`` function registered in :func:`build_parser`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _add_sandbox_options(p) -> None:
    p.add_argument("--sandbox", choices=("auto", "bwrap", "uid", "none"), default="auto",
                   help="protection mode (default auto: bubblewrap when it runs here, else a "
                        "private uid when root)")
    p.add_argument("--no-sandbox", dest="sandbox", action="store_const", const="none",
                   help="run the submissions' code without any isolation (trusted code only)")


def _check(args) -> int:
    from .grade import grade_notebook, registry
    from .notebook import exercise_id_of
    from .runner import format_table
    from .sandbox import MODE_NOTES, SandboxUnavailable

    exercises, registry_errors, problems = registry(args.hidden)
    for p in problems:
        print(f"! {p}")
    path = Path(args.notebook)
    ex_id = exercise_id_of(path)
    if ex_id in registry_errors:
        print(f"{ex_id}: grader error: {registry_errors[ex_id]}")
        return 2
    if ex_id not in exercises:
        print(f"{path.name}: cannot tell which exercise this is: the file name must start with "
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
    if result.sandbox == "none":
        print(f"note: {MODE_NOTES['none']}")
    print(format_table(result))
    return 0 if result.passed_all else 1


def _grade(args) -> int:
    from .grade import grade_batch
    from .runner import fmt_points
    from .sandbox import SandboxUnavailable

    try:
        # --- B2: an assignment chooses the exercises and the late policy
        assignment = None
        if args.assignment is not None:
            from .assignments import find_assignment
            from .exercises import EXERCISES, REGISTRY_ERRORS

            assignment = find_assignment(args.assignment, args.assignments,
                                         known=set(EXERCISES) | set(REGISTRY_ERRORS))
        # --- end B2
        subs = grade_batch(args.submissions, args.out, jobs=args.jobs, timeout=args.timeout,
                           hidden=args.hidden, sandbox=args.sandbox, solutions=args.solutions,
                           assignment=assignment, similarity=args.similarity)
    except (SandboxUnavailable, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .similarity import default_solutions

    compared = args.solutions or default_solutions()
    from .exercises import EXERCISES

    for sub in subs:
        print(f"{sub.name}: {fmt_points(sub.score)} / {fmt_points(sub.max_score(EXERCISES))}")
    mode = subs[0].sandbox if subs else args.sandbox
    count = f"{len(subs)} submission" + ("" if len(subs) == 1 else "s")
    print(f"wrote {Path(args.out) / 'grades.csv'} ({count}; sandbox: {mode})")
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


def _release(args) -> int:
    from .release import main as release

    return release(args)


def _gradescope(args) -> int:
    from .gradescope import main as gradescope

    return gradescope(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m lmgrade",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="run one notebook's tests in the sandbox")
    p.add_argument("notebook")
    p.add_argument("--timeout", type=float, default=None,
                   help="CPU seconds per test (default: each test's own)")
    p.add_argument("--hidden", default=None, help="folder of extra (hidden) test files")
    _add_sandbox_options(p)
    p.set_defaults(run=_check)
    p = sub.add_parser("grade", help="grade a batch of submissions")
    p.add_argument("submissions", nargs="+", help="folders of notebooks, or notebooks")
    p.add_argument("--out", required=True, help="output folder (created private, 0700)")
    p.add_argument("--jobs", type=int, default=1, help="submissions graded in parallel")
    p.add_argument("--timeout", type=float, default=None,
                   help="CPU seconds per test (default: each test's own)")
    p.add_argument("--hidden", default=None, help="folder of instructor-only test files")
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
    _add_sandbox_options(p)
    p.set_defaults(run=_grade)
    p = sub.add_parser("release", help="write the course as students get it (no solutions)")
    p.add_argument("--out", required=True, help="new or empty output folder")
    p.add_argument("--url", default=None, help="the public repository (default: _config.yml's)")
    p.set_defaults(run=_release)
    p = sub.add_parser("gradescope", help="write Gradescope's autograder zip (setup.sh, run_autograder)")
    p.add_argument("--out", required=True, help="the .zip to write")
    p.add_argument("--hidden", default=None, help="folder of instructor-only test files to include")
    p.add_argument("--exercises", default=None,
                   help="comma-separated exercise ids the assignment grades (default: all)")
    p.set_defaults(run=_gradescope)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
