"""A noise model for R in every mapper method, in ``associate`` and in ``innovations``.

* ``compiled`` and ``indexed`` give the map of ``scan`` bit for bit with a
  range-dependent and a tabulated model, on the lesson's world and on random
  worlds; ``loop`` (lmlib.ekf's update and a linear solve) gives the same
  associations and counts, means to round-off.
* A model that is constant gives exactly the map of the matrix it stands for.
* ``innovations`` and ``associate`` with a model equal their matrix form at
  each measurement's own R, and S is H Sigma H^T + R(z) computed here by hand.
* A model that returns a bad covariance is named, on every path.
"""

import numpy as np
import pytest
from test_mapper_indexed import assert_bitwise_equal, assert_same_up_to_roundoff

from lmlib import (
    associate,
    innovations,
    landmark_jacobian,
    make_world,
    map_landmarks,
    range_bearing,
    simulate_lesson_world,
)
from lmlib.noise import NoiseModel, RangeDependentNoise, TabulatedNoise

METHODS = ("compiled", "indexed", "scan", "loop")
# sigma_r from 0.05 m to 0.21 m, sigma_phi from 0.01 to 0.034 rad over the sensor's 8 m
GROWING = RangeDependentNoise(0.05, 0.02, 0.01, 0.003)
TABLE = TabulatedNoise([1.0, 3.0, 6.0], [0.05, 0.3, 0.1], [0.02, 0.005, 0.06])


def worlds():
    yield "lesson", simulate_lesson_world(seed=4)
    # small: the loop costs O(map size) Python steps per measurement
    yield "lawnmower", make_world(60, 0.05, "lawnmower", seed=11, clutter_rate=0.5)
    yield "random_walk", make_world(40, 0.1, "random_walk", seed=12, clutter_rate=0.5,
                                    detection_prob=0.8, n_poses=120)


WORLDS = dict(worlds())
BIG = make_world(400, 0.05, "lawnmower", seed=13, clutter_rate=0.5)


def test_a_larger_world_with_a_model_gives_the_map_of_scan():
    runs = [map_landmarks(BIG.poses, BIG.measurements, GROWING, method=m)
            for m in ("compiled", "indexed", "scan")]
    assert runs[0].n_landmarks > 400
    assert_bitwise_equal(runs[0], runs[2])
    assert_bitwise_equal(runs[1], runs[2])


@pytest.mark.parametrize("model", [GROWING, TABLE], ids=["range_dependent", "tabulated"])
@pytest.mark.parametrize("name", list(WORLDS))
def test_every_method_gives_the_map_of_scan_with_a_model(name, model):
    w = WORLDS[name]
    runs = {m: map_landmarks(w.poses, w.measurements, model, method=m) for m in METHODS}
    assert runs["scan"].n_landmarks > 5
    assert_bitwise_equal(runs["compiled"], runs["scan"])
    assert_bitwise_equal(runs["indexed"], runs["scan"])
    assert_same_up_to_roundoff(runs["loop"], runs["scan"])
    # the model matters: the map differs from the one of the world's constant R
    constant = map_landmarks(w.poses, w.measurements, w.R, method="scan")
    assert (constant.n_landmarks != runs["scan"].n_landmarks
            or not np.array_equal(constant.means, runs["scan"].means))


@pytest.mark.parametrize("method", METHODS)
def test_a_constant_model_equals_its_matrix_exactly(method):
    w = BIG if method in ("compiled", "indexed") else WORLDS["lawnmower"]
    model = RangeDependentNoise(0.15, 0.0, 0.035, 0.0)
    R = np.diag([0.15 * 0.15, 0.035 * 0.035])
    a = map_landmarks(w.poses, w.measurements, model, method=method)
    b = map_landmarks(w.poses, w.measurements, R, method=method)
    assert_bitwise_equal(a, b)


def test_the_model_is_evaluated_at_each_measurement():
    # two scans: z1 starts a landmark; z2, 3 sigma_r(6 m) off in range, passes the gate
    # with R(z2) = R(6 m) (d^2 = 9 * sigma_r^2 / S_rr < 9.21) but fails with R(1 m)
    pose = np.zeros(3)
    z1 = np.array([6.0, 0.0])
    model = RangeDependentNoise(0.01, 0.05, 0.01, 0.0)  # sigma_r(6 m) = 0.31 m
    sigma0 = 0.01
    s_r = 0.01 + 0.05 * 6.0
    z2 = np.array([6.0 + 3.0 * s_r, 0.0])
    small = np.diag([0.01**2 + 0.0, 0.01**2])
    for method in METHODS:
        m = map_landmarks(np.array([pose, pose]), [z1[None], z2[None]], model, 9.21, sigma0,
                          method=method)
        assert m.n_landmarks == 1, method
        m = map_landmarks(np.array([pose, pose]), [z1[None], z2[None]], small, 9.21, sigma0,
                          method=method)
        assert m.n_landmarks == 2, method


