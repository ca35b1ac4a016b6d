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

from ..spec import (
    Exercise,
    Failure,
    _describe_inputs,
    as_result_array,
    expect_close,
    expect_true,
    show,
)

EXERCISE = Exercise(
    id="ex07",
    notebook="ex07_mapper.ipynb",
    title="The landmark mapper",
    functions=("map_landmarks",),
    # Only the mapper itself: its kernels (lmlib.ekf._update, lmlib.innovations) are what
    # lmlib.ekf_update and lmlib.associate run, which this exercise lets the student use.
    forbidden=(
        "lmlib.map_landmarks", "lmlib.mapper.map_landmarks", "lmlib.mapper._nearest",
        "lmlib.mapper._GrowingMap", "lmlib.mapper", "lmlib.robust", "lmlib._compiled",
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


class _Code:
    """Python source shown as is among a failure's inputs (how to rebuild a world)."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def _world_inputs(world: str, gate=None, sigma0=None, call="w.poses, w.measurements, w.R"):
    """The inputs of a failure on a world: the code that rebuilds it and the call to re-run."""
    args = call + ("" if gate is None else f", gate={gate!r}, sigma0={sigma0!r}")
    return dict(world=_Code(f"w = {world}"), call=_Code(f"map_landmarks({args})"))


def _make_world(kw):
    label = f"lmlib.make_world({', '.join(f'{k}={v!r}' for k, v in kw.items())})"
    return lmlib.make_world(**kw), label


def _run(student, poses, measurements, R, gate=None, sigma0=None, inputs=None):
    """The student's map as float arrays (means, covs, counts, associations), or a Failure."""
    args = [poses, [np.asarray(m) for m in measurements], R]
    if gate is not None:
        args += [gate, sigma0]
    got = student.call("map_landmarks", *args, attrs=ATTRS)
    if not isinstance(got, dict) or any(a not in got for a in ATTRS):
        raise Failure(f"map_landmarks must return an object with attributes {', '.join(ATTRS)}"
                      f", got {show(got)}" + _describe_inputs(inputs))
    counts = as_result_array(got["counts"], "counts", inputs=inputs).reshape(-1)
    n = len(counts)
    means = as_result_array(got["means"], "means", inputs=inputs)
    covs = as_result_array(got["covs"], "covs", inputs=inputs)
    if means.size == 0 and n == 0:
        means, covs = means.reshape(0, 2), covs.reshape(0, 2, 2)
    if means.shape != (n, 2) or covs.shape != (n, 2, 2):
        raise Failure(f"the map's means have shape {means.shape} and covs {covs.shape}; with "
                      f"{n} counts they must be ({n}, 2) and ({n}, 2, 2)" + _describe_inputs(inputs))
    assoc = got["associations"]
    if not isinstance(assoc, (list, tuple)) or len(assoc) != len(poses):
        raise Failure(f"associations must be a list with one array per scan ({len(poses)}), got "
                      f"{type(assoc).__name__}"
                      + (f" of length {len(assoc)}" if isinstance(assoc, (list, tuple)) else "")
                      + _describe_inputs(inputs))
    assoc = [as_result_array(a, f"associations[{k}]", shape=(len(measurements[k]),), inputs=inputs)
             for k, a in enumerate(assoc)]
    return means, covs, counts, assoc


def _ints(a) -> list:
    return [int(v) if float(v).is_integer() else float(v) for v in np.reshape(a, -1)]


SIGMA0_HINT = ("a new landmark starts with covariance sigma0^2 I: sigma0 is a standard deviation "
               "(metres), its square the variance")


def _compare(got, world, label, inputs=None):
    """Fail unless the student's map equals lmlib's for ``world = (poses, scans, R[, gate, sigma0])``.

    A map that differs but equals the one a new landmark's covariance sigma0 I (instead of
    sigma0^2 I) gives is named as that mistake: its first symptom (an association, a count or
    a mean) says nothing about the cause.
    """
    poses, scans, R, *rest = world
    gate, sigma0 = rest if rest else (9.21, 1.5)
    want = lmlib.map_landmarks(poses, scans, R, gate, sigma0, method="loop")
    try:
        _compare_maps(got, want, label, inputs)
    except Failure:
        for mistake, wrong in _known_mistakes(poses, scans, R, gate, sigma0):
            if _same_map(got, wrong()):
                raise Failure(f"{label}: your map is the one {mistake} gives"
                              + _describe_inputs(inputs) + f"\n  hint: {MISTAKE_HINTS[mistake]}"
                              ) from None
        raise


MISTAKE_HINTS = {
    "a new landmark's covariance sigma0 I (not sigma0^2 I)": SIGMA0_HINT,
    "the default gate 9.21 (not the gate argument)":
        "use the gate argument: the threshold on d^2 is gate, not a constant",
    "the default sigma0 1.5 (not the sigma0 argument)":
        "use the sigma0 argument: a new landmark starts with sigma0^2 I for the sigma0 passed",
}


def _known_mistakes(poses, scans, R, gate, sigma0):
    """(mistake, lazily computed map it gives) for the mistakes a map can be recognised by."""
    def run(g, s):
        return lambda: lmlib.map_landmarks(poses, scans, R, g, s, method="loop")

    keys = list(MISTAKE_HINTS)
    out = []
    if sigma0 > 0 and sigma0 != 1.0:
        out.append((keys[0], run(gate, np.sqrt(sigma0))))
    if gate != 9.21:
        out.append((keys[1], run(9.21, sigma0)))
    if sigma0 != 1.5:
        out.append((keys[2], run(gate, 1.5)))
    return out


def _same_map(got, want) -> bool:
    try:
        _compare_maps(got, want, "")
    except Failure:
        return False
    return True


def _compare_maps(got, want, label, inputs=None):
    means, covs, counts, assoc = got
    # The associations first: the first one that differs is the earliest symptom in time.
    for k, (a, b) in enumerate(zip(assoc, want.associations)):
        if not np.array_equal(a, b):
            raise Failure(f"{label}: associations of scan {k} (the first scan that differs): "
                          f"expected {b.tolist()}, got {_ints(a)}" + _describe_inputs(inputs)
                          + "\n  hint: measurements in order; each one is associated against the "
                            "map as updated by the measurements before it")
    expect_true(len(counts) == want.n_landmarks,
                f"{label}: expected {want.n_landmarks} landmarks, got {len(counts)} "
                f"(counts {_ints(counts)} against {want.counts.tolist()})", inputs=inputs,
                hint="a measurement updates the nearest landmark when d^2 <= gate, else it "
                     "starts a new landmark")
    expect_close(counts, want.counts, what=f"{label}: counts", atol=0, rtol=0, inputs=inputs,
                 hint="count the measurement that starts a landmark too: a new landmark has count 1")
    expect_close(means, want.means, what=f"{label}: means", atol=1e-6, rtol=1e-6, inputs=inputs,
                 hint="an associated measurement updates the landmark with the EKF (ekf_update)")
    expect_close(covs, want.covs, what=f"{label}: covs", atol=1e-9, rtol=1e-5, inputs=inputs,
                 hint="a new landmark starts with sigma0^2 I, then each update shrinks it")


LESSON = "lmlib.simulate_lesson_world()"


def _lesson():
    return lmlib.simulate_lesson_world()


@EXERCISE.test(points=2)
def lesson_world_counts(student):
    """On the lesson's world the map has the lab's 7 landmarks, seen 43, 16, 36, 1, 6, 3, 1 times."""
    w = _lesson()
    inputs = _world_inputs(LESSON)
    _, _, counts, _ = _run(student, w.poses, w.measurements, w.R, inputs=inputs)
    expect_true(_ints(counts) == LESSON_COUNTS,
                f"counts on the lesson's world: expected {LESSON_COUNTS} (what the lesson's lab "
                f"prints), got {_ints(counts)}", inputs=inputs,
                hint="scans in order, measurements in order; gate 9.21 and sigma0 1.5 by default; "
                     "a new landmark starts with count 1")


@EXERCISE.test(points=2)
def lesson_world_map_agrees_with_lmlib(student):
    """On the lesson's world, associations, counts, means and covariances agree with lmlib's map."""
    w = _lesson()
    inputs = _world_inputs(LESSON)
    got = _run(student, w.poses, w.measurements, w.R, inputs=inputs)
    _compare(got, (w.poses, w.measurements, w.R), "lesson's world", inputs)


@EXERCISE.test(points=1, requires=("lesson_world_counts",))
def bookkeeping_is_consistent(student):
    """counts are the histogram of the associations, and landmarks are numbered as first seen."""
    w, label = _make_world(WORLDS[1])
    inputs = _world_inputs(label)
    means, covs, counts, assoc = _run(student, w.poses, w.measurements, w.R, inputs=inputs)
    flat = np.concatenate([a for a in assoc if len(a)] or [np.zeros(0)])
    n = len(counts)
    expect_true(np.all(flat == np.round(flat)) and np.all(counts == np.round(counts)),
                "associations and counts must be whole numbers", inputs=inputs)
    flat = flat.astype(int)
    expect_true(len(flat) == w.n_measurements and (flat.min(initial=0) >= 0)
                and flat.max(initial=-1) < n,
                f"every measurement must go to a landmark index in [0, {n}); got indices "
                f"from {flat.min(initial=0)} to {flat.max(initial=-1)}", inputs=inputs)
    hist = np.bincount(flat, minlength=n)
    expect_true(np.array_equal(hist, counts.astype(int)),
                f"counts {_ints(counts)} differ from the number of measurements "
                f"associated with each landmark {hist.tolist()}", inputs=inputs,
                hint="count the measurement that starts a landmark too: a new landmark has count 1")
    _, first = np.unique(flat, return_index=True)
    expect_true(np.all(np.diff(first) > 0),
                "landmark i+1 must be started after landmark i (append new landmarks at the end)",
                inputs=inputs)


@EXERCISE.test(points=3)
def random_worlds(student):
    """On three seeded random worlds (arc, lawnmower with clutter, random walk with misses) the
    map agrees with lmlib's."""
    for kw in WORLDS:
        w, label = _make_world(kw)
        inputs = _world_inputs(label)
        got = _run(student, w.poses, w.measurements, w.R, inputs=inputs)
        _compare(got, (w.poses, w.measurements, w.R), label, inputs)


@EXERCISE.test(points=1)
def gate_and_sigma0_are_used(student):
    """The gate and sigma0 arguments change the map as they should (two settings, lesson's world)."""
    w = _lesson()
    for gate, sigma0 in ((float(lmlib.chi2_gate(0.9)), 0.5), (20.0, 3.0)):
        inputs = _world_inputs(LESSON, gate, sigma0)
        got = _run(student, w.poses, w.measurements, w.R, gate, sigma0, inputs=inputs)
        _compare(got, (w.poses, w.measurements, w.R, gate, sigma0),
                 f"lesson's world with gate={gate:.6g}, sigma0={sigma0}", inputs)


@EXERCISE.test(points=1)
def gate_is_inclusive(student):
    """A re-sighting whose d^2 equals the gate exactly updates the landmark (d2 <= gate)."""
    # Dyadic numbers throughout, so that every route computes d^2 = 0.25 exactly: the first
    # scan starts a landmark at (2, 0) with covariance 0.5^2 I; the second, 0.5 m farther,
    # has y = (0.5, 0) and S = diag(0.25 + 0.75, 0.25 / 4 + 0.0625) = diag(1, 0.125).
    poses = np.zeros((2, 3))
    scans = [np.array([[2.0, 0.0]]), np.array([[2.5, 0.0]])]
    R = np.diag([0.75, 0.0625])
    inputs = dict(poses=poses, measurements=scans, R=R, gate=0.25, sigma0=0.5)
    want = lmlib.map_landmarks(poses, scans, R, 0.25, 0.5, method="loop")
    if want.counts.tolist() != [2]:
        raise RuntimeError("test construction: lmlib must merge the two sightings")
    got = _run(student, poses, scans, R, 0.25, 0.5, inputs=inputs)
    expect_true(_ints(got[2]) == [2],
                f"counts: expected [2] (the second sighting has d^2 = gate = 0.25 exactly), got "
                f"{_ints(got[2])}", inputs=inputs,
                hint="the gate is inclusive: update when d2 <= gate, start a landmark otherwise")
    _compare(got, (poses, scans, R, 0.25, 0.5), "two sightings on the gate", inputs)


@EXERCISE.test(points=1)
def empty_scans(student):
    """Scans without measurements are skipped; a run with none at all gives an empty map."""
    w, label = _make_world(WORLDS[2])
    scans = [np.zeros((0, 2)) if k < 5 or k % 3 == 0 else m for k, m in enumerate(w.measurements)]
    inputs = _world_inputs(label, call="w.poses, scans, w.R") | dict(
        scans=_Code("[np.zeros((0, 2)) if k < 5 or k % 3 == 0 else m "
                    "for k, m in enumerate(w.measurements)]"))
    got = _run(student, w.poses, scans, w.R, inputs=inputs)
    _compare(got, (w.poses, scans, w.R), "scans with gaps", inputs)
    poses = w.poses[:4]
    inputs = dict(poses=poses, measurements=_Code("[np.zeros((0, 2))] * 4"), R=w.R)
    means, covs, counts, assoc = _run(student, poses, [np.zeros((0, 2))] * 4, w.R, inputs=inputs)
    expect_true(len(counts) == 0 and means.shape == (0, 2) and covs.shape == (0, 2, 2),
                f"a run without measurements must give an empty map (means (0, 2), covs "
                f"(0, 2, 2)); got {len(counts)} landmarks", inputs=inputs)
