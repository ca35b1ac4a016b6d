"""Exercise 3: the per-landmark EKF update.

Independent routes: the exact Gaussian posterior of the model linearised at the
prior mean, computed in information form (precisions add), which shares no
formula with the Kalman-gain form the student writes; innovations from the
models in :mod:`._checks`; and lmlib's reference update.
"""

from __future__ import annotations

import numpy as np

import lmlib

from ..spec import (
    BAD_INPUT,
    Exercise,
    as_result_array,
    expect_close,
    expect_raises,
    expect_true,
    seeded,
    show,
)
from ._checks import expect_spd, h_model, point_at, random_pose, random_R, random_spd, unpack, wrap

EXERCISE = Exercise(
    id="ex03",
    notebook="ex03_ekf_update.ipynb",
    title="The EKF landmark update",
    functions=("ekf_update",),
    forbidden=(
        "lmlib.ekf_update", "lmlib.ekf.ekf_update", "lmlib.ekf._update", "lmlib.mapper._update",
        "lmlib.innovations", "lmlib.association.innovations", "lmlib.mapper.innovations",
        "lmlib.mapper", "lmlib.robust", "lmlib.streaming", "lmlib._compiled",
    ),
)


def _case(rng, bearing=None, prior_scale=0.3):
    """A prior, a pose, a measurement and R: the landmark 2-8 m away, the prior near it."""
    pose = random_pose(rng)
    b = rng.uniform(-1.2, 1.2) if bearing is None else bearing
    truth = point_at(pose, rng.uniform(2.0, 8.0), b)
    Sigma = random_spd(rng, 2, scale=prior_scale**2, cond=6.0)
    mu = truth + np.linalg.cholesky(Sigma) @ rng.standard_normal(2)
    R = random_R(rng)
    z = h_model(pose, truth) + np.linalg.cholesky(R) @ rng.standard_normal(2)
    z[1] = wrap(z[1])
    return mu, Sigma, pose, z, R


def _H(pose, mu):
    dx, dy = mu[0] - pose[0], mu[1] - pose[1]
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    return np.array([[dx / r, dy / r], [-dy / q, dx / q]])


def _information_posterior(mu, Sigma, pose, z, R):
    """Exact posterior of z = h(mu) + H (m - mu) + v: precision Sigma^-1 + H^T R^-1 H."""
    H = _H(pose, mu)
    y = z - h_model(pose, mu)
    y[1] = wrap(y[1])
    Rinv = np.linalg.inv(R)
    precision = np.linalg.inv(Sigma) + H.T @ Rinv @ H
    P = np.linalg.inv(precision)
    # Posterior mean of the linear model: mu + P H^T R^-1 y (the normal equations).
    return mu + P @ H.T @ Rinv @ y, P, y, H @ Sigma @ H.T + R


SHAPES = (("mu_new", (2,)), ("Sigma_new", (2, 2)), ("y", (2,)), ("S", (2, 2)))


def _call(student, mu, Sigma, pose, z, R):
    """The student's four outputs as float arrays of the right shapes, or a Failure."""
    inputs = dict(mu=mu, Sigma=Sigma, pose=pose, z=z, R=R)
    got = unpack(student.ekf_update(mu, Sigma, pose, z, R), 4, "ekf_update", inputs=inputs)
    arrays = [as_result_array(g, name, shape, inputs) for g, (name, shape) in zip(got, SHAPES)]
    return arrays, inputs


def _cause(got, mu, Sigma, pose, z, R):
    """A hint naming the first wrong intermediate (y, then S), for a wrong mu_new or Sigma_new."""
    _, _, y, S = _information_posterior(mu, Sigma, pose, z, R)
    if not np.allclose(got[2], y, atol=1e-8, rtol=1e-6):
        return (f"your y is already wrong ({show(got[2])}, expected {show(y)}): fix "
                "y = z - h(pose, mu), bearing wrapped, first")
    if not np.allclose(got[3], S, atol=1e-8, rtol=1e-6):
        return (f"your S is already wrong ({show(got[3])}, expected {show(S)}): fix "
                "S = H Sigma H^T + R first")
    return None


@EXERCISE.test(points=1)
def one_update_all_four_outputs(student):
    """On one random case, ekf_update returns (mu_new, Sigma_new, y, S) of shapes (2,), (2, 2),
    (2,), (2, 2) and the right values (checked in order of cause: y, S, mu_new, Sigma_new)."""
    mu, Sigma, pose, z, R = _case(seeded("ex03.shapes"))
    got, inputs = _call(student, mu, Sigma, pose, z, R)
    want = _information_posterior(mu, Sigma, pose, z, R)
    expect_close(got[2], want[2], what="y", atol=1e-6, rtol=1e-6, inputs=inputs,
                 hint="y = z - h(pose, mu): measured minus predicted, bearing wrapped")
    expect_close(got[3], want[3], what="S", atol=1e-6, rtol=1e-6, inputs=inputs,
                 hint="S = H Sigma H^T + R, with H evaluated at the prior mean mu")
    expect_close(got[0], want[0], what="mu_new", atol=1e-6, rtol=1e-6, inputs=inputs,
                 hint="mu_new = mu + K y with K = Sigma H^T S^-1")
    expect_close(got[1], want[1], what="Sigma_new", atol=1e-6, rtol=1e-6, inputs=inputs,
                 hint="Sigma_new = (I - K H) Sigma (I - K H)^T + K R K^T")


