"""The streaming single-landmark filter (lmlib.streaming), checked by independent routes.

* the update against the information form of the Gaussian update, written here
  from scratch (H, y and the inverse model coded by hand);
* the first step against the inverse model g(x, z) by trigonometry;
* statistical consistency by Monte Carlo (NEES, chi-square with 2 dof);
* the contract: configured in the constructor, no attribute setting, copies out,
  ValueError naming the argument on bad input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import lmlib
from lmlib.streaming import FilterStep, StreamingLandmarkFilter

R = np.diag([0.15**2, np.deg2rad(2.0) ** 2])


def lesson_stream(landmark=0):
    """Poses and measurements of one true landmark of the lesson's world, in time order."""
    w = lmlib.simulate_lesson_world(4)
    poses, zs = [], []
    for x, scan, ids in zip(w.poses, w.measurements, w.ids):
        for z, i in zip(scan, ids):
            if i == landmark:
                poses.append(x)
                zs.append(z)
    return np.array(poses), np.array(zs)


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def information_update(mu, Sigma, x, z, R):
    """Sigma' = (Sigma^-1 + H^T R^-1 H)^-1, mu' = mu + Sigma' H^T R^-1 y (equal to the Kalman form)."""
    dx, dy = mu[0] - x[0], mu[1] - x[1]
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    H = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
    y = np.array([z[0] - r, wrap(z[1] - (math.atan2(dy, dx) - x[2]))])
    Rinv = np.linalg.inv(R)
    Sigma_new = np.linalg.inv(np.linalg.inv(Sigma) + H.T @ Rinv @ H)
    return mu + Sigma_new @ H.T @ Rinv @ y, Sigma_new


def test_first_measurement_starts_the_belief_at_g():
    f = StreamingLandmarkFilter(R, sigma0=0.7)
    x, z = np.array([1.0, -2.0, 0.4]), np.array([3.0, -0.25])
    s = f.step(x, z)
    assert isinstance(s, FilterStep) and s.k == 0 and s.used and math.isnan(s.d2)
    np.testing.assert_allclose(s.mu, [1.0 + 3.0 * math.cos(0.15), -2.0 + 3.0 * math.sin(0.15)], atol=1e-12)
    np.testing.assert_allclose(s.Sigma, 0.49 * np.eye(2), rtol=1e-15, atol=0)
    assert f.started and f.n_steps == 1 and f.n_used == 1


def test_lesson_stream_matches_the_information_form():
    poses, zs = lesson_stream(0)
    assert len(zs) == 43  # landmark (5, 4) is seen 43 times on the lesson's path
    f = StreamingLandmarkFilter(R, sigma0=1.5)
    steps = list(f.run(poses, zs))
    heading = poses[0, 2] + zs[0, 1]
    mu = poses[0, :2] + zs[0, 0] * np.array([math.cos(heading), math.sin(heading)])
    Sigma = 2.25 * np.eye(2)
    for x, z, s in zip(poses[1:], zs[1:], steps[1:]):
        mu, Sigma = information_update(mu, Sigma, x, z, R)
        np.testing.assert_allclose(s.mu, mu, rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.Sigma, Sigma, rtol=1e-9, atol=1e-15)
    # after 43 measurements the belief is about 2 cm wide and within 5 cm of the truth
    assert np.sqrt(np.linalg.eigvalsh(steps[-1].Sigma)).max() < 0.03
    assert np.linalg.norm(steps[-1].mu - [5.0, 4.0]) < 0.05


def test_a_prior_makes_the_first_measurement_an_update():
    prior_mu, prior_S = np.array([4.0, 2.0]), np.diag([1.0, 0.5])
    x, z = np.array([1.0, 0.5, 0.2]), np.array([4.0, 0.3])
    f = StreamingLandmarkFilter(R, mu0=prior_mu, Sigma0=prior_S)
    s = f.step(x, z)
    mu, Sigma = information_update(prior_mu, prior_S, x, z, R)
    np.testing.assert_allclose(s.mu, mu, atol=1e-12)
    np.testing.assert_allclose(s.Sigma, Sigma, atol=1e-12)
    assert s.d2 > 0 and f.n_used == 1
    # mu0 alone takes sigma0^2 I as its covariance
    started = StreamingLandmarkFilter(R, sigma0=2.0, mu0=prior_mu)
    np.testing.assert_array_equal(started.covariance, 4.0 * np.eye(2))


