"""Benchmark the book build: CPU and wall time per chapter, and of a full build.

    python tools/benchmark_book_build.py                 # every chapter, then a full build
    python tools/benchmark_book_build.py --no-full-build # chapters only
    python tools/benchmark_book_build.py book/05_ekf_update.ipynb   # some chapters only

Each chapter listed in ``_toc.yml`` that is a notebook is executed top to bottom in a fresh
``python3`` kernel, in a child process, exactly as ``jupyter-book build`` executes it (its own
folder as working directory); nothing is written back to the notebook. Its **CPU time** is
the user + system time of that child and everything it reaped (the kernel and anything the
kernel started), its **wall time** the elapsed time. That CPU time includes the child's own
start (importing nbformat and nbclient, about 2 s), which a build pays once and not per
chapter, so each chapter also records ``kernel_cpu_seconds``, the kernel alone: what the
full build pays to execute that chapter. The full build is
``jupyter-book build -W -n --keep-going`` into a fresh temporary folder (no jupyter-cache, and
an empty numba cache, as on a fresh clone), measured the same way. Both run with the build's
own matplotlib backend (the kernel's inline backend, which renders every displayed figure).

CPU time is the number to compare with the budget (the whole book under 90 s of CPU on an
idle 2-core machine): wall time on a shared machine mostly measures the other users. CPU
time is not load-proof either (caches, frequency scaling and hyper-threads make the same
work cost more CPU seconds on a busy machine), so the results record the load average
before and after, and a result taken under load is an upper bound.

The results go to ``benchmarks/book_build.json`` (``--out`` to change); the file is
committed so that a change in a chapter's cost shows up in review. Nothing here is a test:
no time is asserted anywhere.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUDGET_CPU_SECONDS = 90.0      # the whole book, idle 2-core machine
KERNEL = "python3"
KERNEL_CPU_TAG = "kernel CPU seconds: "   # the child's last line of output


def toc_notebooks() -> list[Path]:
    """The notebooks of ``_toc.yml`` that the build executes, in book order.

    Pages that ``_config.yml``'s ``execute.exclude_patterns`` leaves unexecuted (the
    students' exercises, shown as they are handed out) cost the build nothing to run.
    """
    import fnmatch

    import yaml

    toc = (ROOT / "_toc.yml").read_text()
    files = re.findall(r"(?:root|file):\s*(\S+)", toc)
    config = yaml.safe_load((ROOT / "_config.yml").read_text())
    skipped = config.get("execute", {}).get("exclude_patterns", [])
    return [ROOT / f"{f}.ipynb" for f in files if (ROOT / f"{f}.ipynb").is_file()
            and not any(fnmatch.fnmatch(f"{f}.ipynb", pat) for pat in skipped)]


def _execute_one(path: str, timeout: int) -> None:
    """Run in the child: execute one notebook in memory (the stored outputs are untouched)."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=timeout, kernel_name=KERNEL,
                   resources={"metadata": {"path": str(Path(path).parent)}}).execute()
    # The kernel has been shut down and reaped by now: its CPU time is this process's children's.
    kernel = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(KERNEL_CPU_TAG + json.dumps(round(kernel.ru_utime + kernel.ru_stime, 2)))


def _measured(cmd: list[str], cwd: Path, env: dict | None = None) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"cpu_seconds": round(cpu, 2), "wall_seconds": round(wall, 2),
            "returncode": proc.returncode, "output": proc.stdout + proc.stderr}


def benchmark_chapter(path: Path, timeout: int) -> dict:
    # Matplotlib's backend as in the build: the kernel's inline backend renders every figure
    # a chapter displays (an Agg backend would skip that work and flatter the chapter).
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    env["PYTHONHASHSEED"] = "0"
    run = _measured([sys.executable, __file__, "--_execute-one", str(path), "--timeout", str(timeout)],
                    cwd=path.parent, env=env)
    kernel = [line[len(KERNEL_CPU_TAG):] for line in run["output"].splitlines()
              if line.startswith(KERNEL_CPU_TAG)]
    result = {"chapter": path.relative_to(ROOT).as_posix(), "cpu_seconds": run["cpu_seconds"],
              "kernel_cpu_seconds": json.loads(kernel[-1]) if kernel else None,
              "wall_seconds": run["wall_seconds"], "ok": run["returncode"] == 0}
    if run["returncode"] != 0:
        result["error"] = run["output"].strip().splitlines()[-1:] or [""]
    return result


def executed_notebooks(log: str) -> dict:
    """Wall seconds per executed notebook, from a build log: myst-nb's "<path>: Executed
    notebook in 12.34 seconds", or that message after Sphinx's "reading sources... [ 40%] doc"."""
    times, doc = {}, None
    for line in re.sub(r"\x1b\[[0-9;]*m", "", log).splitlines():
        m = re.search(r"reading sources\.\.\. \[\s*\d+%\]\s+(\S+)", line)
        if m:
            doc = m.group(1)
        m = re.search(r"(?:(\S+\.ipynb): )?Executed notebook in ([\d.]+) seconds", line)
        if m and (m.group(1) or doc):
            name = doc
            if m.group(1):
                path = Path(m.group(1)).with_suffix("")
                name = (path.relative_to(ROOT) if path.is_relative_to(ROOT) else path).as_posix()
            times[name] = float(m.group(2))
    return times


