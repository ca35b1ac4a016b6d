"""Benchmark the lesson's mapper: the compiled default against every exact alternative, in one run.

    python tools/benchmark_mapper.py            # N = 1e2 .. 1e5, writes lmlib/data/mapper_scaling.json
    python tools/benchmark_mapper.py --quick --out /tmp/bench.json      # N = 1e2, 1e3 in a minute

For each map size N: a random world of N landmarks at 0.05 landmarks per square
metre, swept by a lawnmower path that covers all of it (``lmlib.make_world``,
the lesson's sensor, seed 0), mapped with ``lmlib.map_landmarks`` by each method
(public API only):

* ``compiled`` (the default): numba, one compiled loop over the whole run.
* ``indexed``: the same exact pruning in numpy (the version chapter 11 teaches).
* ``scan``: d^2 against the whole map in one vectorised numpy pass per measurement.
* ``kdtree``: what a user would write with scipy: a ``cKDTree`` of the means rebuilt
  for every scan, queried with the exact radius ``lmlib.spatial_index.gate_radius``
  (landmarks changed during the scan are added to the candidates), ``lmlib.innovations``
  on the candidates and ``lmlib.ekf_update``.
* ``loop``: the lesson's landmark-by-landmark search.

The compiled mapper maps the whole run.  A method whose cost grows with the map
(or that is simply slow) is timed on a *window* when a full run would take too
long: the last W measurements of the run, continued (``initial=``) from the map
the compiled mapper had built just before them, so the map is nearly complete and
the window's rate is the method's rate at full map size.  Rates are measurements
per CPU second of this process (``time.process_time``): the shared machine this
runs on inflates wall-clock times, CPU time far less; wall-clock times are in
the JSON too.  The ratios compare rates: a method's window rate against the
compiled mapper's full-run rate at the same N (per-measurement cost is what the
two share; the compiled mapper's is flat in the map size).  Each window's
associations and counts are checked against the compiled run (means bit for bit
for ``indexed`` and ``scan``, to 1e-9 m for ``loop`` and ``kdtree``, which update
through ``lmlib.ekf_update``).

The first call of the compiled mapper in a process compiles it; the benchmark
measures that separately, in two fresh processes sharing an empty numba cache
directory: the first compiles (and writes the cache), the second loads the
cache.  The mapping rates are taken after a warm-up call, so they never include
compilation.  Memory: the ``tracemalloc`` peak of one compiled run over the
whole world (inputs excluded), divided by the number of landmarks mapped.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import lmlib
from lmlib.spatial_index import gate_radius

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "lmlib" / "data" / "mapper_scaling.json"
DENSITY = 0.05
SEED = 0
GATE, SIGMA0 = lmlib.LESSON_GATE, lmlib.LESSON_SIGMA0
METHODS = ("indexed", "scan", "kdtree", "loop")

# Window sizes (measurements) per method and N; None = the whole run, 0 = not run.
FULL = {"sizes": [100, 1000, 10000, 100000],
        "indexed": {100: None, 1000: None, 10000: None, 100000: 20000},
        "scan": {100: None, 1000: None, 10000: 2000, 100000: 200},
        "kdtree": {100: None, 1000: None, 10000: 3000, 100000: 1000},
        "loop": {100: None, 1000: 300, 10000: 30, 100000: 0},
        "repeats": 3}
QUICK = {"sizes": [100, 1000],
         "indexed": {100: None, 1000: None},
         "scan": {100: None, 1000: 1000},
         "kdtree": {100: None, 1000: 1000},
         "loop": {100: 300, 1000: 50},
         "repeats": 1}


def window_start(counts: np.ndarray, size) -> int:
    """First scan of the shortest suffix of scans holding at least ``size`` measurements."""
    if size is None:
        return 0
    suffix = np.cumsum(counts[::-1])[::-1]  # suffix[k] = measurements in scans k..K-1
    ok = np.nonzero(suffix >= size)[0]
    return int(ok[-1]) if len(ok) else 0


def map_kdtree(poses, measurements, R, gate=GATE, sigma0=SIGMA0, initial=None):
    """The lesson's mapper as a user would speed it up with scipy: a k-d tree per scan.

    Exact: the tree holds the means as they were at the start of the scan, and every
    landmark updated or started during the scan joins the candidates, so every
    landmark within the gate radius is a candidate; ties go to the lowest index.
    Storage is numpy arrays grown by doubling, as a careful user would keep it.
    """
    cap = 64 if initial is None else 2 * initial.n_landmarks + 64
    means, covs, counts = np.empty((cap, 2)), np.empty((cap, 2, 2)), np.zeros(cap, np.int64)
    n, assoc, lam = 0, [], sigma0**2
    if initial is not None:
        n = initial.n_landmarks
        means[:n], covs[:n], counts[:n] = initial.means, initial.covs, initial.counts
        assoc = list(initial.associations)
        if n:
            lam = max(lam, float(np.linalg.eigvalsh(initial.covs).max()))
    Sigma0 = sigma0**2 * np.eye(2)
    for pose, scan in zip(poses, measurements):
        tree = cKDTree(means[:n]) if n else None
        touched: set[int] = set()
        chosen = np.empty(len(scan), dtype=np.int64)
        for j, z in enumerate(scan):
            g = lmlib.inverse_range_bearing(pose, z)
            cand = set(tree.query_ball_point(g, gate_radius(z[0], lam, gate, R))) if tree else set()
            cand = np.array(sorted(cand | touched), dtype=np.int64)
            best = -1
            if len(cand):
                _, _, d2 = lmlib.innovations(pose, z, means[cand], covs[cand], R)
                k = int(np.argmin(d2))
                if d2[k] <= gate:
                    best = int(cand[k])
            if best >= 0:
                mu, Sigma, _, _ = lmlib.ekf_update(means[best], covs[best], pose, z, R)
                means[best], covs[best] = mu, Sigma
                counts[best] += 1
                lam = max(lam, float(np.linalg.eigvalsh(Sigma)[-1]))
            else:
                if n == len(means):
                    means = np.concatenate([means, np.empty_like(means)])
                    covs = np.concatenate([covs, np.empty_like(covs)])
                    counts = np.concatenate([counts, np.zeros_like(counts)])
                best = n
                means[n], covs[n], counts[n] = g, Sigma0, 1
                n += 1
            touched.add(best)
            chosen[j] = best
        assoc.append(chosen)
    return lmlib.LandmarkMap(means[:n].copy(), covs[:n].copy(), counts[:n].copy(), assoc)


def run(method, poses, scans, R, initial=None):
    if method == "kdtree":
        return map_kdtree(poses, scans, R, initial=initial)
    return lmlib.map_landmarks(poses, scans, R, GATE, SIGMA0, method=method, initial=initial)


def timed(method, poses, scans, R, initial=None, repeats=1):
    """(result, best CPU seconds, wall seconds of that repeat) of ``repeats`` runs."""
    best = None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        m = run(method, poses, scans, R, initial)
        c, t = time.process_time() - c, time.perf_counter() - t
        if best is None or c < best[1]:
            best = (m, c, t)
    return best


def agrees(reference, other, k0: int, bitwise: bool) -> bool:
    """Do two results agree on scans k0.. (associations), counts, and means?"""
    if other.n_landmarks != reference.n_landmarks:
        return False
    if any(not np.array_equal(a, b) for a, b in zip(reference.associations[k0:],
                                                     other.associations[k0:])):
        return False
    if not np.array_equal(reference.counts, other.counts):
        return False
    if bitwise:
        return bool(np.array_equal(reference.means, other.means)
                    and np.array_equal(reference.covs, other.covs))
    return bool(np.allclose(reference.means, other.means, rtol=0, atol=1e-9))


def peak_bytes(P, scans, R) -> int:
    """tracemalloc peak of one compiled run (the inputs already exist)."""
    tracemalloc.start()
    m = lmlib.map_landmarks(P, scans, R, GATE, SIGMA0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del m
    return peak


def bench_one(n: int, plan: dict) -> dict:
    t = time.process_time()
    world = lmlib.make_world(n, DENSITY, "lawnmower", seed=SEED)
    t_world = time.process_time() - t
    P, scans, R = world.poses, world.measurements, world.R
    counts = np.array([len(s) for s in scans])
    m_total = int(counts.sum())
    reference, c_comp, t_comp = timed("compiled", P, scans, R, repeats=plan["repeats"])
    rate = m_total / c_comp
    row = {"N": n, "landmarks_mapped": reference.n_landmarks, "measurements": m_total,
           "poses": len(P), "world_cpu_s": t_world,
           "compiled": {"cpu_s": c_comp, "wall_s": t_comp, "per_cpu_s": rate,
                        "us_per_measurement": 1e6 * c_comp / m_total}}
    for method in METHODS:
        size = plan[method].get(n, 0)
        if size == 0:
            row[method] = None
            continue
        k0 = window_start(counts, size)
        start = None
        if k0 > 0:
            start = lmlib.map_landmarks(P[:k0], scans[:k0], R, GATE, SIGMA0)
        m_win = int(counts[k0:].sum())
        other, c, t = timed(method, P[k0:], scans[k0:], R, start,
                            repeats=plan["repeats"] if k0 == 0 else 1)
        row[method] = {"window": m_win, "full_run": k0 == 0,
                       "map_size_at_start": 0 if start is None else start.n_landmarks,
                       "cpu_s": c, "wall_s": t, "per_cpu_s": m_win / c,
                       "us_per_measurement": 1e6 * c / m_win,
                       "compiled_speedup": rate / (m_win / c),
                       "agrees": agrees(reference, other, k0,
                                        bitwise=method in ("indexed", "scan"))}
    peak = peak_bytes(P, scans, R)
    row["peak_bytes"] = peak
    row["bytes_per_landmark"] = peak / reference.n_landmarks
    return row


COMPILE_CODE = """
import time, lmlib
w = lmlib.make_world(50, 0.05, "arc", seed=1)
c = time.process_time(); t = time.perf_counter()
lmlib.map_landmarks(w.poses, w.measurements, w.R)
print(time.process_time() - c, time.perf_counter() - t)
"""


def compile_times() -> dict:
    """CPU and wall seconds of the first compiled call: with an empty cache, then with it."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = os.environ | {"NUMBA_CACHE_DIR": cache}
        for label in ("first_call_empty_cache", "first_call_cached"):
            res = subprocess.run([sys.executable, "-c", COMPILE_CODE], capture_output=True,
                                 text=True, env=env, cwd=ROOT)
            if res.returncode:
                raise RuntimeError(f"the compile-time probe failed:\n{res.stderr}")
            cpu, wall = map(float, res.stdout.split())
            out[label] = {"cpu_s": cpu, "wall_s": wall}
    return out


