"""Mappers on a realistic camera and on the lesson's simulator, side by side (issue 23).

    python tools/compare_real_sensor.py            # writes benchmarks/real_sensor.{json,md}
    python tools/compare_real_sensor.py --quick    # one seed each, to a temporary file

For each simulator, the noise is first calibrated (:func:`lmlib.calibrate_noise`,
with the true ids, as a practitioner calibrates against surveyed landmarks) on a
calibration run whose seed is never mapped; then held-out seeds are mapped by:

* ``lesson``   -- :func:`lmlib.map_landmarks` (the compiled default) with the
  calibrated constant R (pooled robust sigmas);
* ``ROBUST``   -- :data:`lmlib.ROBUST` with the same R and the camera's field of view
  and range;
* ``recipe``   -- :func:`lmlib.sensor_options` from the calibration (exclusive
  association, confirmation with the static check, merging, pruning of unseen
  landmarks, the correlation safeguard with the calibrated lag-one correlations),
  mapping with the calibration's ``variance_noise`` (range-dependent, tails included);
* ``true association`` -- :func:`lmlib.oracle_map` (an EKF per true landmark, the
  simulator's pooled robust R).

Reported per mapper (means over seeds; per-seed rows in the JSON): landmarks
against the observable true count, wrong associations (:func:`lmlib.map_metrics`)
against the nearest-neighbour floor (:func:`lmlib.calibration.association_floor`,
the surveyed positions and the calibrated noise model), the median NEES of the
primaries with its 95 % band, and CPU time.  The issue's targets for the recipe on
the realistic simulator: at most 1.2 x the true count, wrong associations within
1.5 points of the floor, median NEES inside its band.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import lmlib  # noqa: E402
from lmlib.calibration import association_floor, calibrate_noise, map_nees, median_band  # noqa: E402
from lmlib.realistic import make_realistic_world  # noqa: E402

OUT = ROOT / "benchmarks" / "real_sensor.json"
CALIBRATION_SEED = 100
HELD_OUT = (1, 2, 3, 4)
MAPPERS = ("lesson", "ROBUST", "recipe", "true association")


def realistic(seed):
    return make_realistic_world(seed)


def lesson_sim(seed):
    # the lesson's sensor and white noise, on a world large enough to calibrate and to count
    return lmlib.make_world(200, 0.01, seed=seed, detection_prob=0.9, clutter_rate=0.5)


SIMULATORS = {"realistic camera": realistic, "lesson simulator": lesson_sim}
# seconds between scans: the camera's 0.24 s; the lesson's simulator, a pose a second
SCAN_PERIOD = {lmlib.RealisticWorld: 0.24, lmlib.World: 1.0}


def run_mapper(name, w, cal):
    t = time.process_time()
    if name == "lesson":
        m = lmlib.map_landmarks(w.poses, w.measurements, cal.R)
    elif name == "ROBUST":
        m = lmlib.map_landmarks_robust(w.poses, w.measurements, cal.R, lmlib.ROBUST,
                                       max_range=w.max_range, fov=w.fov)
    elif name == "recipe":
        m = lmlib.map_landmarks_robust(w.poses, w.measurements, cal.variance_noise,
                                       lmlib.sensor_options(cal, w.fov, w.max_range,
                                                            scan_period=SCAN_PERIOD[type(w)]))
    else:
        m = lmlib.oracle_map(w)
    return m, time.process_time() - t


def evaluate(w, cal):
    floor = association_floor(w.poses, w.measurements, w.landmarks, w.ids, cal.noise)
    row = {"n_true": int(len(w.observable())), "floor": floor, "n_measurements": w.n_measurements}
    for name in MAPPERS:
        m, cpu = run_mapper(name, w, cal)
        metrics = lmlib.map_metrics(m, w)
        nees = map_nees(m, w)
        lo, hi = median_band(len(nees)) if len(nees) else (float("nan"), float("nan"))
        med = float(np.median(nees)) if len(nees) else float("nan")
        row[name] = {"n_landmarks": m.n_landmarks, "ratio": m.n_landmarks / row["n_true"],
                     "wrong_rate": metrics.wrong_rate, "above_floor": metrics.wrong_rate - floor,
                     "n_clutter_landmarks": metrics.n_clutter_landmarks,
                     "n_found": metrics.n_found, "median_nees": med, "nees_band": [lo, hi],
                     "nees_inside": bool(lo <= med <= hi), "cpu_s": cpu}
    return row


def summarise(rows):
    out = {}
    for name in MAPPERS:
        rs = [r[name] for r in rows]
        out[name] = {
            "n_landmarks": float(np.mean([r["n_landmarks"] for r in rs])),
            "n_true": float(np.mean([r["n_true"] for r in rows])),
            "ratio_max": float(max(r["ratio"] for r in rs)),
            "wrong_rate": float(np.mean([r["wrong_rate"] for r in rs])),
            "floor": float(np.mean([r["floor"] for r in rows])),
            "above_floor_max": float(max(r["above_floor"] for r in rs)),
            "n_clutter_landmarks": float(np.mean([r["n_clutter_landmarks"] for r in rs])),
            "median_nees": float(np.median([r["median_nees"] for r in rs])),
            "nees_inside": int(sum(r["nees_inside"] for r in rs)),
            "cpu_s": float(np.mean([r["cpu_s"] for r in rs])),
            "runs": len(rs),
        }
    return out


def markdown(doc):
    lines = ["# Mappers on a realistic camera and on the lesson's simulator", "",
             f"Written by `{doc['command']}`. Noise calibrated on seed {doc['calibration_seed']}, "
             f"held-out seeds {doc['held_out']} mapped. Landmarks: mean over seeds (observable "
             "true count); wrong: mean wrong associations, with the nearest-neighbour floor; "
             "above floor: the worst seed, percentage points; median NEES: median over seeds of "
             "each run's median NEES, and in how many runs it lay inside its 95 % band for 2 dof; "
             "CPU: mean seconds per run (a busy machine inflates it; compare ratios).", ""]
    for sim, summary in doc["summary"].items():
        cal = doc["calibration"][sim]
        lines += [f"## {sim}", "",
                  f"Calibration: robust sigma_r {cal['sigma'][0]:.3f} m, sigma_phi "
                  f"{cal['sigma'][1]:.4f} rad, bias {cal['bias'][0]:+.3f} m / "
                  f"{cal['bias'][1]:+.4f} rad, beyond 3 sigma {100 * cal['tail_fraction'][0]:.1f} / "
                  f"{100 * cal['tail_fraction'][1]:.1f} %, lag-one correlation {cal['rho'][0]:.2f} / "
                  f"{cal['rho'][1]:.2f}, variance / robust variance {cal['variance_ratio'][0]:.2f} / "
                  f"{cal['variance_ratio'][1]:.2f}.", "",
                  "| mapper | landmarks (true) | worst ratio | wrong | floor | above floor (worst) "
                  "| clutter landmarks | median NEES | inside band | CPU s |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for name, s in summary.items():
            lines.append(
                f"| {name} | {s['n_landmarks']:.1f} ({s['n_true']:.0f}) | {s['ratio_max']:.2f} | "
                f"{100 * s['wrong_rate']:.1f} % | {100 * s['floor']:.1f} % | "
                f"{100 * s['above_floor_max']:+.1f} | {s['n_clutter_landmarks']:.1f} | "
                f"{s['median_nees']:.2f} | {s['nees_inside']}/{s['runs']} | {s['cpu_s']:.2f} |")
        lines.append("")
    t = doc["targets"]
    lines += ["## Targets (recipe, realistic camera)", "",
              f"- landmarks at most 1.2 x the true count: worst ratio {t['ratio_max']:.2f} "
              f"({'met' if t['ratio_ok'] else 'NOT met'})",
              f"- wrong associations within 1.5 points of the floor: worst "
              f"{100 * t['above_floor_max']:+.1f} points ({'met' if t['floor_ok'] else 'NOT met'})",
              f"- median NEES inside its 95 % band: {t['nees_inside']}/{t['runs']} runs "
              f"({'met' if t['nees_ok'] else 'NOT met'})", ""]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one held-out seed per simulator")
    parser.add_argument("--out", type=Path, default=OUT, help="JSON path (the .md beside it)")
    args = parser.parse_args(argv)
    seeds = HELD_OUT[:1] if args.quick else HELD_OUT
    doc = {"command": "python tools/compare_real_sensor.py" + (" --quick" if args.quick else ""),
           "calibration_seed": CALIBRATION_SEED, "held_out": list(seeds),
           "calibration": {}, "runs": {}, "summary": {}}
    for sim, make in SIMULATORS.items():
        cw = make(CALIBRATION_SEED)
        cal = calibrate_noise(cw.poses, cw.measurements, cw.landmarks, cw.ids)
        doc["calibration"][sim] = {k: np.asarray(getattr(cal, k)).tolist() for k in
                                   ("sigma", "bias", "tail_fraction", "rho", "variance_ratio")}
        rows = []
        for seed in seeds:
            rows.append({"seed": seed, **evaluate(make(seed), cal)})
            print(f"  {sim}: seed {seed} done", flush=True)
        doc["runs"][sim] = rows
        doc["summary"][sim] = summarise(rows)
    r = doc["summary"]["realistic camera"]["recipe"]
    doc["targets"] = {"ratio_max": r["ratio_max"], "ratio_ok": r["ratio_max"] <= 1.2,
                      "above_floor_max": r["above_floor_max"], "floor_ok": r["above_floor_max"] <= 0.015,
                      "nees_inside": r["nees_inside"], "runs": r["runs"],
                      "nees_ok": r["nees_inside"] == r["runs"]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    md = markdown(doc)
    args.out.with_suffix(".md").write_text(md)
    print(md)
    return doc


if __name__ == "__main__":
    main()
