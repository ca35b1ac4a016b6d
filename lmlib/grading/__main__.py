"""Command line: ``python -m lmlib.grading check NOTEBOOK`` or ``... grade SUBMISSION... --out DIR``.

``check`` runs one notebook's public tests in the sandbox and prints the same table
as the notebook's check cell; the exit status is 0 only when every test passes.

``grade`` grades a batch: each SUBMISSION is a student's folder of notebooks or a
single notebook.  It writes DIR/grades.csv and, per submission, DIR/<name>/results.json
(Gradescope's format) and DIR/<name>/feedback.txt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _check(args) -> int:
    from .grade import grade_notebook, registry
    from .notebook import exercise_id_of
    from .runner import format_table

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
    result = grade_notebook(exercise, path, timeout=args.timeout, tests=tests)
    print(format_table(result))
    return 0 if result.passed_all else 1


def _grade(args) -> int:
    from .grade import grade_batch
    from .runner import fmt_points

    subs = grade_batch(args.submissions, args.out, jobs=args.jobs, timeout=args.timeout,
                       hidden=args.hidden)
    from .exercises import EXERCISES

    for sub in subs:
        print(f"{sub.name}: {fmt_points(sub.score)} / {fmt_points(sub.max_score(EXERCISES))}")
    print(f"wrote {Path(args.out) / 'grades.csv'} ({len(subs)} submissions)")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lmlib.grading",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="run one notebook's tests in the sandbox")
    p.add_argument("notebook")
    p.add_argument("--timeout", type=float, default=None,
                   help="wall-clock seconds per test (default: each test's own)")
    p.add_argument("--hidden", default=None, help="folder of extra (hidden) test files")
    p.set_defaults(run=_check)
    p = sub.add_parser("grade", help="grade a batch of submissions")
    p.add_argument("submissions", nargs="+", help="folders of notebooks, or notebooks")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--jobs", type=int, default=1, help="submissions graded in parallel")
    p.add_argument("--timeout", type=float, default=None,
                   help="wall-clock seconds per test (default: each test's own)")
    p.add_argument("--hidden", default=None, help="folder of instructor-only test files")
    p.set_defaults(run=_grade)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
