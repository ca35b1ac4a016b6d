"""Exercise 7: the lesson's mapper, map_landmarks, on the lesson's world and on random worlds.

Independent routes: the counts the lesson's own lab prints for its world
(43, 16, 36, 1, 6, 3, 1), bookkeeping identities that need no reference map
(counts are the histogram of the associations, new landmarks are numbered in
order of first sighting), and lmlib's mapper in its slow one-landmark-at-a-time
mode on seeded random worlds.
"""

from __future__ import annotations

import numpy as np

import lmlib

from ..spec import Exercise, Failure, as_result_array, expect_close, expect_true

EXERCISE = Exercise(
    id="ex07",
    notebook="ex07_mapper.ipynb",
    title="The landmark mapper",
    functions=("map_landmarks",),
    # Only the mapper itself: its kernels (lmlib.ekf._update, lmlib.innovations) are what
    # lmlib.ekf_update and lmlib.associate run, which this exercise lets the student use.
    forbidden=(
        "lmlib.map_landmarks", "lmlib.mapper.map_landmarks", "lmlib.mapper._nearest",
        "lmlib.mapper._GrowingMap",
    ),
)

ATTRS = ("means", "covs", "counts", "associations")
#: What the lesson's lab prints for its world (numpy default_rng(4), gate 9.21, sigma0 1.5).
LESSON_COUNTS = [43, 16, 36, 1, 6, 3, 1]

# Random worlds: small, so a plain Python loop maps each in a few tens of milliseconds.
WORLDS = (
    dict(n_landmarks=12, density=0.03, path="arc", seed=1),
    dict(n_landmarks=15, density=0.02, path="lawnmower", seed=2, clutter_rate=0.3),
    dict(n_landmarks=10, density=0.02, path="random_walk", seed=3, detection_prob=0.8,
         n_poses=60),
)


def _run(student, poses, measurements, R, gate=None, sigma0=None):
    args = [poses, [np.asarray(m) for m in measurements], R]
    if gate is not None:
        args += [gate, sigma0]
    got = student.call("map_landmarks", *args, attrs=ATTRS)
    n = len(np.asarray(got["counts"]).reshape(-1))
    means = as_result_array(got["means"], "means")
    covs = as_result_array(got["covs"], "covs")
    counts = as_result_array(got["counts"], "counts", shape=(n,))
    if means.size == 0 and n == 0:
        means, covs = means.reshape(0, 2), covs.reshape(0, 2, 2)
    if means.shape != (n, 2) or covs.shape != (n, 2, 2):
        raise Failure(f"the map's means have shape {means.shape} and covs {covs.shape}; with "
                      f"{n} counts they must be ({n}, 2) and ({n}, 2, 2)")
    assoc = got["associations"]
    if not isinstance(assoc, (list, tuple)) or len(assoc) != len(poses):
        raise Failure(f"associations must be a list with one array per scan ({len(poses)}), got "
                      f"{type(assoc).__name__}"
                      + (f" of length {len(assoc)}" if isinstance(assoc, (list, tuple)) else ""))
    assoc = [as_result_array(a, f"associations[{k}]", shape=(len(measurements[k]),))
             for k, a in enumerate(assoc)]
    return means, covs, counts, assoc


def _compare(got, want, label):
    means, covs, counts, assoc = got
    expect_true(len(counts) == want.n_landmarks,
                f"{label}: expected {want.n_landmarks} landmarks, got {len(counts)} "
                f"(counts {counts.astype(int).tolist()} against {want.counts.tolist()})",
                hint="a measurement updates the nearest landmark when d^2 <= gate, else it "
                     "starts a new landmark with covariance sigma0^2 I")
    expect_close(counts, want.counts, what=f"{label}: counts", atol=0, rtol=0)
    for k, (a, b) in enumerate(zip(assoc, want.associations)):
        if not np.array_equal(a, b):
            raise Failure(f"{label}: associations of scan {k}: expected {b.tolist()}, got "
                          f"{a.astype(int).tolist()}")
    expect_close(means, want.means, what=f"{label}: means", atol=1e-6, rtol=1e-6)
    expect_close(covs, want.covs, what=f"{label}: covs", atol=1e-9, rtol=1e-5)


def _lesson():
    return lmlib.simulate_lesson_world()


