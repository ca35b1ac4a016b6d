"""Exercise 6: nearest-neighbour data association with a chi-square gate.

Independent route: a brute-force loop in the grader that computes every
landmark's d^2 from the models in :mod:`._checks` with an explicit inverse of S;
also lmlib.associate on random maps.
"""

from __future__ import annotations

import numpy as np

import lmlib

from ..spec import BAD_INPUT, Exercise, Failure, expect_close, expect_raises, expect_true, seeded, show
from ._checks import as_int, as_scalar, h_model, point_at, random_pose, random_spd, unpack, wrap

EXERCISE = Exercise(
    id="ex06",
    notebook="ex06_association.ipynb",
    title="Data association",
    functions=("associate",),
    forbidden=(
        "lmlib.associate", "lmlib.association.associate",
        "lmlib.innovations", "lmlib.association.innovations", "lmlib.mapper.innovations",
        "lmlib.mapper._nearest", "lmlib.map_landmarks", "lmlib.mapper.map_landmarks",
        "lmlib.mapper", "lmlib.robust", "lmlib._compiled",
    ),
)

R_LESSON = np.diag([0.15**2, np.deg2rad(2.0) ** 2])


def _d2_all(pose, z, means, covs, R):
    """d^2 of z against every landmark, one at a time (the lesson's loop)."""
    out = []
    for mu, Sigma in zip(means, covs):
        dx, dy = mu[0] - pose[0], mu[1] - pose[1]
        q = dx * dx + dy * dy
        r = np.sqrt(q)
        H = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
        y = z - h_model(pose, mu)
        y[1] = wrap(y[1])
        S = H @ Sigma @ H.T + R
        out.append(float(y @ np.linalg.inv(S) @ y))
    return np.array(out)


def _call(student, pose, z, means, covs, R, gate):
    inputs = dict(pose=pose, z=z, means=means, covs=covs, R=R, gate=gate)
    got = unpack(student.associate(pose, z, means, covs, R, gate), 2, "associate", inputs=inputs)
    return (as_int(got[0], "index", inputs), as_scalar(got[1], "d2", inputs, allow_inf=True),
            inputs)


def _random_map(rng, pose, n):
    means = np.array([point_at(pose, rng.uniform(1.0, 8.0), rng.uniform(-1.2, 1.2))
                      for _ in range(n)])
    covs = np.stack([random_spd(rng, 2, scale=rng.uniform(0.01, 0.5) ** 2, cond=8.0)
                     for _ in range(n)])
    return means, covs


EMPTY_HINT = ("on an empty map there is no landmark to return: return -1, float('inf') (check "
              "len(means) == 0 first, or start the search from best = (-1, inf))")

# Tests whose answer is one fixed pair, (-1, inf) or (0, 0.25), pay only with the value
# tests: a function that returns that pair for every input must not earn them.
VALUES = ("smallest_d2_over_the_map",)
VALUES_WHY = ("a function that returns one fixed pair for every input passes this check alone; it "
              "counts once associate finds the nearest landmark on random maps")


@EXERCISE.test(points=1, requires=VALUES, why=VALUES_WHY)
def empty_map(student):
    """An empty map gives (-1, inf)."""
    pose, z = np.array([0.0, 0.0, 0.0]), np.array([3.0, 0.2])
    means, covs = np.zeros((0, 2)), np.zeros((0, 2, 2))
    try:
        index, d2, inputs = _call(student, pose, z, means, covs, R_LESSON, 9.21)
    except Failure as failure:
        # A loop over no landmarks falls off the end of the function: None, and no hint.
        if "got a NoneType" not in str(failure):
            raise
        raise Failure(f"{failure}\n  hint: {EMPTY_HINT}") from None
    expect_true(index == -1 and np.isinf(d2) and d2 > 0,
                f"associate on an empty map: expected (-1, inf), got ({index}, {d2})",
                inputs=inputs, hint=EMPTY_HINT)


