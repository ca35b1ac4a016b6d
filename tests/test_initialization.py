"""A new landmark's covariance against a Monte Carlo of the inverse model."""

import numpy as np
import pytest

from lmlib import LESSON_R, init_landmark, init_landmark_isotropic, inverse_range_bearing


def monte_carlo_inverse(pose, z, R, Q, n, rng):
    """Sample covariance of g(x, z) with z ~ N(z, R) and, if Q is given, x ~ N(pose, Q)."""
    zs = rng.multivariate_normal(z, R, size=n)
    xs = rng.multivariate_normal(pose, Q, size=n) if Q is not None else np.tile(pose, (n, 1))
    heading = xs[:, 2] + zs[:, 1]
    pts = np.column_stack([xs[:, 0] + zs[:, 0] * np.cos(heading),
                           xs[:, 1] + zs[:, 0] * np.sin(heading)])
    return pts.mean(axis=0), np.cov(pts.T)


@pytest.mark.parametrize("pose_cov", [None, np.diag([0.02**2, 0.03**2, np.deg2rad(0.5) ** 2])])
def test_covariance_matches_monte_carlo_for_small_noise(rng, pose_cov):
    pose = np.array([1.0, -2.0, 0.7])
    z = np.array([6.0, -0.4])
    R = np.diag([0.05**2, np.deg2rad(0.5) ** 2])        # small noise: linearisation holds
    mu, Sigma = init_landmark(pose, z, R, pose_cov)
    mc_mean, mc_cov = monte_carlo_inverse(pose, z, R, pose_cov, 400_000, rng)
    np.testing.assert_allclose(mu, inverse_range_bearing(pose, z), atol=1e-12)
    np.testing.assert_allclose(mu, mc_mean, atol=2e-3)
    # Compare in whitened coordinates, where both should be the identity: entries that are
    # small in metres (the cross-covariance) are then judged on the same scale as the rest.
    L = np.linalg.cholesky(Sigma)
    whitened = np.linalg.solve(L, np.linalg.solve(L, mc_cov).T)
    np.testing.assert_allclose(whitened, np.eye(2), atol=0.02)


def test_pose_uncertainty_only_adds(rng):
    pose, z = np.array([0.0, 0.0, 0.0]), np.array([5.0, 0.3])
    _, S0 = init_landmark(pose, z, LESSON_R)
    _, S1 = init_landmark(pose, z, LESSON_R, np.diag([0.1, 0.1, 0.01]))
    assert np.linalg.eigvalsh(S1 - S0).min() > 0


def test_lesson_sensor_at_8m_is_long_across_the_beam():
    # 0.15 m along the beam, r * 2 deg = 0.28 m across it.
    _, Sigma = init_landmark([0.0, 0.0, 0.0], [8.0, 0.0], LESSON_R)
    np.testing.assert_allclose(np.sqrt(np.diag(Sigma)), [0.15, 8.0 * np.deg2rad(2.0)], rtol=1e-12)


def test_isotropic_is_the_lessons_constant():
    mu, Sigma = init_landmark_isotropic([1.0, 1.0, 0.0], [2.0, 0.0], sigma0=1.5)
    np.testing.assert_allclose(mu, [3.0, 1.0])
    np.testing.assert_allclose(Sigma, 2.25 * np.eye(2))


@pytest.mark.parametrize("args, name", [
    (([0.0, 0.0, 0.0], [0.0, 0.0], LESSON_R), "z"),
    (([0.0, 0.0, 0.0], [1.0, 0.0], [[1.0, 2.0], [2.0, 1.0]]), "R"),
    (([0.0, 0.0, 0.0], [1.0, 0.0], LESSON_R, np.eye(2)), "pose_cov"),
    (([0.0, 0.0, 0.0], [1.0, 0.0], LESSON_R, -np.eye(3)), "pose_cov"),
    (([0.0, np.nan, 0.0], [1.0, 0.0], LESSON_R), "pose"),
])
def test_bad_input(args, name):
    with pytest.raises(ValueError, match=name):
        init_landmark(*args)


@pytest.mark.parametrize("sigma0", [0.0, -1.0, np.inf, "1"])
def test_isotropic_bad_sigma0(sigma0):
    with pytest.raises(ValueError, match="sigma0"):
        init_landmark_isotropic([0.0, 0.0, 0.0], [1.0, 0.0], sigma0)
