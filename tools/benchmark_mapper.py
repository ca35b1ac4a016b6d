"""Benchmark the lesson's mapper: the compiled default against every exact alternative, in one run.

    python tools/benchmark_mapper.py            # N = 1e2 .. 1e5, writes lmlib/data/mapper_scaling.json
    python tools/benchmark_mapper.py --quick --out /tmp/bench.json      # N = 1e2, 1e3 in a minute

For each map size N: a random world of N landmarks at 0.05 landmarks per square
metre, swept by a lawnmower path that covers all of it (``lmlib.make_world``,
the lesson's sensor, seed 0), mapped with ``lmlib.map_landmarks`` by each method
(public API only):

* ``compiled`` (the default): numba, one compiled loop over the whole run, given the
  list of scans; ``compiled_flat``: the same call given the flat form
  (``map_landmarks(poses, Z, R, scan_offsets=offsets)``, ``lmlib.mapper.flatten_scans``
  made outside the timing, as a caller whose data are flat already), whose result
  makes its per-scan associations only when read.  The floor both are compared
  with is the compiled loop alone (``kernel_cpu_s``: the CPU time inside
  ``lmlib._compiled.map_run``, measured by wrapping it, on a flat run).
* ``indexed``: the same exact pruning in numpy (the version chapter 11 teaches).
* ``scan``: d^2 against the whole map in one vectorised numpy pass per measurement.
* ``kdtree``: what a careful user would write with scipy: a ``cKDTree`` of the means,
  rebuilt once enough of the map has changed, queried with the exact radius
  ``lmlib.spatial_index.gate_radius`` (landmarks changed since the build are added to
  the candidates), ``lmlib.innovations`` on the candidates and ``lmlib.ekf_update``.
* ``loop``: the lesson's landmark-by-landmark search.

The compiled mapper also maps each world with a noise model for R
(``NOISE_MODEL``, range-dependent, the lesson's R at 4 m), side by side with
the matrix run: ``compiled_noise_model`` and its ``matrix_rate_over_this``.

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
#: A range-dependent noise model with the lesson's R at 4 m (0.15 m, 2 degrees): the
#: compiled default's rate with a model is compared with its rate with the matrix.
NOISE_MODEL = lmlib.RangeDependentNoise(0.10, 0.0125, 0.0262, 0.0022)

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

    Exact: the tree holds the means as they were when it was built, and every
    landmark updated or started since joins the candidates, so every landmark
    within the gate radius is a candidate; ties go to the lowest index.  The tree
    is rebuilt when more than max(64, n/8) landmarks changed since its build, not
    for every scan.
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
    tree, touched = None, set()
    for pose, scan in zip(poses, measurements):
        # Rebuild the tree only when the landmarks changed since the last build (moved
        # or new, all candidates anyway) are more than a few: a build costs O(n log n),
        # and every scan moves some means.
        if n and (tree is None or len(touched) > max(64, n // 8)):
            tree, touched = cKDTree(means[:n]), set()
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


def timed_flat(P, Z, offsets, R, repeats=1):
    """:func:`timed` for the compiled default given the flat form (Z (M, 2), scan offsets)."""
    best = None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        m = lmlib.map_landmarks(P, Z, R, GATE, SIGMA0, scan_offsets=offsets)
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


def kernel_cpu(P, scans, R) -> float:
    """CPU seconds spent inside the compiled loop (``lmlib._compiled.map_run``) of one run.

    The floor the Python around it is compared with: a mapper with no Python at all
    would map at ``measurements / kernel_cpu_s`` per CPU second.
    """
    import lmlib._compiled as C

    inner, spent = C.map_run, [0.0]

    def wrapped(*args):
        c = time.process_time()
        out = inner(*args)
        spent[0] += time.process_time() - c
        return out

    C.map_run = wrapped
    Z, off = lmlib.mapper.flatten_scans(scans)
    try:
        lmlib.map_landmarks(P, Z, R, GATE, SIGMA0, method="compiled", scan_offsets=off)
    finally:
        C.map_run = inner
    return spent[0]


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
    Zf, off = lmlib.mapper.flatten_scans(scans)
    _, c_flat, t_flat = timed_flat(P, Zf, off, R, repeats=plan["repeats"])
    c_kernel = kernel_cpu(P, scans, R)
    # the same run with a noise model for R (evaluated per measurement), side by side
    _, c_model, t_model = timed("compiled", P, scans, NOISE_MODEL, repeats=plan["repeats"])
    row = {"N": n, "landmarks_mapped": reference.n_landmarks, "measurements": m_total,
           "poses": len(P), "world_cpu_s": t_world,
           "compiled": {"cpu_s": c_comp, "wall_s": t_comp, "per_cpu_s": rate,
                        "us_per_measurement": 1e6 * c_comp / m_total,
                        "kernel_cpu_s": c_kernel, "kernel_per_cpu_s": m_total / c_kernel,
                        "python_share": max(0.0, 1.0 - c_kernel / c_comp)},
           "compiled_flat": {"cpu_s": c_flat, "wall_s": t_flat, "per_cpu_s": m_total / c_flat,
                             "us_per_measurement": 1e6 * c_flat / m_total,
                             "python_share": max(0.0, 1.0 - c_kernel / c_flat),
                             "list_cpu_over_this": c_comp / c_flat},
           "compiled_noise_model": {"cpu_s": c_model, "wall_s": t_model,
                                    "per_cpu_s": m_total / c_model,
                                    "matrix_rate_over_this": rate / (m_total / c_model)}}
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
    row["frames"] = frames(P, scans, R, reference, rate)
    peak = peak_bytes(P, scans, R)
    row["peak_bytes"] = peak
    row["bytes_per_landmark"] = peak / reference.n_landmarks
    return row


UTM = (5e5, 5e6)  # a UTM-like position, metres
FRAMES = {"utm": dict(shift=UTM), "rotated": dict(angle=0.7),
          "utm_rotated": dict(shift=UTM, angle=-2.0)}


def moved_poses(P, shift=(0.0, 0.0), angle=0.0):
    """The poses in another frame: rotated by ``angle`` about the origin, then shifted."""
    c, s = np.cos(angle), np.sin(angle)
    Q = np.empty_like(P)
    Q[:, 0] = c * P[:, 0] - s * P[:, 1] + shift[0]
    Q[:, 1] = s * P[:, 0] + c * P[:, 1] + shift[1]
    Q[:, 2] = P[:, 2] + angle
    return Q


def visited(P, scans, R) -> dict:
    """The compiled kernel's counters: landmarks visited and d^2 evaluated per measurement."""
    from lmlib.mapper import _map_compiled, check_scans

    stats = {}
    Pc, sc = check_scans(P, scans)
    _map_compiled(Pc, sc, R, GATE, SIGMA0**2, stats=stats)
    m = max(sum(len(s) for s in sc), 1)
    return {"visited_per_measurement": stats["visited"] / m,
            "d2_per_measurement": stats["d2_evaluations"] / m}