@EXERCISE.test(points=2)
def smallest_d2_over_the_map(student):
    """index is the argmin of d^2 and d2 its value, on 5 random maps of 3-15 landmarks."""
    rng = seeded("ex06.random")
    for n in (3, 8, 15, 5, 10):
        pose = random_pose(rng)
        means, covs = _random_map(rng, pose, n)
        k = rng.integers(n)
        z = h_model(pose, means[k]) + np.sqrt(np.diag(R_LESSON)) * rng.standard_normal(2)
        d2_all = _d2_all(pose, z, means, covs, R_LESSON)
        best = int(np.argmin(d2_all))
        index, d2, inputs = _call(student, pose, z, means, covs, R_LESSON, 1e6)
        expect_close(d2, d2_all[best], what="d2", rtol=1e-6, inputs=inputs,
                     hint="d2_i = y_i^T S_i^-1 y_i with S_i = H_i Sigma_i H_i^T + R; return the minimum")
        expect_true(index == best, f"index: expected {best} (d^2 of each landmark: "
                    f"{show(d2_all, 6)}), got {index}", inputs=inputs,
                    hint="the index of the smallest d^2, counting from 0")


@EXERCISE.test(points=2)
def nearest_in_mahalanobis_not_euclidean(student):
    """A well-known landmark slightly nearer in metres loses to a vague one that fits better."""
    pose = np.array([0.0, 0.0, 0.0])
    z = np.array([5.0, 0.0])                      # points at (5, 0)
    means = np.array([[5.0, 0.35], [5.0, -0.6]])    # landmark 0 is nearer in metres
    covs = np.stack([0.01**2 * np.eye(2), 0.8**2 * np.eye(2)])
    d2_all = _d2_all(pose, z, means, covs, R_LESSON)
    if not (np.argmin(d2_all) == 1 and np.linalg.norm(means[0] - [5, 0]) <
            np.linalg.norm(means[1] - [5, 0])):
        raise RuntimeError("test construction: Euclidean and Mahalanobis must disagree")
    index, d2, inputs = _call(student, pose, z, means, covs, R_LESSON, 9.21)
    expect_true(index == 1, f"index: expected 1 (d^2 = {show(d2_all, 6)}), got "
                f"{index}", inputs=inputs,
                hint="choose by d^2, which weighs the distance by each landmark's own S")
    expect_close(d2, d2_all[1], what="d2", rtol=1e-6, inputs=inputs)


@EXERCISE.test(points=2)
def gate_boundary(student):
    """Just inside the gate the nearest landmark is chosen; just outside, -1 with the same d2."""
    rng = seeded("ex06.gate")
    pose = random_pose(rng)
    means, covs = _random_map(rng, pose, 6)
    z = h_model(pose, means[2]) + np.array([0.4, 0.05])
    d2_all = _d2_all(pose, z, means, covs, R_LESSON)
    best, d2_min = int(np.argmin(d2_all)), float(d2_all.min())
    for gate, want in ((d2_min * (1 + 1e-6), best), (d2_min * (1 - 1e-6), -1)):
        index, d2, inputs = _call(student, pose, z, means, covs, R_LESSON, gate)
        # d2 first: with a wrong d^2 (a wrong S, say) the gate decision cannot be right,
        # and the hint must point at d^2, not at the comparison.
        expect_close(d2, d2_min, what="d2", rtol=1e-7, inputs=inputs,
                     hint="d2 is the smallest y^T S^-1 y over the map (S = H Sigma H^T + R), "
                          "returned whether or not it passed the gate")
        expect_true(index == want, f"index with gate {gate:.10g} and smallest d^2 {d2_min:.10g}: "
                    f"expected {want}, got {index}", inputs=inputs,
                    hint="accept when d2 <= gate, otherwise return -1 (and still the smallest d2)")


@EXERCISE.test(points=1, requires=VALUES, why=VALUES_WHY)
def gate_is_inclusive(student):
    """A measurement whose d^2 equals the gate exactly is accepted (d2 <= gate, not d2 < gate)."""
    # Dyadic numbers throughout, so that every route computes d^2 = 0.25 exactly:
    # y = (0.5, 0), S = diag(1, 0.25).  Two poses, the second turned by 90 degrees.
    R = np.diag([0.25, 0.125])
    cases = ((np.array([0.0, 0.0, 0.0]), np.array([2.0, 0.0]), np.diag([0.75, 0.5])),
             (np.array([1.0, 1.0, np.pi / 2]), np.array([1.0, 3.0]), np.diag([0.5, 0.75])))
    for pose, m, Sigma in cases:
        means = np.array([m, [-3.0, 5.0]])
        covs = np.stack([Sigma, 0.125 * np.eye(2)])
        z = np.array([2.5, 0.0])
        d2_all = _d2_all(pose, z, means, covs, R)
        if d2_all[0] != 0.25:
            raise RuntimeError("test construction: d^2 must be exactly 0.25")
        index, d2, inputs = _call(student, pose, z, means, covs, R, 0.25)
        expect_close(d2, 0.25, what="d2", rtol=1e-12, inputs=inputs,
                     hint="d2 = y^T S^-1 y with y = (0.5, 0) and S = diag(1, 0.25) here")
        expect_true(index == 0, f"index with d^2 = gate = 0.25: expected 0, got {index}",
                    inputs=inputs, hint="the gate is inclusive: accept when d2 <= gate")


