"""The EKF update against the exact posterior of the linearised model, the MAP solution,
and its covariance's health over many updates."""

import numpy as np
import pytest
from _helpers import exact_ekf_update, landmark_in_view, random_pose, random_spd
from scipy.optimize import minimize

from lmlib import LESSON_R, ekf_update, range_bearing, wrap_angle


def linearised_model(pose, mu, eps=1e-6):
    """A, b with h(m) ~= A m + b near mu, A by central differences (independent of lmlib's H)."""
    cols = []
    for j in range(2):
        d = np.zeros(2)
        d[j] = eps
        diff = range_bearing(pose, mu + d) - range_bearing(pose, mu - d)
        diff[1] = wrap_angle(diff[1])
        cols.append(diff / (2 * eps))
    A = np.column_stack(cols)
    return A, range_bearing(pose, mu) - A @ mu


def exact_linear_gaussian_posterior(mu, Sigma, A, b, z, R):
    """Posterior of m ~ N(mu, Sigma), z = A m + b + v, v ~ N(0, R), by the information form."""
    info = np.linalg.inv(Sigma) + A.T @ np.linalg.inv(R) @ A
    cov = np.linalg.inv(info)
    mean = cov @ (np.linalg.inv(Sigma) @ mu + A.T @ np.linalg.inv(R) @ (z - b))
    return mean, cov


