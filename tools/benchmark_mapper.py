"""Benchmark the lesson's mapper: the plain loop, the vectorised scan and the indexed default.

    python tools/benchmark_mapper.py                  # N = 1e2 .. 1e5, writes benchmarks/mapper_scaling.json
    python tools/benchmark_mapper.py --quick --out /tmp/bench.json      # N = 1e2, 1e3 in seconds

For each map size N: a random world of N landmarks at 0.05 landmarks per square
metre, swept by a lawnmower path that covers all of it (``lmlib.make_world``,
the lesson's sensor, seed 0), mapped by ``lmlib.map_landmarks``.

* ``indexed`` (the default method) maps the whole run; its time and
  measurements per second are for every measurement of the world.
* ``loop`` (the lesson's landmark-by-landmark search) and ``scan`` (d^2 against
  the whole map in one numpy pass) cost O(map size) per measurement, so at
  large N they are timed on a *window*: the last W measurements of the run,
  starting from the map the indexed mapper had built just before them.  The
  map is then nearly complete, so the window's rate is the method's rate at
  full map size (an early prefix would time a nearly empty map and flatter
  the O(N) methods).  The indexed mapper is timed again on the same window
  from the same map, and the speedup is the ratio of those two times.  After
  each window the benchmark checks that the method's associations and counts
  equal the indexed run's (means: bitwise for ``scan``, to 1e-9 m for
  ``loop``, whose d^2 and update go through ``lmlib.ekf``).
* Peak memory is the largest ``tracemalloc`` total while copying the indexed
  mapper's state (map, grid index, associations so far) and processing the
  last ``--mem-window`` measurements: the state is everything that grows with
  N.  (Tracing slows the mapper about tenfold, so the full run is not traced.)

The table goes to standard output and everything, with the machine's load
average, to the JSON file.  Times are wall-clock; the JSON also holds the CPU
seconds of each timed stretch, which a busy shared machine inflates far less.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

import lmlib
from lmlib.mapper import LESSON_GATE, LESSON_SIGMA0, _MapperRun, check_scans

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "mapper_scaling.json"
DENSITY = 0.05
SEED = 0

# Window sizes (measurements) per N; None = the whole run, 0 = not run.
FULL = {"sizes": [100, 1000, 10000, 100000],
        "loop": {100: None, 1000: 100, 10000: 10, 100000: 0},
        "scan": {100: None, 1000: None, 10000: 1000, 100000: 100},
        "mem": 1000}
QUICK = {"sizes": [100, 1000],
         "loop": {100: 200, 1000: 30},
         "scan": {100: None, 1000: 500},
         "mem": 200}


def window_start(counts: np.ndarray, size) -> int:
    """First scan of the shortest suffix of scans holding at least ``size`` measurements."""
    if size is None:
        return 0
    suffix = np.cumsum(counts[::-1])[::-1]  # suffix[k] = measurements in scans k..K-1
    ok = np.nonzero(suffix >= size)[0]
    return int(ok[-1]) if len(ok) else 0


def timed(run: _MapperRun, P, scans) -> tuple[float, float]:
    """Wall-clock and CPU seconds of ``run.process`` (CPU time is what load cannot inflate)."""
    t, c = time.perf_counter(), time.process_time()
    run.process(P, scans)
    return time.perf_counter() - t, time.process_time() - c


def same_as(reference, other, k0: int, bitwise: bool) -> bool:
    """Do two results agree on scans k0.. (associations), counts, and means?"""
    if other.n_landmarks != reference.n_landmarks:
        return False
    if any(not np.array_equal(a, b) for a, b in zip(reference.associations[k0:],
                                                     other.associations[k0:])):
        return False
    if not np.array_equal(reference.counts, other.counts):
        return False
    if bitwise:
        return np.array_equal(reference.means, other.means) and np.array_equal(
            reference.covs, other.covs)
    return bool(np.allclose(reference.means, other.means, rtol=0, atol=1e-9))


def bench_one(n: int, plan: dict) -> dict:
    t = time.perf_counter()
    world = lmlib.make_world(n, DENSITY, "lawnmower", seed=SEED)
    t_world = time.perf_counter() - t
    P, scans = check_scans(world.poses, world.measurements)
    counts = np.array([len(s) for s in scans])
    R, gate, Sigma0 = world.R, LESSON_GATE, LESSON_SIGMA0**2 * np.eye(2)
    starts = {"loop": window_start(counts, plan["loop"][n]) if plan["loop"][n] != 0 else None,
              "scan": window_start(counts, plan["scan"][n]),
              "mem": window_start(counts, plan["mem"])}

    # The indexed full run, paused (clock stopped) at each window start for a copy.
    run = _MapperRun(R, gate, Sigma0, "indexed")
    snapshots, t_indexed, c_indexed, k = {}, 0.0, 0.0, 0
    for k0 in sorted({s for s in starts.values() if s is not None}):
        t, c = timed(run, P[k:k0], scans[k:k0])
        t_indexed, c_indexed = t_indexed + t, c_indexed + c
        snapshots[k0], k = run.copy(), k0
    t, c = timed(run, P[k:], scans[k:])
    t_indexed, c_indexed = t_indexed + t, c_indexed + c
    reference = run.result()
    m_total = int(counts.sum())

    row = {"N": n, "landmarks_mapped": reference.n_landmarks, "measurements": m_total,
           "poses": len(P), "world_s": t_world, "indexed_s": t_indexed,
           "indexed_per_s": m_total / t_indexed, "indexed_cpu_s": c_indexed,
           "indexed_per_cpu_s": m_total / c_indexed}
    for method in ("loop", "scan"):
        k0 = starts[method]
        if k0 is None:
            row[method] = None
            continue
        m_win = int(counts[k0:].sum())
        other = snapshots[k0].copy(method)
        t_other, c_other = timed(other, P[k0:], scans[k0:])
        again = snapshots[k0].copy("indexed")
        t_again, c_again = timed(again, P[k0:], scans[k0:])
        row[method] = {
            "window": m_win, "full_run": k0 == 0, "map_size_at_start": snapshots[k0].store.n,
            "s": t_other, "per_s": m_win / t_other, "indexed_s": t_again,
            "indexed_per_s": m_win / t_again, "speedup": t_other / t_again,
            "cpu_s": c_other, "indexed_cpu_s": c_again, "cpu_speedup": c_other / c_again,
            "agrees": same_as(reference, other.result(), k0, bitwise=(method == "scan"))
            and same_as(reference, again.result(), k0, bitwise=True)}
    k0 = starts["mem"]
    tracemalloc.start()
    copy = snapshots[k0].copy("indexed")
    copy.process(P[k0:], scans[k0:])
    row["peak_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    row["mem_window"] = int(counts[k0:].sum())
    row["mem_bytes_per_landmark"] = row["peak_mb"] * 1e6 / reference.n_landmarks
    del copy, snapshots
    return row


def fmt(x, spec):
    return "-" if x is None else format(x, spec)


def table(rows) -> str:
    head = (f"{'N':>7} {'mapped':>7} {'meas':>8} {'indexed s':>9} {'idx m/s':>8} {'(cpu)':>7} | "
            f"{'loop win':>8} {'loop m/s':>8} {'x loop':>7} | "
            f"{'scan win':>8} {'scan m/s':>8} {'x scan':>7} | {'peak MB':>7} {'agree':>5}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lo, sc = r["loop"] or {}, r["scan"] or {}
        agree = all(d.get("agrees", True) for d in (lo, sc))

        def win(d):
            return "-" if not d else ("all" if d["full_run"] else str(d["window"]))

        lines.append(
            f"{r['N']:>7} {r['landmarks_mapped']:>7} {r['measurements']:>8} "
            f"{r['indexed_s']:>9.2f} {r['indexed_per_s']:>8.0f} {r['indexed_per_cpu_s']:>7.0f} | "
            f"{win(lo):>8} {fmt(lo.get('per_s'), '8.1f'):>8} {fmt(lo.get('speedup'), '7.0f'):>7} | "
            f"{win(sc):>8} {fmt(sc.get('per_s'), '8.1f'):>8} {fmt(sc.get('speedup'), '7.1f'):>7} | "
            f"{r['peak_mb']:>7.2f} {'yes' if agree else 'NO':>5}")
    lines.append("win = measurements timed (the last ones of the run, from the indexed mapper's "
                 "map at that point; all = whole run);")
    lines.append("x loop, x scan = that method's time / the indexed mapper's time on the same "
                 "window; peak MB = tracemalloc peak of the indexed state + its last window;")
    lines.append("m/s = measurements per wall-clock second; (cpu) = per CPU second of this "
                 "process, which a busy machine inflates far less.")
    return "\n".join(lines)


def targets(rows) -> dict:
    by_n = {r["N"]: r for r in rows}
    out = {}
    if 1000 in by_n and by_n[1000]["loop"]:
        out["speedup_vs_loop_at_1000"] = by_n[1000]["loop"]["speedup"]
        out["cpu_speedup_vs_loop_at_1000"] = by_n[1000]["loop"]["cpu_speedup"]
    if 1000 in by_n and 100000 in by_n:
        out["rate_1e5_over_rate_1e3"] = by_n[100000]["indexed_per_s"] / by_n[1000]["indexed_per_s"]
        out["cpu_rate_1e5_over_rate_1e3"] = (by_n[100000]["indexed_per_cpu_s"]
                                             / by_n[1000]["indexed_per_cpu_s"])
    out["bytes_per_landmark"] = {str(r["N"]): r["mem_bytes_per_landmark"] for r in rows}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 100 and 1000 only, small windows")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON file (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    plan = QUICK if args.quick else FULL
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    rows = []
    for n in plan["sizes"]:
        rows.append(bench_one(n, plan))
        print(f"N = {n}: done after {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    result = {
        "command": "python tools/benchmark_mapper.py" + (" --quick" if args.quick else ""),
        "world": {"generator": "lmlib.make_world", "density_per_m2": DENSITY, "path": "lawnmower",
                  "seed": SEED, "gate": LESSON_GATE, "sigma0_m": LESSON_SIGMA0,
                  "sensor": "lesson: 8 m, 140 deg, R = diag(0.15^2, (2 deg)^2)"},
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "platform": platform.platform(), "cpus": os.cpu_count(),
                    "load_average_start": load0, "load_average_end": os.getloadavg()},
        "total_s": time.perf_counter() - t0,
        "total_cpu_s": time.process_time() - c0,
        "rows": rows,
        "targets": targets(rows),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(table(rows))
    tg = result["targets"]
    if "speedup_vs_loop_at_1000" in tg:
        s, sc = tg["speedup_vs_loop_at_1000"], tg["cpu_speedup_vs_loop_at_1000"]
        print(f"speedup over the plain loop at N = 1000: {s:.0f}x wall-clock, {sc:.0f}x CPU "
              f"(target >= 100x): {'met' if min(s, sc) >= 100 else 'NOT met'}")
    if "rate_1e5_over_rate_1e3" in tg:
        q, qc = tg["rate_1e5_over_rate_1e3"], tg["cpu_rate_1e5_over_rate_1e3"]
        ok = all(0.5 <= x <= 2.0 for x in (q, qc))
        print(f"measurements/s at N = 1e5 over N = 1e3: {q:.2f} wall-clock, {qc:.2f} CPU "
              f"(target: within a factor 2): {'met' if ok else 'NOT met'}")
    print(f"wrote {args.out} in {result['total_s']:.0f} s "
          f"({result['total_cpu_s']:.0f} s of CPU; load average {load0[0]:.1f} at the start)")
    ok = all((r[m] or {}).get("agrees", True) for r in rows for m in ("loop", "scan"))
    if not ok:
        print("ERROR: a method disagreed with the indexed mapper", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