@EXERCISE.test(points=1, requires=VALUES, why=VALUES_WHY)
def ties_go_to_the_lowest_index(student):
    """Two identical landmarks: the lower index wins."""
    pose = np.array([1.0, 1.0, 0.5])
    m = point_at(pose, 4.0, 0.3)
    other = point_at(pose, 6.0, -0.5)
    means = np.array([other, m, other + 1.0, m])
    covs = np.stack([0.2 * np.eye(2)] * 4)
    z = h_model(pose, m) + np.array([0.05, 0.01])
    index, _, inputs = _call(student, pose, z, means, covs, R_LESSON, 9.21)
    expect_true(index == 1, f"index: landmarks 1 and 3 are identical and nearest; expected 1, "
                f"got {index}", inputs=inputs,
                hint="np.argmin returns the first minimum; in a loop, replace only on d2 < best")


@EXERCISE.test(points=1)
def bearing_wraps_across_pi(student):
    """A landmark behind the robot is found when its measured bearing is across +-pi."""
    pose = np.array([0.0, 0.0, 0.0])
    means = np.array([point_at(pose, 3.0, np.pi - 0.01), point_at(pose, 3.0, np.pi / 2)])
    covs = np.stack([0.05 * np.eye(2)] * 2)
    z = np.array([3.0, -np.pi + 0.01])
    d2_all = _d2_all(pose, z, means, covs, R_LESSON)
    index, d2, inputs = _call(student, pose, z, means, covs, R_LESSON, 9.21)
    expect_true(index == 0, f"index: expected 0 (d^2 = {show(d2_all, 6)}), got "
                f"{index}", inputs=inputs, hint="wrap the bearing of each innovation")
    expect_close(d2, d2_all[0], what="d2", rtol=1e-6, inputs=inputs)


@EXERCISE.test(points=2)
def agrees_with_lmlib(student):
    """index and d2 agree with lmlib.associate on 6 random maps with the 0.99 gate."""
    rng = seeded("ex06.lmlib")
    for n in (1, 2, 4, 7, 12, 20):
        pose = random_pose(rng)
        means, covs = _random_map(rng, pose, n)
        z = np.array([rng.uniform(1.0, 8.0), rng.uniform(-1.2, 1.2)])
        if rng.random() < 0.7:                              # usually near a landmark
            z = h_model(pose, means[rng.integers(n)]) + 0.05 * rng.standard_normal(2)
        want = lmlib.associate(pose, z, means, covs, R_LESSON, 9.2103)
        index, d2, inputs = _call(student, pose, z, means, covs, R_LESSON, 9.2103)
        expect_close(d2, want[1], what="d2", rtol=1e-6, inputs=inputs,
                     hint="the smallest d^2 over the map, S = H Sigma H^T + R for each landmark")
        expect_true(index == want[0], f"index: expected {want[0]}, got {index}", inputs=inputs,
                    hint="the index of the smallest d^2 if it is <= gate, else -1")


@EXERCISE.test(points=1, requires=("smallest_d2_over_the_map",), why=BAD_INPUT)
def rejects_mismatched_map(student):
    """associate raises ValueError when means and covs disagree in length."""
    pose, z = np.zeros(3), np.array([2.0, 0.0])
    means, covs = np.array([[2.0, 0.0], [3.0, 1.0]]), np.stack([np.eye(2)] * 3)
    expect_raises(lambda: student.associate(pose, z, means, covs, R_LESSON, 9.21), "ValueError",
                  what="associate with 2 means and 3 covariances",
                  inputs=dict(pose=pose, z=z, means=means, covs=covs, R=R_LESSON, gate=9.21),
                  hint="check len(covs) == len(means)")