def test_gate_rejects_an_outlier_and_keeps_the_belief():
    mu0, S0 = np.array([5.0, 0.0]), 0.01 * np.eye(2)
    x = np.zeros(3)
    f = StreamingLandmarkFilter(R, mu0=mu0, Sigma0=S0, gate=9.21)
    s = f.step(x, [7.0, 0.0])  # 2 m too far: innovation 2 against sqrt(0.01 + 0.0225) = 0.18 m
    assert not s.used
    assert s.d2 == pytest.approx(4.0 / (0.01 + 0.15**2), rel=1e-12)
    np.testing.assert_array_equal(f.mean, mu0)
    np.testing.assert_array_equal(f.covariance, S0)
    assert f.n_steps == 1 and f.n_used == 0
    assert f.step(x, [5.05, 0.0]).used  # a plausible one still passes


def test_filter_is_consistent_by_monte_carlo():
    """NEES (mu - m)^T Sigma^-1 (mu - m) after 15 updates averages 2 (chi-square, 2 dof)."""
    rng = np.random.default_rng(11)
    truth = np.array([6.0, 3.0])
    L = np.linalg.cholesky(R)
    nees = []
    for _ in range(400):
        f = StreamingLandmarkFilter(R, mu0=truth + rng.normal(0.0, 1.0, 2), Sigma0=np.eye(2))
        for k in range(15):
            x = np.array([0.2 * k, 0.05 * k, 0.03 * k])
            z = lmlib.range_bearing(x, truth) + L @ rng.standard_normal(2)
            f.step(x, z)
        e = f.mean - truth
        nees.append(e @ np.linalg.solve(f.covariance, e))
    # mean of 400 chi-square(2) draws: 2 +/- 3 * 2 / sqrt(400) = 2 +/- 0.3
    assert abs(np.mean(nees) - 2.0) < 0.3


def test_no_attribute_setting_and_copies_out():
    f = StreamingLandmarkFilter(R)
    for name in ("gate", "R", "mean", "_mu", "anything"):
        with pytest.raises(AttributeError):
            setattr(f, name, 1.0)
    with pytest.raises(AttributeError):
        del f._R
    with pytest.raises(ValueError):  # R is read-only configuration
        f.R[0, 0] = 1.0
    s = f.step([0.0, 0.0, 0.0], [5.0, 0.0])
    s.mu[0] = 99.0
    s.Sigma[0, 0] = 99.0
    f.mean[0] = 99.0
    np.testing.assert_array_equal(f.mean, [5.0, 0.0])
    np.testing.assert_array_equal(f.covariance, 2.25 * np.eye(2))


def test_configuration_is_copied_not_shared():
    R_user = R.copy()
    prior = np.array([1.0, 1.0])
    f = StreamingLandmarkFilter(R_user, mu0=prior)
    R_user[0, 0] = 100.0
    prior[0] = 100.0
    assert f.R[0, 0] == 0.15**2 and f.mean[0] == 1.0


@pytest.mark.parametrize("kwargs, name", [
    (dict(R=np.eye(3)), "R"),
    (dict(R=np.array([[1.0, 2.0], [2.0, 1.0]])), "R"),
    (dict(R=R, sigma0=-1.0), "sigma0"),
    (dict(R=R, gate=0.0), "gate"),
    (dict(R=R, Sigma0=np.eye(2)), "Sigma0"),
    (dict(R=R, mu0=[1.0, 2.0, 3.0]), "mu0"),
    (dict(R=R, mu0=[1.0, 2.0], Sigma0=-np.eye(2)), "Sigma0"),
])
def test_bad_configuration_names_the_argument(kwargs, name):
    R_ = kwargs.pop("R")
    with pytest.raises(ValueError, match=name):
        StreamingLandmarkFilter(R_, **kwargs)


def test_bad_step_input_leaves_the_belief_unchanged():
    f = StreamingLandmarkFilter(R, mu0=[5.0, 0.0])
    with pytest.raises(ValueError, match="pose"):
        f.step([0.0, 0.0], [5.0, 0.0])
    with pytest.raises(ValueError, match="range"):
        f.step([0.0, 0.0, 0.0], [-1.0, 0.0])
    assert f.n_steps == 0
    np.testing.assert_array_equal(f.mean, [5.0, 0.0])
    with pytest.raises(ValueError, match="no mean yet"):
        _ = StreamingLandmarkFilter(R).mean
    with pytest.raises(ValueError, match="equal length"):
        list(StreamingLandmarkFilter(R).run([[0.0, 0.0, 0.0]] * 3, [[5.0, 0.0]] * 2))
