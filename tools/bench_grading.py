"""Measure the grader: one submission of every exercise, and a batch of many.

    python tools/bench_grading.py                 # 1 submission, then 50 with --jobs 2
    python tools/bench_grading.py --batch 10 --jobs 2

Each submission is a copy of solutions/ (every exercise, full marks).  Prints the
wall-clock seconds of each run and checks every submission scored full marks.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lmlib.grading.grade import grade_batch  # noqa: E402


def make_submissions(folder: Path, n: int) -> list:
    paths = []
    for k in range(n):
        sub = folder / f"student{k:03d}"
        sub.mkdir(parents=True)
        for nb in sorted((ROOT / "solutions").glob("ex*.ipynb")):
            shutil.copy(nb, sub / nb.name)
        paths.append(sub)
    return paths


def run(n: int, jobs: int) -> float:
    with tempfile.TemporaryDirectory(prefix="lmbench-") as tmp:
        paths = make_submissions(Path(tmp) / "subs", n)
        start = time.perf_counter()
        grade_batch(paths, Path(tmp) / "out", jobs=jobs)
        seconds = time.perf_counter() - start
        rows = list(csv.DictReader((Path(tmp) / "out" / "grades.csv").open()))
        short = [r["submission"] for r in rows if float(r["total"]) != float(r["max"])]
        if short:
            raise SystemExit(f"not full marks: {short} ({rows[0]['errors']})")
    return seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=50)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    one = run(1, 1)
    print(f"1 submission (all exercises), 1 job: {one:.1f} s")
    many = run(args.batch, args.jobs)
    print(f"{args.batch} submissions, {args.jobs} jobs: {many:.1f} s "
          f"({many / args.batch:.2f} s per submission)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
