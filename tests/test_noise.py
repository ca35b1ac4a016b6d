"""Tests of lmlib.noise and of the noise models in ekf_update and init_landmark: each
model's formula against hand-computed values, a constant R unchanged bit for bit, and
the errors for bad input."""

import numpy as np
import pytest

import lmlib
from lmlib.noise import RangeDependentNoise, TabulatedNoise, as_noise, noise_covariance

R = lmlib.LESSON_R


def test_range_dependent_noise_is_the_linear_formula():
    model = RangeDependentNoise(0.05, 0.02, 0.004, 0.001)
    # sigma_r(3) = 0.05 + 0.06 = 0.11 m, sigma_phi(3) = 0.004 + 0.003 = 0.007 rad
    np.testing.assert_allclose(model.covariance([3.0, 0.4]), np.diag([0.11**2, 0.007**2]),
                               rtol=1e-12)
    stack = model.covariance([[1.0, 0.0], [5.0, -1.0]])
    assert stack.shape == (2, 2, 2)
    np.testing.assert_allclose(stack[1], np.diag([0.15**2, 0.009**2]), rtol=1e-12)


def test_tabulated_noise_interpolates_and_is_constant_beyond_its_knots():
    model = TabulatedNoise([2.0, 4.0], [0.08, 0.2], [0.01, 0.01])
    s_r, s_b = model.sigmas(np.array([1.0, 2.0, 3.0, 4.0, 9.0]))
    np.testing.assert_allclose(s_r, [0.08, 0.08, 0.14, 0.2, 0.2], rtol=1e-12)
    np.testing.assert_allclose(s_b, 0.01, rtol=1e-12)


def test_noise_covariance_of_a_constant_matrix_is_the_matrix():
    np.testing.assert_array_equal(noise_covariance(R, [3.0, 0.1]), R)
    model = RangeDependentNoise(0.1, 0.0, 0.02, 0.0)
    np.testing.assert_allclose(noise_covariance(model, [7.0, 0.0]), np.diag([0.01, 0.0004]))


def test_ekf_update_with_a_model_equals_the_update_with_its_matrix():
    model = RangeDependentNoise(0.05, 0.03, 0.01, 0.002)
    mu, Sigma, pose, z = np.array([4.0, 1.0]), np.diag([0.3, 0.2]), np.zeros(3), np.array([4.2, 0.3])
    Rz = np.diag([(0.05 + 0.03 * 4.2) ** 2, (0.01 + 0.002 * 4.2) ** 2])  # by hand, at z's range
    got = lmlib.ekf_update(mu, Sigma, pose, z, model)
    ref = lmlib.ekf_update(mu, Sigma, pose, z, Rz)
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    # and the model matters: a far measurement gets a wider S than a near one
    near = lmlib.ekf_update(mu, Sigma, pose, np.array([1.0, 0.3]), model).S[0, 0]
    assert got.S[0, 0] > near


def test_init_landmark_with_a_model_uses_the_covariance_at_z():
    model = TabulatedNoise([1.0, 5.0], [0.05, 0.25], [0.01, 0.03])
    pose, z = np.array([1.0, 2.0, 0.5]), np.array([3.0, -0.2])
    mu, Sigma = lmlib.init_landmark(pose, z, model)
    mu2, Sigma2 = lmlib.init_landmark(pose, z, np.diag([0.15**2, 0.02**2]))  # interp at 3 m
    np.testing.assert_allclose(mu, mu2, rtol=1e-14)
    np.testing.assert_allclose(Sigma, Sigma2, rtol=1e-12)


def test_a_constant_R_behaves_bit_for_bit_as_before():
    # the path of a matrix R is unchanged: same numbers as the private kernel with R
    from lmlib.ekf import _update

    mu, Sigma, pose, z = np.array([4.0, 1.0]), np.diag([0.3, 0.2]), np.zeros(3), np.array([4.2, 0.3])
    got = lmlib.ekf_update(mu, Sigma, pose, z, R)
    ref = _update(mu, Sigma, pose, z, R)
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("args, word", [
    ((0.0, 0.1, 0.01, 0.0), "sigma_r0"), ((0.1, -0.1, 0.01, 0.0), "k_r"),
    ((0.1, 0.0, -0.01, 0.0), "sigma_phi0"), ((0.1, 0.0, 0.01, np.inf), "k_phi"),
])
def test_range_dependent_noise_rejects_bad_coefficients(args, word):
    with pytest.raises(ValueError, match=word):
        RangeDependentNoise(*args)


def test_bad_inputs_name_the_argument():
    with pytest.raises(TypeError, match="sigma_r0"):
        RangeDependentNoise("0.1", 0.0, 0.01, 0.0)
    with pytest.raises(ValueError, match="ranges"):
        TabulatedNoise([2.0, 1.0], [0.1, 0.1], [0.01, 0.01])
    with pytest.raises(ValueError, match="sigma_r"):
        TabulatedNoise([1.0, 2.0], [0.1, 0.0], [0.01, 0.01])
    with pytest.raises(ValueError, match="NoiseModel"):
        as_noise("not a matrix")
    with pytest.raises(ValueError, match="R"):
        lmlib.ekf_update([4.0, 1.0], np.eye(2), np.zeros(3), [4.0, 0.0], np.ones((2, 2)))
    with pytest.raises(ValueError, match="range"):
        RangeDependentNoise(0.1, 0.0, 0.01, 0.0).covariance([-1.0, 0.0])


def test_functions_that_need_a_matrix_say_what_accepts_a_model():
    model = RangeDependentNoise(0.1, 0.01, 0.02, 0.0)
    with pytest.raises(TypeError, match="map_landmarks_robust"):
        np.asarray(model, dtype=float)
    # the mappers and associate take a model now (tests/test_mapper_noise.py)
    w = lmlib.simulate_lesson_world()
    assert lmlib.map_landmarks(w.poses, w.measurements, model).n_landmarks > 0