@EXERCISE.test(points=2)
def innovation_and_its_covariance(student):
    """y = z - h(pose, mu) (bearing wrapped) and S = H Sigma H^T + R, at 5 random cases."""
    rng = seeded("ex03.innovation")
    for _ in range(5):
        mu, Sigma, pose, z, R = _case(rng)
        got, inputs = _call(student, mu, Sigma, pose, z, R)
        _, _, y, S = _information_posterior(mu, Sigma, pose, z, R)
        expect_close(got[2], y, what="y", inputs=inputs,
                     hint="y = z - h(pose, mu): measured minus predicted, bearing wrapped")
        expect_close(got[3], S, what="S", inputs=inputs,
                     hint="S = H Sigma H^T + R, with H evaluated at the prior mean mu")


@EXERCISE.test(points=3)
def exact_posterior_of_linearised_model(student):
    """mu_new and Sigma_new equal the exact Gaussian posterior of the model linearised at mu."""
    rng = seeded("ex03.posterior")
    for scale in (0.05, 0.3, 1.5, 0.3, 0.8):
        mu, Sigma, pose, z, R = _case(rng, prior_scale=scale)
        got, inputs = _call(student, mu, Sigma, pose, z, R)
        mu_w, P_w, _, _ = _information_posterior(mu, Sigma, pose, z, R)
        cause = _cause(got, mu, Sigma, pose, z, R)
        expect_close(got[0], mu_w, what="mu_new", atol=1e-8, rtol=1e-7, inputs=inputs,
                     hint=cause or "mu_new = mu + K y with K = Sigma H^T S^-1")
        expect_close(got[1], P_w, what="Sigma_new", atol=1e-10, rtol=1e-6, inputs=inputs,
                     hint=cause or "Sigma_new = (I - K H) Sigma (I - K H)^T + K R K^T")


@EXERCISE.test(points=2)
def bearing_innovation_wraps_across_pi(student):
    """A landmark behind the robot, measured on the other side of +-pi, gives a small innovation."""
    pose = np.array([1.0, -2.0, 0.3])
    R = np.diag([0.1**2, np.deg2rad(2.0) ** 2])
    Sigma = np.diag([0.2**2, 0.3**2])
    for predicted, measured in ((np.pi - 0.01, -np.pi + 0.02), (-np.pi + 0.005, np.pi - 0.015)):
        mu = point_at(pose, 4.0, predicted)
        z = np.array([4.1, measured])
        got, inputs = _call(student, mu, Sigma, pose, z, R)
        mu_w, P_w, y, _ = _information_posterior(mu, Sigma, pose, z, R)
        expect_close(got[2], y, what="y", inputs=inputs,
                     hint="wrap the bearing of the innovation into [-pi, pi): the two bearings "
                          "are a few hundredths of a radian apart, not almost 2 pi")
        expect_close(got[0], mu_w, what="mu_new", atol=1e-8, rtol=1e-7, inputs=inputs,
                     hint=_cause(got, mu, Sigma, pose, z, R))


@EXERCISE.test(points=1, requires=("exact_posterior_of_linearised_model",))
def covariance_stays_symmetric_positive_definite(student):
    """Sigma_new is symmetric, positive-definite and no larger than Sigma, even with a tiny R."""
    rng = seeded("ex03.spd")
    for r_scale in (1.0, 1e-4, 1e-7):
        mu, Sigma, pose, z, R = _case(rng, prior_scale=2.0)
        R = R * r_scale
        got, inputs = _call(student, mu, Sigma, pose, z, R)
        P = expect_spd(got[1], "Sigma_new", inputs=inputs, shape=(2, 2))
        shrink = np.linalg.eigvalsh(Sigma - 0.5 * (P + P.T))
        expect_true(shrink.min() >= -1e-9 * np.abs(Sigma).max(),
                    f"Sigma - Sigma_new must be positive semi-definite (a measurement never adds "
                    f"uncertainty), its eigenvalues are {show(shrink)}", inputs=inputs)


def _exact_posterior_covariance(mu, Sigma, pose, R) -> np.ndarray:
    """(Sigma^-1 + H^T R^-1 H)^-1 for these very float inputs, in 50-digit arithmetic (mpmath)."""
    import mpmath

    with mpmath.workdps(50):
        dx = mpmath.mpf(float(mu[0])) - mpmath.mpf(float(pose[0]))
        dy = mpmath.mpf(float(mu[1])) - mpmath.mpf(float(pose[1]))
        q = dx * dx + dy * dy
        r = mpmath.sqrt(q)
        H = mpmath.matrix([[dx / r, dy / r], [-dy / q, dx / q]])
        info = (mpmath.matrix(np.asarray(Sigma, float).tolist()) ** -1
                + H.T * mpmath.matrix(np.asarray(R, float).tolist()) ** -1 * H)
        return np.array((info ** -1).tolist(), dtype=float)