def fmt(x, spec):
    return "-" if x is None else format(x, spec)


def table(rows, compile_t) -> str:
    head = (f"{'N':>7} {'mapped':>7} {'meas':>8} | {'compiled':>9} {'us/m':>5} | "
            + " | ".join(f"{m:>7} {'win':>6} {'x':>6}" for m in METHODS) + f" | {'B/lmk':>6} ok")
    lines = [head, "-" * len(head)]
    for r in rows:
        cells = []
        ok = True
        for m in METHODS:
            d = r[m]
            if d is None:
                cells.append(f"{'-':>7} {'-':>6} {'-':>6}")
                continue
            ok &= d["agrees"]
            win = "all" if d["full_run"] else str(d["window"])
            cells.append(f"{d['per_cpu_s']:>7.0f} {win:>6} {d['compiled_speedup']:>6.1f}")
        lines.append(f"{r['N']:>7} {r['landmarks_mapped']:>7} {r['measurements']:>8} | "
                     f"{r['compiled']['per_cpu_s']:>9.0f} {r['compiled']['us_per_measurement']:>5.2f} | "
                     + " | ".join(cells) + f" | {r['bytes_per_landmark']:>6.0f} {'yes' if ok else 'NO'}")
    lines += [
        "rates: measurements per CPU second of this process; x = compiled rate / that method's rate;",
        "win = measurements timed (the last ones of the run, continued from the compiled map; all = "
        "whole run); B/lmk = tracemalloc peak of a compiled run / landmarks mapped; ok = same map.",
        "compile (first call, fresh process): "
        f"{compile_t['first_call_empty_cache']['cpu_s']:.1f} s CPU with an empty numba cache, "
        f"{compile_t['first_call_cached']['cpu_s']:.2f} s CPU with the cache written."]
    return "\n".join(lines)


