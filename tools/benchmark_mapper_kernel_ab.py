"""The compiled loop before issue 24 item 3 against today's, side by side in one process.

    python tools/benchmark_mapper_kernel_ab.py            # N = 1e4, 7 alternating repeats
    python tools/benchmark_mapper_kernel_ab.py 100000 3

The old kernel is ``lmlib/_compiled.py`` at commit ``9ae137f`` (read with ``git
show``, loaded as a module of its own); both loops get the same inputs, prepared
once by today's ``lmlib.mapper._map_compiled`` (same grid, same storage, large
enough for the whole run), and are timed alternately, best of the repeats, in
CPU seconds of this process.  Today's loop also reads the per-measurement
passes' results (``g(x, z)`` and the radii), which it does not time: the ratio
is the loop's, and ``tools/benchmark_mapper.py`` times the whole call.  The
two runs must give the same associations and the same map, bit for bit.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import lmlib
import lmlib._compiled as C
from lmlib.mapper import _map_compiled, check_scans

ROOT = Path(__file__).resolve().parents[1]
OLD = "9ae137f"


def old_kernel():
    """The module ``lmlib/_compiled.py`` of commit OLD (it imports only math, numpy, numba)."""
    src = subprocess.run(["git", "show", f"{OLD}:lmlib/_compiled.py"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "old_compiled.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("old_compiled", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def inputs(n):
    """Today's map_run arguments for the benchmark's world of ``n`` landmarks (one call's)."""
    w = lmlib.make_world(n, 0.05, "lawnmower", seed=0)
    P, scans = check_scans(w.poses, w.measurements)
    calls, inner = [], C.map_run

    def capture(*args):
        calls.append([a.copy() if isinstance(a, np.ndarray) else a for a in args])
        return inner(*args)

    C.map_run = capture
    try:
        _map_compiled(P, scans, w.R, lmlib.LESSON_GATE, lmlib.LESSON_SIGMA0**2)
    finally:
        C.map_run = inner
    return calls[0]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 10000
    repeats = int(argv[1]) if len(argv) > 1 else 7
    O = old_kernel()
    a = inputs(n)
    M, cap = len(a[2]), len(a[2]) + 64
    head, assoc, stats = a[:16], a[-2], a[-1]  # start .. lam_wide, then the outputs

    def fresh(x):
        return [v.copy() if isinstance(v, np.ndarray) else v for v in x]

    def new_args():
        return fresh(head) + [np.zeros((cap, 8)), np.zeros(cap, np.int64), np.zeros(cap, np.int32),
                              np.zeros(cap, np.int32), np.zeros(cap, np.int64),
                              assoc.copy(), stats.copy()]

    def old_args():
        h = fresh(head)
        h.pop(4)  # no G: the old loop computes g(x, z) and the radii itself
        per = [np.zeros(cap) for _ in range(5)] + [np.zeros(cap, np.int64), np.zeros(cap),
                                                   np.zeros(cap, np.int32),
                                                   np.zeros(cap, np.int32),
                                                   np.zeros(cap, np.int64)]
        return h + per + [assoc.copy(), stats.copy()]

    def timed(f, args):
        c = time.process_time()
        out = f(*args)
        c = time.process_time() - c
        assert out[0] == M
        return c

    an, ao = new_args(), old_args()
    timed(C.map_run, an)
    timed(O.map_run, ao)
    same = (np.array_equal(an[-2], ao[-2]) and np.array_equal(an[16][:, 0], ao[15])
            and np.array_equal(an[16][:, 1], ao[16]) and np.array_equal(an[16][:, 4], ao[19]))
    best_new = best_old = np.inf
    for _ in range(repeats):
        best_new = min(best_new, timed(C.map_run, new_args()))
        best_old = min(best_old, timed(O.map_run, old_args()))
    print(f"N = {n}, {M} measurements: loop of {OLD} {1e3 * best_old:.1f} ms "
          f"({M / best_old:.0f} per CPU s), today's {1e3 * best_new:.1f} ms "
          f"({M / best_new:.0f} per CPU s): {best_old / best_new:.2f}x; same map: {same}; "
          f"load average {os.getloadavg()[0]:.1f}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
