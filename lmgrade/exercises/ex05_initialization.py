"""Exercise 5: a new landmark's Gaussian from one measurement.

Independent routes: Jacobians by central finite differences of the inverse
model, a Monte Carlo of the inverse model under small noise (the first-order
covariance must match the sample covariance), and lmlib.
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
from ._checks import expect_spd, fd_jacobian, g_model, random_pose, random_R, random_spd, unpack

EXERCISE = Exercise(
    id="ex05",
    notebook="ex05_initialization.ipynb",
    title="Landmark initialisation",
    functions=("init_landmark",),
    forbidden=("lmlib.init_landmark", "lmlib.initialization.init_landmark", "lmlib.robust"),
)

HINT = "Sigma = G_z R G_z^T (+ G_x Q_x G_x^T with a pose covariance), mean = g(pose, z)"


def _case(rng, r_range=(1.0, 8.0)):
    pose = random_pose(rng)
    z = np.array([rng.uniform(*r_range), rng.uniform(-np.pi, np.pi)])
    return pose, z, random_R(rng)


def _pose_cov(rng):
    """A pose covariance: centimetres in position, about a degree in heading, correlated."""
    D = np.diag([rng.uniform(0.02, 0.1), rng.uniform(0.02, 0.1), np.deg2rad(rng.uniform(0.3, 2))])
    C = random_spd(rng, 3, scale=1.0, cond=3.0)
    C = C / np.sqrt(np.outer(np.diag(C), np.diag(C)))      # a correlation matrix
    return D @ C @ D


def _first_order(pose, z, R, Q=None):
    G_z = fd_jacobian(lambda zz: g_model(pose, zz), z)
    Sigma = G_z @ R @ G_z.T
    if Q is not None:
        G_x = fd_jacobian(lambda p: g_model(p, z), pose)
        Sigma = Sigma + G_x @ Q @ G_x.T
    return g_model(pose, z), Sigma


def _sigma_hint(Sigma, pose, z, R, Q=None) -> str:
    """The hint for a wrong Sigma: a known mistake when Sigma is exactly what it gives."""
    G_z = fd_jacobian(lambda zz: g_model(pose, zz), z)
    G_x = fd_jacobian(lambda p: g_model(p, z), pose)
    s0 = lmlib.LESSON_SIGMA0**2 * np.eye(2)
    pose_term = 0.0 if Q is None else G_x @ Q @ G_x.T
    mistakes = (
        (s0, "Sigma is the lesson's constant sigma0^2 I (exercise 7's choice for a new "
             "landmark); here it is propagated from the sensor: G_z R G_z^T"),
        (G_z @ s0 @ G_z.T + pose_term, "you propagated sigma0^2 I through G_z: propagate R, the "
                                       "sensor's noise, G_z R G_z^T"),
        (G_z.T @ R @ G_z + pose_term, "the Jacobian is on the wrong side: G_z R G_z^T, not "
                                      "G_z^T R G_z"),
    )
    if Q is not None:
        mistakes += (
            (G_z @ R @ G_z.T, "the pose term is missing: add G_x pose_cov G_x^T"),
            (G_z @ R @ G_z.T - pose_term, "the pose term is subtracted: it adds, "
                                          "G_z R G_z^T + G_x pose_cov G_x^T"),
        )
    for wrong, hint in mistakes:
        if np.allclose(Sigma, wrong, rtol=1e-5, atol=1e-9):
            return hint
    return HINT


def _call(student, pose, z, R, Q=None):
    """``(mu, Sigma)`` from the student, or a Failure.

    Sigma must be a covariance before it is compared with anything: positive
    variances, symmetric, positive-definite.  A loose comparison (the Monte Carlo
    test's 3%) must never let a covariance with a negative variance through.
    """
    inputs = dict(pose=pose, z=z, R=R) if Q is None else dict(pose=pose, z=z, R=R, pose_cov=Q)
    args = (pose, z, R) if Q is None else (pose, z, R, Q)
    mu, Sigma = unpack(student.init_landmark(*args), 2, "init_landmark", inputs=inputs)
    mu = as_result_array(mu, "mu", (2,), inputs)
    Sigma = expect_spd(Sigma, "Sigma", inputs=inputs, shape=(2, 2))
    return (mu, Sigma), inputs


@EXERCISE.test(points=1)
def mean_is_the_inverse_model(student):
    """mu = (x + r cos(theta + phi), y + r sin(theta + phi)) at 5 random cases."""
    rng = seeded("ex05.mean")
    for _ in range(5):
        pose, z, R = _case(rng)
        (mu, _), inputs = _call(student, pose, z, R)
        expect_close(mu, g_model(pose, z), what="mu", inputs=inputs,
                     hint="the bearing is measured from the heading: use theta + phi")


@EXERCISE.test(points=2)
def covariance_from_measurement_noise(student):
    """Without pose_cov, Sigma = G_z R G_z^T (G_z by finite differences) at 5 random cases."""
    rng = seeded("ex05.noise")
    for _ in range(5):
        pose, z, R = _case(rng)
        (_, Sigma), inputs = _call(student, pose, z, R)
        expect_close(Sigma, _first_order(pose, z, R)[1], what="Sigma", atol=1e-9, rtol=1e-5,
                     inputs=inputs, hint=_sigma_hint(Sigma, pose, z, R))


@EXERCISE.test(points=2)
def covariance_with_pose_uncertainty(student):
    """With pose_cov, Sigma adds G_x pose_cov G_x^T, at 5 random cases."""
    rng = seeded("ex05.pose_cov")
    for _ in range(5):
        pose, z, R = _case(rng)
        Q = _pose_cov(rng)
        (mu, Sigma), inputs = _call(student, pose, z, R, Q)
        mu_w, Sigma_w = _first_order(pose, z, R, Q)
        expect_close(mu, mu_w, what="mu", inputs=inputs)
        expect_close(Sigma, Sigma_w, what="Sigma", atol=1e-9, rtol=1e-5, inputs=inputs,
                     hint=_sigma_hint(Sigma, pose, z, R, Q))


@EXERCISE.test(points=2)
def matches_monte_carlo_of_the_inverse_model(student):
    """For small noise, Sigma matches the sample covariance of g under noisy pose and measurement."""
    rng = seeded("ex05.monte_carlo")
    n = 100_000
    for with_pose in (False, True):
        pose, z, _ = _case(rng, r_range=(2.0, 6.0))
        R = np.diag([0.05**2, np.deg2rad(0.5) ** 2])
        Q = np.diag([0.03**2, 0.02**2, np.deg2rad(0.5) ** 2]) if with_pose else None
        (_, Sigma), inputs = _call(student, pose, z, R, Q)
        dz = rng.standard_normal((n, 2)) @ np.linalg.cholesky(R).T
        dp = (rng.standard_normal((n, 3)) @ np.linalg.cholesky(Q).T) if with_pose else 0.0
        P, Z = pose + dp, z + dz
        a = P[..., 2] + Z[:, 1]
        pts = np.column_stack([P[..., 0] + Z[:, 0] * np.cos(a), P[..., 1] + Z[:, 0] * np.sin(a)])
        C = np.cov(pts.T)
        err = np.linalg.norm(Sigma - C) / np.linalg.norm(C)
        expect_true(err < 0.03,
                    f"Sigma is {err:.1%} away (Frobenius) from the sample covariance of "
                    f"{n} noisy inverse projections, {show(C)}; got {show(Sigma)}",
                    inputs=inputs, hint=HINT)


@EXERCISE.test(points=1)
def agrees_with_lmlib(student):
    """mu and Sigma agree with lmlib's, with and without pose_cov, bearings near +-pi included."""
    rng = seeded("ex05.lmlib")
    for k in range(6):
        pose, z, R = _case(rng)
        if k < 2:
            z[1] = (np.pi - 1e-3) * (1 if k == 0 else -1)
        Q = _pose_cov(rng) if k % 2 else None
        (mu, Sigma), inputs = _call(student, pose, z, R, Q)
        mu_w, Sigma_w = lmlib.init_landmark(pose, z, R, Q)
        expect_close(mu, mu_w, what="mu", inputs=inputs)
        expect_close(Sigma, Sigma_w, what="Sigma", atol=1e-12, rtol=1e-7, inputs=inputs)


@EXERCISE.test(points=1, requires=("covariance_from_measurement_noise",))
def covariance_is_a_covariance(student):
    """Sigma has positive variances and is symmetric positive-definite, for an elongated R and a
    large pose covariance too; pose_cov=None equals leaving it out."""
    rng = seeded("ex05.spd")
    pose, z, R = _case(rng)
    (_, Sigma), inputs = _call(student, pose, z, R)
    got = unpack(student.init_landmark(pose, z, R, None), 2, "init_landmark(pose, z, R, None)",
                 inputs=dict(inputs, pose_cov=None))
    expect_close(got[1], Sigma, what="Sigma with pose_cov=None", inputs=dict(inputs, pose_cov=None),
                 hint="None means the pose is exact: no pose term")
    # Range noise 100 times the bearing's spread at this range, and a pose term larger than
    # the sensor's: a subtracted or mis-signed term shows as a negative variance here.
    pose, z = np.array([1.0, -2.0, 0.7]), np.array([6.0, -2.5])
    R = np.diag([0.3**2, np.deg2rad(0.05) ** 2])
    Q = np.diag([0.5**2, 0.4**2, np.deg2rad(3.0) ** 2])
    _call(student, pose, z, R)
    _call(student, pose, z, R, Q)


@EXERCISE.test(points=1, requires=("covariance_from_measurement_noise",
                                   "covariance_with_pose_uncertainty"), why=BAD_INPUT)
def rejects_a_covariance_with_a_negative_variance(student):
    """An R or pose_cov that is not a covariance (a negative variance, a negative eigenvalue,
    not symmetric) raises ValueError instead of coming back as a plausible-looking Sigma."""
    pose, z = np.array([1.0, 2.0, 0.3]), np.array([4.0, -0.5])
    R_ok, Q_ok = np.diag([0.15**2, np.deg2rad(2.0) ** 2]), np.diag([0.05**2, 0.05**2, 0.01**2])
    cases = (
        ("R with a negative variance", np.diag([-0.01, 0.001]), None),
        # Positive diagonal, but the variance along (1, -1) is 0.01 - 0.02 < 0.
        ("R with a negative eigenvalue", np.array([[0.01, 0.02], [0.02, 0.01]]), None),
        ("R not symmetric", np.array([[0.01, 0.005], [0.0, 0.001]]), None),
        ("pose_cov with a negative variance", R_ok, np.diag([0.0025, 0.0025, -1e-4])),
        ("pose_cov not symmetric", R_ok, Q_ok + np.array([[0, 1e-3, 0], [0, 0, 0], [0, 0, 0]])),
    )
    for what, R, Q in cases:
        args = (pose, z, R) if Q is None else (pose, z, R, Q)
        inputs = dict(pose=pose, z=z, R=R) if Q is None else dict(pose=pose, z=z, R=R, pose_cov=Q)
        expect_raises(lambda args=args: student.init_landmark(*args), "ValueError",
                      what=f"init_landmark with {what}", inputs=inputs,
                      hint="check that R (and pose_cov) is symmetric with no eigenvalue below 0 "
                           "(np.linalg.eigvalsh) before propagating it; raise ValueError naming it")


@EXERCISE.test(points=1, requires=("covariance_from_measurement_noise",), why=BAD_INPUT)
def rejects_bad_range(student):
    """init_landmark raises ValueError for a range <= 0."""
    pose, R = np.zeros(3), np.diag([0.01, 0.001])
    z = np.array([-0.5, 0.1])
    expect_raises(lambda: student.init_landmark(pose, z, R), "ValueError",
                  what="init_landmark with r < 0", inputs=dict(pose=pose, z=z, R=R))