@EXERCISE.test(points=2)
def lesson_world_counts(student):
    """On the lesson's world the map has the lab's 7 landmarks, seen 43, 16, 36, 1, 6, 3, 1 times."""
    w = _lesson()
    _, _, counts, _ = _run(student, w.poses, w.measurements, w.R)
    expect_true(counts.astype(int).tolist() == LESSON_COUNTS,
                f"counts on the lesson's world: expected {LESSON_COUNTS} (what the lesson's lab "
                f"prints), got {counts.astype(int).tolist()}",
                hint="scans in order, measurements in order; gate 9.21 and sigma0 1.5 by default; "
                     "a new landmark starts with count 1")


@EXERCISE.test(points=2)
def lesson_world_means_and_covariances(student):
    """On the lesson's world, means, covariances and associations agree with lmlib's map."""
    w = _lesson()
    got = _run(student, w.poses, w.measurements, w.R)
    _compare(got, lmlib.map_landmarks(w.poses, w.measurements, w.R, method="loop"),
             "lesson's world")


@EXERCISE.test(points=1)
def bookkeeping_is_consistent(student):
    """counts are the histogram of the associations, and landmarks are numbered as first seen."""
    w = lmlib.make_world(**WORLDS[1])
    means, covs, counts, assoc = _run(student, w.poses, w.measurements, w.R)
    flat = np.concatenate([a for a in assoc if len(a)] or [np.zeros(0)]).astype(int)
    n = len(counts)
    expect_true(len(flat) == w.n_measurements and (flat.min(initial=0) >= 0)
                and flat.max(initial=-1) < n,
                f"every measurement must go to a landmark index in [0, {n}); got indices "
                f"from {flat.min(initial=0)} to {flat.max(initial=-1)}")
    hist = np.bincount(flat, minlength=n)
    expect_true(np.array_equal(hist, counts.astype(int)),
                f"counts {counts.astype(int).tolist()} differ from the number of measurements "
                f"associated with each landmark {hist.tolist()}",
                hint="count the measurement that starts a landmark too: a new landmark has count 1")
    _, first = np.unique(flat, return_index=True)
    expect_true(np.all(np.diff(first) > 0),
                "landmark i+1 must be started after landmark i (append new landmarks at the end)")


@EXERCISE.test(points=3)
def random_worlds(student):
    """On three seeded random worlds (arc, lawnmower with clutter, random walk with misses) the
    map agrees with lmlib's."""
    for kw in WORLDS:
        w = lmlib.make_world(**kw)
        got = _run(student, w.poses, w.measurements, w.R)
        label = f"make_world({', '.join(f'{k}={v!r}' for k, v in kw.items())})"
        _compare(got, lmlib.map_landmarks(w.poses, w.measurements, w.R, method="loop"), label)


@EXERCISE.test(points=1)
def gate_and_sigma0_are_used(student):
    """The gate and sigma0 arguments change the map as they should (two settings, lesson's world)."""
    w = _lesson()
    for gate, sigma0 in ((lmlib.chi2_gate(0.9), 0.5), (20.0, 3.0)):
        got = _run(student, w.poses, w.measurements, w.R, gate, sigma0)
        want = lmlib.map_landmarks(w.poses, w.measurements, w.R, gate, sigma0, method="loop")
        _compare(got, want, f"lesson's world with gate={gate:.4f}, sigma0={sigma0}")


@EXERCISE.test(points=1, hidden=True)
def empty_scans(student):
    """Scans without measurements are skipped; a run with none at all gives an empty map."""
    w = lmlib.make_world(**WORLDS[2])
    scans = [np.zeros((0, 2)) if k < 5 or k % 3 == 0 else m for k, m in enumerate(w.measurements)]
    got = _run(student, w.poses, scans, w.R)
    _compare(got, lmlib.map_landmarks(w.poses, scans, w.R, method="loop"), "scans with gaps")
    poses = w.poses[:4]
    means, covs, counts, assoc = _run(student, poses, [np.zeros((0, 2))] * 4, w.R)
    expect_true(len(counts) == 0 and means.shape == (0, 2) and covs.shape == (0, 2, 2),
                f"a run without measurements must give an empty map (means (0, 2), covs "
                f"(0, 2, 2)); got {len(counts)} landmarks")