#: A prior known to a kilometre or to 100 m, a sensor precise to 0.1 mm or far better:
#: Sigma_new is 1e-14 of Sigma or less, below what the difference Sigma - K H Sigma keeps of
#: its digits.  Measured against the 50-digit posterior (largest entry error over largest
#: entry): the short forms (I - K H) Sigma and Sigma - K S K^T, symmetrised, are 1e-2 off in
#: the first case and 50 to 200 times off (indefinite) in the second; the Joseph form, the
#: information form and lmlib are within 3e-14.  The test's tolerance is 1e-6.
JOSEPH_CASES = (
    (1000.0, np.diag([1e-4**2, 2e-5**2])),
    (100.0, np.diag([1e-7**2, 2e-8**2])),
)
JOSEPH_HINT = ("R is tiny against Sigma here, and the short form (I - K H) Sigma loses its digits to "
               "cancellation: use the Joseph form (I - K H) Sigma (I - K H)^T + K R K^T")


@EXERCISE.test(points=1)
def joseph_form_keeps_a_tiny_posterior(student):
    """With a vague prior and a very precise sensor, Sigma_new equals the exact posterior (in
    50-digit arithmetic) to 1e-6: the Joseph form does, the short form (I - K H) Sigma does not."""
    pose, mu = np.array([1.0, -2.0, 0.3]), np.array([4.0, 1.5])
    for sd, R in JOSEPH_CASES:
        Sigma = sd**2 * np.array([[1.0, 0.3], [0.3, 0.5]])
        z = h_model(pose, mu) + 2.0 * np.sqrt(np.diag(R))
        got, inputs = _call(student, mu, Sigma, pose, z, R)
        want = _exact_posterior_covariance(mu, Sigma, pose, R)
        scale = float(np.max(np.abs(want)))
        expect_close(got[1], want, what="Sigma_new", atol=1e-6 * scale, rtol=1e-6, inputs=inputs,
                     hint=_cause(got, mu, Sigma, pose, z, R) or JOSEPH_HINT)


@EXERCISE.test(points=2)
def agrees_with_lmlib(student):
    """All four outputs agree with lmlib's update at 6 random cases."""
    rng = seeded("ex03.lmlib")
    for _ in range(6):
        mu, Sigma, pose, z, R = _case(rng, bearing=rng.uniform(-np.pi, np.pi))
        got, inputs = _call(student, mu, Sigma, pose, z, R)
        want = lmlib.ekf_update(mu, Sigma, pose, z, R)
        for k in (2, 3, 0, 1):                  # causes first: y, S, then mu_new, Sigma_new
            expect_close(got[k], want[k], what=SHAPES[k][0], atol=1e-9, rtol=1e-6, inputs=inputs)


@EXERCISE.test(points=1)
def repeated_updates(student):
    """Twenty updates in a row of one landmark follow lmlib's, and shrink the covariance."""
    rng = seeded("ex03.sequence")
    truth = np.array([4.0, 3.0])
    R = np.diag([0.15**2, np.deg2rad(2.0) ** 2])
    mu, Sigma = truth + np.array([0.8, -0.6]), 1.5**2 * np.eye(2)
    mu_ref, Sigma_ref = mu.copy(), Sigma.copy()
    for k in range(20):
        pose = np.array([0.3 * k, -1.0 + 0.1 * k, 0.05 * k])
        z = h_model(pose, truth) + np.linalg.cholesky(R) @ rng.standard_normal(2)
        got, inputs = _call(student, mu, Sigma, pose, z, R)
        mu_ref, Sigma_ref, _, _ = lmlib.ekf_update(mu_ref, Sigma_ref, pose, z, R)
        mu, Sigma = got[0], got[1]
        expect_close(mu, mu_ref, what=f"mu after update {k + 1}", atol=1e-7, inputs=inputs)
        expect_close(Sigma, Sigma_ref, what=f"Sigma after update {k + 1}", atol=1e-9,
                     rtol=1e-5, inputs=inputs)


@EXERCISE.test(points=1, requires=("exact_posterior_of_linearised_model",), why=BAD_INPUT)
def rejects_prior_at_the_sensor(student):
    """ekf_update raises ValueError when the prior mean sits on the sensor (r = 0)."""
    pose = np.array([2.0, 1.0, 0.0])
    mu, Sigma, z, R = pose[:2].copy(), np.eye(2), np.array([1.0, 0.0]), np.eye(2) * 0.01
    expect_raises(lambda: student.ekf_update(mu, Sigma, pose, z, R),
                  "ValueError", what="ekf_update with mu at the sensor position",
                  inputs=dict(mu=mu, Sigma=Sigma, pose=pose, z=z, R=R),
                  hint="H divides by r: check r == 0 before linearising")