def test_equals_exact_posterior_of_linearised_model(rng):
    for _ in range(100):
        pose = random_pose(rng)
        mu = landmark_in_view(rng, pose, r_min=2.0)
        Sigma = random_spd(rng, scale=0.05)
        z = range_bearing(pose, mu + rng.multivariate_normal(np.zeros(2), Sigma))
        z = z + rng.multivariate_normal(np.zeros(2), LESSON_R)
        A, b = linearised_model(pose, mu)
        # keep the bearing of z on the same branch as the prediction (no wrap in y)
        z[1] = b[1] + A[1] @ mu + wrap_angle(z[1] - (b[1] + A[1] @ mu))
        mean, cov = exact_linear_gaussian_posterior(mu, Sigma, A, b, z, LESSON_R)
        mu_new, Sigma_new, y, S = ekf_update(mu, Sigma, pose, z, LESSON_R)
        np.testing.assert_allclose(mu_new, mean, atol=1e-7)
        np.testing.assert_allclose(Sigma_new, cov, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(S, A @ Sigma @ A.T + LESSON_R, rtol=1e-6, atol=1e-12)


def test_equals_map_solution_of_normal_equations(rng):
    pose = np.array([1.0, 0.5, 0.2])
    mu = np.array([4.0, 2.0])
    Sigma = np.diag([0.4, 0.2])
    z = range_bearing(pose, [4.3, 1.8]) + np.array([0.05, -0.01])
    A, b = linearised_model(pose, mu)
    Si, Ri = np.linalg.inv(Sigma), np.linalg.inv(LESSON_R)

    def J(m):  # negative log posterior of the linearised model, up to a constant
        e, f = m - mu, z - A @ m - b
        return 0.5 * e @ Si @ e + 0.5 * f @ Ri @ f

    best = minimize(J, mu, method="BFGS", options={"gtol": 1e-12})
    mu_new, _, _, _ = ekf_update(mu, Sigma, pose, z, LESSON_R)
    np.testing.assert_allclose(mu_new, best.x, atol=1e-6)


def test_innovation_bearing_is_wrapped():
    pose = np.array([0.0, 0.0, 0.0])
    mu = np.array([-5.0, 0.01])            # predicted bearing just below +pi
    z = np.array([5.0, -np.pi + 0.02])     # measured just above -pi: 0.02 - 0.002 apart
    _, _, y, _ = ekf_update(mu, np.eye(2) * 0.1, pose, z, LESSON_R)
    assert abs(y[1]) < 0.03
    assert y[1] == pytest.approx(wrap_angle(z[1] - range_bearing(pose, mu)[1]))


def test_covariance_stays_symmetric_positive_definite_over_many_updates(rng):
    # A very accurate sensor against a wide prior stresses the covariance update: the
    # information ratio of the first update is about 1e8, and after n updates Sigma is about
    # R / n. The sensor here is 50 times more precise than the 100,000-update version of this
    # test used, so 2,000 updates drive Sigma to the same final size (eigenvalues about
    # 3.5e-12 and 8.9e-12 m^2 in both) through a harder first step, and every update, not
    # every 100th, is checked.
    pose_rng = np.random.default_rng(7)
    m_true = np.array([5.0, 4.0])
    mu, Sigma = np.array([4.0, 5.0]), 2.25 * np.eye(2)
    R = np.diag([1e-6, 1e-8]) / 50
    noise = pose_rng.multivariate_normal(np.zeros(2), R, size=2000)
    worst_asym, worst_eig = 0.0, np.inf
    for k in range(2000):
        pose = np.array([*pose_rng.uniform(-3, 3, 2), pose_rng.uniform(-np.pi, np.pi)])
        z = range_bearing(pose, m_true) + noise[k]
        mu, Sigma, _, _ = ekf_update(mu, Sigma, pose, z, R)
        worst_asym = max(worst_asym, abs(Sigma[0, 1] - Sigma[1, 0]))
        worst_eig = min(worst_eig, np.linalg.eigvalsh(Sigma).min())
    assert worst_asym == 0.0
    assert worst_eig > 0.0
    assert np.linalg.eigvalsh(Sigma).max() < 1e-10          # the regime the test is about
    np.testing.assert_allclose(mu, m_true, atol=1e-4)


@pytest.mark.parametrize("scale", [1.0, 1e10, 1e20, 1e30, 1e100, 1e300])
def test_the_update_is_accurate_for_wide_priors(scale):
    # Random geometry and correlated priors scaled far beyond R, against 60-digit arithmetic.
    # With I - K H formed as a difference the covariance was 2.7e-10 off at 1e20 I and
    # 180 % off at 1e30 I; the mappers' update on floats must agree with this one too.
    from lmlib.ekf import _update_floats

    rng = np.random.default_rng(11)
    for _ in range(20):
        pose = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3)])
        a = rng.uniform(-3, 3)
        mu = pose[:2] + rng.uniform(1, 8) * np.array([np.cos(a), np.sin(a)])
        B = rng.normal(size=(2, 2))
        Sigma = scale * (np.eye(2) + 0.3 * B @ B.T)
        d = mu - pose[:2]
        z = np.array([np.hypot(*d) + 0.1, wrap_angle(np.arctan2(d[1], d[0]) - pose[2] + 0.02)])
        m_ref, S_ref = exact_ekf_update(mu, Sigma, pose, z, LESSON_R)
        m, S, _, _ = ekf_update(mu, Sigma, pose, z, LESSON_R)
        np.testing.assert_allclose(m, m_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(S, S_ref, rtol=0, atol=1e-12 * np.abs(S_ref).max())
        if scale > 1e30:
            continue   # the mappers' floats form det S, which overflows from about 1e150
        m_f, S_f = _update_floats(mu, Sigma, pose, z, LESSON_R)
        np.testing.assert_allclose(m_f, m, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(S_f, S, rtol=0, atol=1e-12 * np.abs(S).max())


def test_does_not_modify_its_inputs():
    mu, Sigma = np.array([3.0, 1.0]), np.eye(2)
    ekf_update(mu, Sigma, [0.0, 0.0, 0.0], [3.2, 0.3], LESSON_R)
    np.testing.assert_array_equal(mu, [3.0, 1.0])
    np.testing.assert_array_equal(Sigma, np.eye(2))


@pytest.mark.parametrize("kwargs, name", [
    (dict(mu=[1.0]), "mu"),
    (dict(Sigma=[[1.0, 0.5], [0.0, 1.0]]), "Sigma"),
    (dict(Sigma=[[1.0, 2.0], [2.0, 1.0]]), "Sigma"),
    (dict(Sigma=np.full((2, 2), np.nan)), "Sigma"),
    (dict(R=-np.eye(2)), "R"),
    (dict(R=np.eye(3)), "R"),
    (dict(z=[-1.0, 0.0]), "z"),
    (dict(pose=[0.0, 0.0]), "pose"),
    (dict(mu=[0.0, 0.0]), "mu"),          # landmark mean on the sensor: r = 0
])
def test_bad_input_names_the_argument(kwargs, name):
    args = dict(mu=[3.0, 1.0], Sigma=np.eye(2), pose=[0.0, 0.0, 0.0], z=[3.2, 0.3], R=LESSON_R)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        ekf_update(**args)