def benchmark_full_build(build_dir: str | None = None) -> dict:
    jb = Path(sys.executable).with_name("jupyter-book")
    if build_dir:                      # kept afterwards (its jupyter-cache can serve a later build)
        out = Path(build_dir)
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
    else:
        out = Path(tempfile.mkdtemp(prefix="lmlib-benchmark-build-"))
    try:
        # From scratch as on a fresh clone: numba's cache starts empty too (a warm cache in
        # lmlib/__pycache__ would hide the compiled mapper's compile time, about 2 s).
        numba_cache = out / "numba-cache"
        env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
        env.update(PYTHONHASHSEED="0", NO_COLOR="1", NUMBA_CACHE_DIR=str(numba_cache))
        run = _measured([str(jb), "build", "-W", "-n", "--keep-going", str(ROOT), "--path-output", str(out)],
                        cwd=ROOT, env=env)
        executed = executed_notebooks(run["output"])
        return {"cpu_seconds": run["cpu_seconds"], "wall_seconds": run["wall_seconds"],
                "ok": run["returncode"] == 0,
                "notebook_execution_wall_seconds": executed,
                "command": "jupyter-book build -W -n --keep-going . (fresh output folder, no jupyter-cache, "
                           "empty numba cache)"}
    finally:
        if not build_dir:
            shutil.rmtree(out, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("chapters", nargs="*", help="notebooks to time (default: every notebook in _toc.yml)")
    parser.add_argument("--no-full-build", action="store_true", help="skip the full jupyter-book build")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "book_build.json"))
    parser.add_argument("--build-dir", help="output folder of the full build, emptied first and "
                                            "kept afterwards (default: a temporary folder)")
    parser.add_argument("--timeout", type=int, default=600, help="seconds per cell")
    parser.add_argument("--repeat", type=int, default=1,
                        help="full builds to run one after another; the median is the result "
                             "(this VM's run-to-run noise is about 5 %%)")
    parser.add_argument("--merge", action="store_true",
                        help="re-time the chapters given and replace only their entries in --out")
    parser.add_argument("--_execute-one", dest="execute_one", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.execute_one:
        _execute_one(args.execute_one, args.timeout)
        return 0

    chapters = [Path(c).resolve() for c in args.chapters] or toc_notebooks()
    load_before = os.getloadavg()
    results = []
    for path in chapters:
        r = benchmark_chapter(path, args.timeout)
        results.append(r)
        print(f"{r['chapter']:40s} {r['cpu_seconds']:7.1f} s CPU "
              f"({r['kernel_cpu_seconds'] or 0:5.1f} s kernel) {r['wall_seconds']:7.1f} s wall"
              f"{'' if r['ok'] else '  FAILED ' + str(r.get('error'))}", flush=True)
    total_cpu = round(sum(r["cpu_seconds"] for r in results), 1)
    total_kernel = round(sum(r["kernel_cpu_seconds"] or 0.0 for r in results), 1)
    report = {
        "what": "CPU (user + system, kernel included) and wall time to execute each chapter "
                "in a fresh kernel, and of a full jupyter-book build from scratch",
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform()},
        "load_average_before": [round(x, 2) for x in load_before],
        "budget_cpu_seconds_whole_book_idle_2_cores": BUDGET_CPU_SECONDS,
        "chapters": results,
        "chapters_total_cpu_seconds": total_cpu,
        "chapters_total_kernel_cpu_seconds": total_kernel,
        "heaviest_chapters": [r["chapter"] for r in sorted(results, key=lambda r: -r["cpu_seconds"])[:3]],
    }
    print(f"{'chapters, total':40s} {total_cpu:7.1f} s CPU ({total_kernel:5.1f} s kernel)")
    if not args.no_full_build and not args.chapters:
        runs = []
        for _ in range(max(args.repeat, 1)):
            full = benchmark_full_build(args.build_dir)
            runs.append(full)
            print(f"{'full build (jupyter-book build)':40s} {full['cpu_seconds']:7.1f} s CPU "
                  f"{full['wall_seconds']:7.1f} s wall{'' if full['ok'] else '  FAILED'}", flush=True)
        full = sorted(runs, key=lambda r: r["cpu_seconds"])[(len(runs) - 1) // 2]   # the median
        if len(runs) > 1:
            full = dict(full, runs_cpu_seconds=[r["cpu_seconds"] for r in runs],
                        runs_wall_seconds=[r["wall_seconds"] for r in runs],
                        ok=all(r["ok"] for r in runs), result="the median of the runs")
            print(f"{'full build, median of ' + str(len(runs)):40s} {full['cpu_seconds']:7.1f} s CPU")
        report["full_build"] = full
    report["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    report["note"] = ("Measured under load (1-minute load average above the core count) : an upper "
                      "bound for an idle machine." if max(load_before[0], report["load_average_after"][0])
                      > (os.cpu_count() or 1) else "Measured on a lightly loaded machine.")
    out = Path(args.out)
    if args.merge and out.is_file():
        old = json.loads(out.read_text())
        fresh = {r["chapter"]: r for r in results}
        merged = [fresh.pop(r["chapter"], r) for r in old["chapters"]] + list(fresh.values())
        heaviest = sorted(merged, key=lambda r: -r["cpu_seconds"])[:3]
        old.update(chapters=merged, heaviest_chapters=[r["chapter"] for r in heaviest],
                   chapters_total_cpu_seconds=round(sum(r["cpu_seconds"] for r in merged), 1),
                   chapters_total_kernel_cpu_seconds=round(
                       sum(r.get("kernel_cpu_seconds") or 0.0 for r in merged), 1))
        old.setdefault("merged", []).append({"date_utc": report["date_utc"], "chapters": sorted(
            r["chapter"] for r in results), "load_average_before": report["load_average_before"]})
        report = old
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")
    return 0 if all(r["ok"] for r in results) and report.get("full_build", {}).get("ok", True) else 1


if __name__ == "__main__":
    sys.exit(main())