def test_innovations_with_a_model_is_H_sigma_H_transpose_plus_R_of_z(rng):
    pose = np.array([1.0, -2.0, 0.4])
    means = rng.uniform(-5, 5, (6, 2)) + pose[:2]
    covs = np.array([np.diag(rng.uniform(0.01, 1.0, 2)) for _ in means])
    z = np.array([4.0, 0.2])
    y, S, d2 = innovations(pose, z, means, covs, GROWING)
    s_r, s_b = 0.05 + 0.02 * 4.0, 0.01 + 0.003 * 4.0
    for i, (mu, Sig) in enumerate(zip(means, covs)):
        H = landmark_jacobian(pose, mu)
        expected = H @ Sig @ H.T + np.diag([s_r**2, s_b**2])
        np.testing.assert_allclose(S[i], expected, rtol=1e-12)
        np.testing.assert_allclose(d2[i], y[i] @ np.linalg.solve(expected, y[i]), rtol=1e-10)


def test_innovations_with_one_measurement_per_landmark_use_each_ones_R(rng):
    pose = np.array([0.0, 0.0, 0.1])
    means = rng.uniform(1, 7, (8, 2))
    covs = np.array([np.eye(2) * v for v in rng.uniform(0.01, 0.5, 8)])
    Z = np.array([range_bearing(pose, mu) for mu in means]) + rng.normal(0, 0.05, (8, 2))
    got = innovations(pose, Z, means, covs, TABLE)
    for i in range(8):
        one = innovations(pose, Z[i], means[i:i + 1], covs[i:i + 1], TABLE.covariance(Z[i]))
        np.testing.assert_array_equal(got.S[i], one.S[0])
        np.testing.assert_array_equal(got.d2[i], one.d2[0])


def test_associate_with_a_model_equals_the_matrix_at_z(rng):
    pose = np.array([0.5, 0.5, -0.3])
    means = rng.uniform(-6, 6, (40, 2))
    covs = np.array([np.eye(2) * v for v in rng.uniform(0.01, 0.3, 40)])
    for _ in range(50):
        mu = means[rng.integers(40)]
        z = range_bearing(pose, mu) + rng.normal(0, [0.2, 0.03])
        if z[0] <= 0:
            continue
        assert associate(pose, z, means, covs, GROWING, 9.21) == associate(
            pose, z, means, covs, GROWING.covariance(z), 9.21)


class _Bad(NoiseModel):
    def __init__(self, kind):
        self.kind = kind

    def sigmas(self, r):
        r = np.asarray(r, float)
        if self.kind == "nan":
            return np.where(r > 3.0, np.nan, 0.1), np.full_like(r, 0.01)
        return 0.1 + 0 * r, np.where(r > 3.0, 0.0, 0.01)  # singular beyond 3 m

    def covariance(self, z):
        if self.kind == "shape":
            return np.eye(2)  # one matrix whatever z
        return super().covariance(z)


@pytest.mark.parametrize("kind", ["nan", "singular", "shape"])
@pytest.mark.parametrize("method", METHODS)
def test_a_bad_model_is_named_on_every_path(kind, method):
    w = WORLDS["lesson"]
    with pytest.raises(ValueError, match="R: the noise model _Bad"):
        map_landmarks(w.poses, w.measurements, _Bad(kind), method=method)


@pytest.mark.parametrize("kind", ["nan", "singular"])
def test_a_bad_model_is_named_by_associate_and_innovations(kind):
    pose, z = np.zeros(3), np.array([5.0, 0.0])
    means, covs = np.array([[5.0, 0.1]]), np.eye(2)[None]
    with pytest.raises(ValueError, match=r"R: the noise model _Bad .*z = \[5.0, 0.0\]"):
        associate(pose, z, means, covs, _Bad(kind), 9.21)
    with pytest.raises(ValueError, match="R: the noise model _Bad"):
        innovations(pose, z, means, covs, _Bad(kind))


@pytest.mark.parametrize("R", ["diag", 3.0, np.eye(3), None])
def test_an_R_that_is_neither_is_named(R):
    w = WORLDS["lesson"]
    with pytest.raises((ValueError, TypeError), match="R"):
        map_landmarks(w.poses, w.measurements, R)