def targets(rows) -> dict:
    by_n = {r["N"]: r for r in rows}
    out = {}
    if 1000 in by_n:
        r = by_n[1000]
        out["compiled_over_scan_at_1000"] = r["scan"]["compiled_speedup"]
        out["compiled_over_indexed_at_1000"] = r["indexed"]["compiled_speedup"]
        if r["kdtree"]:
            out["compiled_over_kdtree_at_1000"] = r["kdtree"]["compiled_speedup"]
        if r["loop"]:
            out["compiled_over_loop_at_1000"] = r["loop"]["compiled_speedup"]
    big = [r for r in rows if r["N"] >= 1000]
    if big:
        rates = [r["compiled"]["per_cpu_s"] for r in big]
        out["min_rate_1e3_to_1e5_per_cpu_s"] = min(rates)
        out["max_over_min_rate_1e3_to_1e5"] = max(rates) / min(rates)
    out["bytes_per_landmark"] = {str(r["N"]): r["bytes_per_landmark"] for r in rows}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 100 and 1000 only, small windows")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON file (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    plan = QUICK if args.quick else FULL
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    compile_t = compile_times()
    w = lmlib.make_world(50, 0.05, "arc", seed=1)  # warm-up: compile (or load) before timing
    lmlib.map_landmarks(w.poses, w.measurements, w.R)
    rows = []
    for n in plan["sizes"]:
        rows.append(bench_one(n, plan))
        print(f"N = {n}: done after {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    import numba

    result = {
        "command": "python tools/benchmark_mapper.py" + (" --quick" if args.quick else ""),
        "world": {"generator": "lmlib.make_world", "density_per_m2": DENSITY, "path": "lawnmower",
                  "seed": SEED, "gate": GATE, "sigma0_m": SIGMA0,
                  "vectorised_from": lmlib.worlds.VECTORISED_FROM,
                  "sensor": "lesson: 8 m, 140 deg, R = diag(0.15^2, (2 deg)^2)"},
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "numba": numba.__version__, "platform": platform.platform(),
                    "cpus": os.cpu_count(), "load_average_start": load0,
                    "load_average_end": os.getloadavg()},
        "timing": "CPU seconds of this process (time.process_time), best of 'repeats' for full runs",
        "repeats": plan["repeats"],
        "compile": compile_t,
        "total_s": time.perf_counter() - t0,
        "total_cpu_s": time.process_time() - c0,
        "rows": rows,
        "targets": targets(rows),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(table(rows, compile_t))
    tg = result["targets"]
    if "compiled_over_scan_at_1000" in tg:
        s, i = tg["compiled_over_scan_at_1000"], tg["compiled_over_indexed_at_1000"]
        print(f"at N = 1000: compiled / scan = {s:.0f}x (target >= 20x), compiled / indexed = "
              f"{i:.0f}x (target >= 30x): {'met' if s >= 20 and i >= 30 else 'NOT met'}")
    if not args.quick:
        lo, q = tg["min_rate_1e3_to_1e5_per_cpu_s"], tg["max_over_min_rate_1e3_to_1e5"]
        print(f"compiled rate N = 1e3..1e5: at least {lo:.0f} per CPU s (target >= 200000), "
              f"max/min {q:.2f} (target <= 1.5): {'met' if lo >= 2e5 and q <= 1.5 else 'NOT met'}")
    print(f"wrote {args.out} in {result['total_s']:.0f} s "
          f"({result['total_cpu_s']:.0f} s of CPU; load average {load0[0]:.1f} at the start)")
    ok = all((r[m] or {}).get("agrees", True) for r in rows for m in METHODS)
    if not ok:
        print("ERROR: a method disagreed with the compiled mapper", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