def frames(P, scans, R, reference, rate) -> dict:
    """The compiled mapper on the same run far from the origin and rotated."""
    out = {"original": visited(P, scans, R)}
    Z, off = lmlib.mapper.flatten_scans(scans)
    # the flat form in the original frame, timed next to each moved one (side by side)
    _, c_flat, _ = timed_flat(P, Z, off, R, repeats=2)
    for name, frame in FRAMES.items():
        Q = moved_poses(P, **frame)
        m, c, t = timed("compiled", Q, scans, R)
        _, cq, _ = timed_flat(Q, Z, off, R, repeats=2)
        m_total = sum(len(s) for s in scans)
        same = sum(int(np.sum(a != b)) for a, b in zip(reference.associations, m.associations))
        out[name] = {"cpu_s": c, "wall_s": t, "per_cpu_s": m_total / c,
                     "original_rate_over_this": rate / (m_total / c),
                     "flat_cpu_s": cq, "flat_per_cpu_s": m_total / cq,
                     "original_flat_rate_over_this": cq / c_flat,
                     "associations_differing": same} | visited(Q, scans, R)
    return out


# --- the first call: what the default costs a fresh process ---------------------------

FIRST_CALL_CODE = """
import sys, time
{path}
c0 = time.process_time()
import lmlib
from lmlib.mapper import default_method
c1 = time.process_time()
w = lmlib.simulate_lesson_world(seed=4)
c = time.process_time(); lmlib.map_landmarks(w.poses, w.measurements, w.R{method})
c = time.process_time() - c
import json
print(json.dumps({{"map_cpu_s": c, "import_cpu_s": c1 - c0, "numba_imported": "numba" in sys.modules,
                  "measurements": w.n_measurements, "lmlib": lmlib.__file__}}))
"""


