"""Compare the lesson's mapper, each map-management option alone, all of them, and the oracle.

    python tools/compare_mappers.py            # writes lmlib/data/compare_mappers.json
                                               # and benchmarks/compare_mappers.md
    python tools/compare_mappers.py --quick --out /tmp/cmp.json   # lesson world only, seconds
    python tools/compare_mappers.py --scaling  # CPU time per measurement, N = 10^3 ... 10^4

Every mapper runs on the same seeded worlds (``lmlib.simulate_lesson_world`` and
``lmlib.make_world`` with the lesson's sensor: range 8 m, field of view 140 deg,
R = diag(0.15 m, 2 deg)^2, a lawnmower path with a pose every metre):

* ``lesson``  -- the lesson's own world (seed 4), 5 landmarks of which 4 are seen;
* ``sparse``  -- 200 landmarks at 0.01 per m^2, seeds 0 and 1;
* ``dense``   -- 1000 landmarks at 0.05 per m^2, seeds 0 and 1;
* ``dense+clutter+missed`` -- as dense, each landmark in view detected with
  probability 0.9, and on average 1 false alarm per scan.

and is scored by :func:`lmlib.metrics.map_metrics` against the truth ("clutter in
real" is the share of false alarms that ended up inside a real landmark's estimate).  For a
scenario with several seeds the table shows the mean over the seeds of each
number (the JSON keeps every seed's).  The JSON holds no timings, so a re-run
on any machine reproduces it byte for byte; times go to standard output only.
The JSON is package data (chapter 12 reads it with
``lmlib.data.load_json("compare_mappers.json")``); the markdown table goes to
``benchmarks/compare_mappers.md``.

``--scaling`` measures instead how the robust mapper's cost grows with the map:
CPU time per measurement of :data:`lmlib.ROBUST` and of the lesson's options on
worlds of 10^3 ... 10^4 landmarks at 0.05 per m^2 with clutter and missed
detections, written to ``benchmarks/compare_mappers.scaling.json`` and ``.md``.
CPU time on a machine shared with other work is noisy (a few tens of per cent);
the ratio between sizes is what the measurement is for.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import lmlib  # noqa: E402

DEFAULT_OUT = ROOT / "lmlib" / "data" / "compare_mappers.json"
DEFAULT_TABLE = ROOT / "benchmarks" / "compare_mappers.md"
SCALING_OUT = ROOT / "benchmarks" / "compare_mappers.scaling.json"
MapperOptions, ROBUST = lmlib.MapperOptions, lmlib.ROBUST
map_landmarks_robust, map_metrics, oracle_map = (lmlib.map_landmarks_robust, lmlib.map_metrics,
                                                 lmlib.oracle_map)

LESSON = MapperOptions()
MAPPERS = {
    "lesson": LESSON,
    "assignment": replace(LESSON, association="assignment"),
    "jcbb": replace(LESSON, association="jcbb"),
    "jacobian_init": replace(LESSON, jacobian_init=True),
    "tentative": replace(LESSON, tentative=True),
    "merge": replace(LESSON, merge=True),
    "prune_sigma": replace(LESSON, prune_sigma=0.5),
    "all": ROBUST,
    "oracle": None,
}

SCENARIOS = {
    "lesson": [dict(kind="lesson", seed=4)],
    "sparse": [dict(kind="make_world", n_landmarks=200, density=0.01, seed=s) for s in (0, 1)],
    "dense": [dict(kind="make_world", n_landmarks=1000, density=0.05, seed=s) for s in (0, 1)],
    "dense+clutter+missed": [dict(kind="make_world", n_landmarks=1000, density=0.05, seed=s,
                                  detection_prob=0.9, clutter_rate=1.0) for s in (0, 1)],
}

# Numbers averaged over seeds in the table.
COLUMNS = ["n_landmarks", "n_observable", "n_duplicates", "n_clutter_landmarks", "n_missing",
           "wrong_rate", "n_clutter_in_real", "n_clutter_measurements", "mean_error",
           "p95_error", "nees", "error_vs_oracle"]


def build_world(spec):
    spec = dict(spec)
    if spec.pop("kind") == "lesson":
        return lmlib.simulate_lesson_world(spec["seed"])
    return lmlib.make_world(**spec)


def run(scenarios):
    results = {}
    for name, specs in scenarios.items():
        per_seed = []
        for spec in specs:
            w = build_world(spec)
            oracle = map_metrics(oracle_map(w), w)
            row = {"world": spec, "n_poses": len(w.poses), "n_measurements": w.n_measurements}
            for mapper, opts in MAPPERS.items():
                t = time.process_time()
                m = oracle_map(w) if opts is None else map_landmarks_robust(
                    w.poses, w.measurements, w.R, opts)
                dt = time.process_time() - t
                d = map_metrics(m, w).as_dict()
                d["error_vs_oracle"] = d["mean_error"] / oracle.mean_error
                row[mapper] = {k: _plain(v) for k, v in d.items()}
                print(f"  {name:22s} seed {spec['seed']} {mapper:14s} {dt:6.1f} s CPU", flush=True)
            per_seed.append(row)
        summary = {m: {c: float(np.mean([r[m][c] for r in per_seed])) for c in COLUMNS}
                   for m in MAPPERS}
        results[name] = {"seeds": per_seed, "mean": summary}
    return results


def _plain(v):
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return round(float(v), 6)
    return v


def markdown(results) -> str:
    lines = []
    for name, res in results.items():
        n_seeds = len(res["seeds"])
        lines.append(f"### {name} ({n_seeds} seed{'s' if n_seeds > 1 else ''}, "
                     f"mean over seeds)\n")
        lines.append("| mapper | landmarks / observable | duplicates | clutter landmarks | "
                     "missing | wrong assoc. | clutter in real | mean err [m] | "
                     "p95 err [m] | err / oracle | NEES |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for m, s in res["mean"].items():
            absorbed = (f"{s['n_clutter_in_real'] / s['n_clutter_measurements']:.1%}"
                        if s["n_clutter_measurements"] else "-")
            lines.append(
                f"| {m} | {s['n_landmarks']:.1f} / {s['n_observable']:.1f} | "
                f"{s['n_duplicates']:.1f} | {s['n_clutter_landmarks']:.1f} | "
                f"{s['n_missing']:.1f} | {s['wrong_rate']:.2%} | {absorbed} | "
                f"{s['mean_error']:.4f} | {s['p95_error']:.4f} | {s['error_vs_oracle']:.3f} | "
                f"{s['nees']:.2f} |")
        lines.append("")
    return "\n".join(lines)


SCALING_SIZES = (1000, 2000, 4000, 10000)
SCALING_MAPPERS = {"lesson": LESSON, "all": ROBUST}


def scaling(sizes=SCALING_SIZES):
    """CPU time per measurement of each mapper in SCALING_MAPPERS, per world size."""
    rows = []
    for n in sizes:
        spec = dict(n_landmarks=n, density=0.05, seed=0, detection_prob=0.9, clutter_rate=1.0)
        w = lmlib.make_world(**spec)
        row = {"n_landmarks": n, "n_measurements": w.n_measurements}
        for name, opts in SCALING_MAPPERS.items():
            t = time.process_time()
            m = map_landmarks_robust(w.poses, w.measurements, w.R, opts)
            cpu = time.process_time() - t
            row[name] = {"cpu_s": round(cpu, 3),
                         "us_per_measurement": round(1e6 * cpu / w.n_measurements, 1),
                         "n_landmarks_mapped": m.n_landmarks}
            print(f"  N = {n:6d} {name:8s} {row[name]['us_per_measurement']:8.1f} us CPU per "
                  f"measurement ({cpu:.1f} s)", flush=True)
        rows.append(row)
    ratio = {name: max(r[name]["us_per_measurement"] for r in rows)
             / min(r[name]["us_per_measurement"] for r in rows) for name in SCALING_MAPPERS}
    return {"command": "python tools/compare_mappers.py --scaling",
            "note": "CPU time (time.process_time) on a shared, loaded machine: noisy; "
                    "the ratio between sizes is the result",
            "world": "make_world(N, 0.05, seed=0, detection_prob=0.9, clutter_rate=1.0)",
            "mappers": {m: o.describe() for m, o in SCALING_MAPPERS.items()},
            "rows": rows, "max_over_min": {k: round(v, 3) for k, v in ratio.items()}}


def scaling_markdown(doc) -> str:
    names = list(doc["mappers"])
    lines = ["# Robust mapper: cost per measurement against map size", "",
             f"Regenerate with `{doc['command']}`. World: `{doc['world']}`. {doc['note']}.", "",
             "| N | measurements | " + " | ".join(f"{n} ({doc['mappers'][n]}) [us CPU]"
                                                 for n in names) + " |",
             "|---|---|" + "---|" * len(names)]
    for r in doc["rows"]:
        lines.append(f"| {r['n_landmarks']} | {r['n_measurements']} | "
                     + " | ".join(f"{r[n]['us_per_measurement']:.0f}" for n in names) + " |")
    lines.append("| largest / smallest | | "
                 + " | ".join(f"{doc['max_over_min'][n]:.2f}" for n in names) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None,
                    help=f"JSON file (default {DEFAULT_OUT.relative_to(ROOT)}, with --scaling "
                         f"{SCALING_OUT.relative_to(ROOT)}); the table goes next to it as .md "
                         f"when --out is given")
    ap.add_argument("--quick", action="store_true", help="the lesson's world only")
    ap.add_argument("--scaling", action="store_true",
                    help="measure the cost per measurement from N = 10^3 to 10^4 instead")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.scaling:
        doc = scaling()
        out = args.out or SCALING_OUT
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=1) + "\n")
        out.with_suffix(".md").write_text(scaling_markdown(doc))
        print(scaling_markdown(doc))
        print(f"wrote {out} and {out.with_suffix('.md')} in {time.perf_counter() - t0:.0f} s")
        return
    scenarios = {"lesson": SCENARIOS["lesson"]} if args.quick else SCENARIOS
    results = run(scenarios)
    doc = {
        "command": "python tools/compare_mappers.py",
        "mappers": {m: (None if o is None else asdict(o)) for m, o in MAPPERS.items()},
        "scenarios": results,
    }
    out = args.out or DEFAULT_OUT
    table = DEFAULT_TABLE if args.out is None else out.with_suffix(".md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    md = markdown(results)
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text("# Mapper comparison\n\nRegenerate with `python tools/compare_mappers.py` "
                     "(the numbers are also in `lmlib/data/compare_mappers.json`).\n\n" + md)
    print(md)
    print(f"wrote {out} and {table} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
