"""Measure the grader: one submission of every exercise, and a batch of many.

    python tools/bench_grading.py                 # 1 submission, then 50 with --jobs 2
    python tools/bench_grading.py --batch 10 --jobs 2 [--sandbox bwrap] [--shared]

Each submission is a copy of solutions/ (every exercise, full marks).  Prints, for
each run, the wall-clock seconds and the CPU seconds of the whole process tree (the
grader, its pool and every sandbox: read from a cpuacct cgroup when this runs as root,
else from getrusage, which misses sandboxes killed before they were reaped), and
checks that every submission scored full marks.  On a shared machine the wall-clock
figure depends on the load; the CPU figure much less.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lmgrade.grade import grade_batch  # noqa: E402

CPUACCT = Path("/sys/fs/cgroup/cpuacct")


class TreeCPU:
    """CPU seconds used by this process and all its descendants since ``start()``."""

    def __init__(self):
        self.group = None
        if os.geteuid() == 0 and (CPUACCT / "cpuacct.usage").exists():
            own = next((line.split(":", 2)[2].strip() for line in open("/proc/self/cgroup")
                        if "cpuacct" in line.split(":")[1].split(",")), None)
            if own is not None:
                parent = CPUACCT / own.lstrip("/")
                group = parent / f"lmbench-{os.getpid()}"
                try:
                    group.mkdir()
                    (group / "cgroup.procs").write_text(str(os.getpid()))
                    self.group, self.parent = group, parent
                except OSError:
                    self.group = None

    def now(self) -> float:
        if self.group is not None:
            return int((self.group / "cpuacct.usage").read_text()) / 1e9
        ru_s, ru_c = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                      resource.RUSAGE_CHILDREN))
        return ru_s.ru_utime + ru_s.ru_stime + ru_c.ru_utime + ru_c.ru_stime

    @property
    def source(self) -> str:
        return "cgroup cpuacct" if self.group is not None else "getrusage"

    def close(self) -> None:
        if self.group is not None:
            (self.parent / "cgroup.procs").write_text(str(os.getpid()))
            for _ in range(50):
                try:
                    self.group.rmdir()
                    break
                except OSError:
                    time.sleep(0.1)


def make_submissions(folder: Path, n: int) -> list:
    paths = []
    for k in range(n):
        sub = folder / f"student{k:03d}"
        sub.mkdir(parents=True)
        for nb in sorted((ROOT / "solutions").glob("ex*.ipynb")):
            shutil.copy(nb, sub / nb.name)
        paths.append(sub)
    return paths


def run(n: int, jobs: int, cpu: TreeCPU, sandbox: str, fresh: bool) -> tuple:
    with tempfile.TemporaryDirectory(prefix="lmbench-") as tmp:
        paths = make_submissions(Path(tmp) / "subs", n)
        start, cpu0 = time.perf_counter(), cpu.now()
        subs = grade_batch(paths, Path(tmp) / "out", jobs=jobs, sandbox=sandbox, fresh=fresh)
        seconds, cpu_seconds = time.perf_counter() - start, cpu.now() - cpu0
        rows = [r for r in csv.DictReader((Path(tmp) / "out" / "grades.csv").open())
                if r["submission"] != "Points Possible"]
        short = [r["submission"] for r in rows if float(r["total"]) != float(r["max"])]
        if short:
            raise SystemExit(f"not full marks: {short} ({rows[0]['errors']})")
    return seconds, cpu_seconds, subs[0].sandbox


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=50)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--sandbox", default="auto", choices=("auto", "bwrap", "uid", "none"))
    parser.add_argument("--shared", action="store_true",
                        help="reuse one sandbox per grading process (default: a fresh one "
                             "per submission)")
    args = parser.parse_args(argv)
    cpu = TreeCPU()
    try:
        one, one_cpu, mode = run(1, 1, cpu, args.sandbox, not args.shared)
        print(f"sandbox: {mode}; CPU from {cpu.source}; load average "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        print(f"1 submission (all exercises), 1 job: {one:.1f} s wall, {one_cpu:.1f} s CPU")
        many, many_cpu, _ = run(args.batch, args.jobs, cpu, args.sandbox, not args.shared)
        print(f"{args.batch} submissions, {args.jobs} jobs: {many:.1f} s wall "
              f"({many / args.batch:.2f} s per submission), {many_cpu:.1f} s CPU "
              f"({many_cpu / args.batch:.2f} s per submission; "
              f"{many_cpu / args.jobs:.0f} s on {args.jobs} idle cores)")
    finally:
        cpu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