def _probe(code, env=None, user=None):
    cmd = [sys.executable, "-c", code]
    if user is not None:
        cmd = ["setpriv", "--reuid", user, "--regid", "nogroup", "--clear-groups"] + cmd
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd="/")
    if res.returncode:
        raise RuntimeError(f"a first-call probe failed:\n{res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def first_calls() -> dict:
    """The lesson's world (106 measurements) mapped by a fresh interpreter with the default.

    ``empty_cache``: NUMBA_CACHE_DIR an empty directory; ``read_only_nobody``: a
    copy of lmlib with every write bit removed, run as ``nobody`` with no writable
    home and an empty TMPDIR of its own (needs root for setpriv; skipped otherwise),
    with the default and then ``method="compiled"`` twice (the second process loads
    what the first wrote in the private cache directory).
    """
    import shutil

    out = {}
    here = f"sys.path.insert(0, {str(ROOT)!r})"
    with tempfile.TemporaryDirectory() as cache:
        env = os.environ | {"NUMBA_CACHE_DIR": cache}
        out["empty_cache"] = _probe(FIRST_CALL_CODE.format(path=here, method=""), env)
        out["empty_cache_compiled"] = _probe(
            FIRST_CALL_CODE.format(path=here, method=", method='compiled'"), env)
    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        out["read_only_nobody"] = None
        return out
    top = Path(tempfile.mkdtemp(prefix="lmlib-ro-bench-"))
    try:
        shutil.copytree(ROOT / "lmlib", top / "lmlib",
                        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        tmp = top / "tmp"
        tmp.mkdir()
        os.chown(tmp, 65534, 65534)
        for d, _, files in os.walk(top / "lmlib"):
            os.chmod(d, 0o555)
            for f in files:
                os.chmod(os.path.join(d, f), 0o444)
        os.chmod(top, 0o555)
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        env |= {"HOME": "/nonexistent", "TMPDIR": str(tmp)}
        there = f"sys.path.insert(0, {str(top)!r})"
        ro = {"default": _probe(FIRST_CALL_CODE.format(path=there, method=""), env, "nobody")}
        for label in ("compiled_first_process", "compiled_second_process"):
            ro[label] = _probe(FIRST_CALL_CODE.format(path=there, method=", method='compiled'"),
                               env, "nobody")
        out["read_only_nobody"] = ro
    finally:
        for d, _, _ in os.walk(top):
            os.chmod(d, 0o755)
        shutil.rmtree(top, ignore_errors=True)
    return out


def break_even(compile_t) -> dict:
    """CPU of ``scan`` and of the warm compiled mapper on small runs, against a fresh process's load.

    A fresh process that calls the compiled mapper pays the load of its kernels
    (``compile.first_call_cached``, or ``first_call_empty_cache`` once per machine);
    ``scan`` pays nothing up front.  The break-even is the run size where scan's CPU
    equals the load plus the compiled run's own CPU.
    """
    from lmlib.mapper import SCAN_BUDGET_S

    load = compile_t["first_call_cached"]["cpu_s"]
    rows = []
    for n in (12, 50, 100, 200, 400, 1000):
        w = lmlib.make_world(n, DENSITY, "lawnmower", seed=SEED)
        m_total = w.n_measurements
        _, c_scan, _ = timed("scan", w.poses, w.measurements, w.R)
        _, c_comp, _ = timed("compiled", w.poses, w.measurements, w.R, repeats=3)
        rows.append({"N": n, "measurements": m_total, "scan_cpu_s": c_scan,
                     "compiled_warm_cpu_s": c_comp,
                     "compiled_fresh_process_cpu_s": load + c_comp,
                     "scan_cheaper_in_a_fresh_process": c_scan < load + c_comp,
                     "rule_picks": _rule(m_total)})
    crossing = next((r["measurements"] for r in rows if not r["scan_cheaper_in_a_fresh_process"]),
                    None)
    return {"load_cpu_s": load, "rows": rows, "first_size_where_compiled_wins": crossing,
            "rule": f"scan while M (a + b (n0 + M/2)) < {SCAN_BUDGET_S} s and the kernels are "
                    "not loaded (lmlib.mapper.default_method)"}


def _rule(m_total: int) -> str:
    """What ``default_method`` picks for a fresh process (kernels not loaded)."""
    from lmlib import mapper

    m = float(m_total)
    t = m * (mapper.SCAN_S_PER_MEASUREMENT + mapper.SCAN_S_PER_PAIR * 0.5 * m)
    return "scan" if t < mapper.SCAN_BUDGET_S else "compiled"


COMPILE_CODE = """
import time, lmlib
w = lmlib.make_world(50, 0.05, "arc", seed=1)
c = time.process_time(); t = time.perf_counter()
lmlib.map_landmarks(w.poses, w.measurements, w.R, method="compiled")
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
        "frames (compiled rate, original / this; landmarks visited per measurement): "
        + "; ".join(f"N={r['N']}: " + ", ".join(
            f"{k} {v['original_rate_over_this']:.2f}x {v['visited_per_measurement']:.1f}"
            for k, v in r["frames"].items() if k != "original")
            + f" (original {r['frames']['original']['visited_per_measurement']:.1f})"
            for r in rows),
        "floor (the compiled loop alone, no Python around it): "
        + ", ".join(f"N={r['N']}: {r['compiled']['kernel_per_cpu_s']:.0f}/s "
                    f"(Python {100 * r['compiled']['python_share']:.0f} %)" for r in rows),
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
    if big:
        out["min_kernel_rate_1e3_to_1e5_per_cpu_s"] = min(r["compiled"]["kernel_per_cpu_s"]
                                                           for r in big)
        out["min_noise_model_rate_1e3_to_1e5_per_cpu_s"] = min(
            r["compiled_noise_model"]["per_cpu_s"] for r in big)
        out["max_matrix_over_noise_model_rate"] = max(
            r["compiled_noise_model"]["matrix_rate_over_this"] for r in big)
        flat = [r["compiled_flat"]["per_cpu_s"] for r in big]
        out["min_flat_rate_1e3_to_1e5_per_cpu_s"] = min(flat)
        out["max_over_min_flat_rate_1e3_to_1e5"] = max(flat) / min(flat)
        out["min_utm_flat_rate_1e3_to_1e5_per_cpu_s"] = min(
            r["frames"]["utm"]["flat_per_cpu_s"] for r in big)
        out["max_original_over_utm_flat_rate"] = max(
            r["frames"]["utm"]["original_flat_rate_over_this"] for r in big)
        out["target_rate_per_cpu_s"] = 3e6
        utm = [r["frames"]["utm"]["per_cpu_s"] for r in big]
        out["min_utm_rate_1e3_to_1e5_per_cpu_s"] = min(utm)
        out["max_original_over_utm_rate"] = max(r["frames"]["utm"]["original_rate_over_this"]
                                                for r in big)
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
    first = first_calls()
    w = lmlib.make_world(50, 0.05, "arc", seed=1)  # warm-up: compile (or load) before timing
    lmlib.map_landmarks(w.poses, w.measurements, w.R, method="compiled")
    be = break_even(compile_t)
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
        "first_call_lesson_world": first,
        "break_even": be,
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
        print(f"compiled rate N = 1e3..1e5, list of scans: at least {lo:.0f} per CPU s, "
              f"max/min {q:.2f}")
        lo, q = tg["min_flat_rate_1e3_to_1e5_per_cpu_s"], tg["max_over_min_flat_rate_1e3_to_1e5"]
        u = tg["max_original_over_utm_flat_rate"]
        print(f"compiled rate N = 1e3..1e5, flat form: at least {lo:.0f} per CPU s (target >= "
              f"3000000), max/min {q:.2f} (target <= 1.3), original / UTM at most {u:.2f}x "
              f"(target <= 1.5): {'met' if lo >= 3e6 and q <= 1.3 and u <= 1.5 else 'NOT met'}; "
              f"floor (the compiled loop alone) at least "
              f"{tg['min_kernel_rate_1e3_to_1e5_per_cpu_s']:.0f} per CPU s")
    lesson = first["empty_cache"]
    print(f"lesson's world in a fresh process, empty numba cache, default method: "
          f"{1e3 * lesson['map_cpu_s']:.1f} ms CPU (target < 50 ms), numba imported: "
          f"{lesson['numba_imported']}")
    if first["read_only_nobody"]:
        ro = first["read_only_nobody"]
        print(f"read-only copy as nobody: default {1e3 * ro['default']['map_cpu_s']:.1f} ms; "
              f"compiled {ro['compiled_first_process']['map_cpu_s']:.2f} s in the first process, "
              f"{ro['compiled_second_process']['map_cpu_s']:.2f} s in the second")
    print(f"break-even: compiled (with a fresh process's load of {be['load_cpu_s']:.2f} s) wins "
          f"from {be['first_size_where_compiled_wins']} measurements; rule: {be['rule']}")
    if "min_utm_rate_1e3_to_1e5_per_cpu_s" in tg:
        print(f"UTM frame: at least {tg['min_utm_rate_1e3_to_1e5_per_cpu_s']:.0f} per CPU s, "
              f"original / UTM at most {tg['max_original_over_utm_rate']:.2f}x (target <= 1.5); "
              f"floor (the compiled loop alone) at least "
              f"{tg['min_kernel_rate_1e3_to_1e5_per_cpu_s']:.0f} per CPU s")
    if "max_matrix_over_noise_model_rate" in tg:
        q = tg["max_matrix_over_noise_model_rate"]
        print(f"noise model for R (lmlib.RangeDependentNoise): at least "
              f"{tg['min_noise_model_rate_1e3_to_1e5_per_cpu_s']:.0f} per CPU s, matrix / model "
              f"at most {q:.2f}x (target <= 2): {'met' if q <= 2 else 'NOT met'}")
    print(f"wrote {args.out} in {result['total_s']:.0f} s "
          f"({result['total_cpu_s']:.0f} s of CPU; load average {load0[0]:.1f} at the start)")
    ok = all((r[m] or {}).get("agrees", True) for r in rows for m in METHODS)
    if not ok:
        print("ERROR: a method disagreed with the compiled mapper", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
