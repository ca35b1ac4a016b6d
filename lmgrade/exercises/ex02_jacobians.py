"""Exercise 2: Jacobians of the range-bearing model and of its inverse, by hand and with sympy.

Expected values come from central finite differences of the models written out
in :mod:`._checks` (an independent route) and from lmlib.
"""

from __future__ import annotations

import numpy as np

import lmlib

from ..spec import BAD_INPUT, Exercise, Failure, StudentError, expect_close, expect_raises, seeded
from ._checks import fd_jacobian, g_model, h_model, point_at, random_pose, unpack

EXERCISE = Exercise(
    id="ex02",
    notebook="ex02_jacobians.ipynb",
    title="Jacobians of the sensor model",
    functions=("landmark_jacobian", "inverse_jacobians", "derive_landmark_jacobian"),
    forbidden=(
        "lmlib.landmark_jacobian", "lmlib.jacobians.landmark_jacobian",
        "lmlib.inverse_jacobians", "lmlib.jacobians.inverse_jacobians",
        "lmlib.initialization.inverse_jacobians",
    ),
)

H_HINT = ("row 0 is d r / d(m_x, m_y) = (dx, dy) / r; row 1 is d bearing / d(m_x, m_y) "
          "= (-dy, dx) / r^2, with dx = m_x - x, dy = m_y - y")
G_HINT = ("with psi = theta + bearing: G_x = [[1, 0, -r sin psi], [0, 1, r cos psi]], "
          "G_z = [[cos psi, -r sin psi], [sin psi, r cos psi]]")


def _cases(label, n, bearings=None):
    """``n`` (pose, landmark, z) triples; landmarks 0.5-10 m away at any bearing."""
    rng = seeded(label)
    out = []
    for k in range(n):
        pose = random_pose(rng)
        r = rng.uniform(0.5, 10.0)
        b = rng.uniform(-np.pi, np.pi) if bearings is None else bearings[k % len(bearings)]
        out.append((pose, point_at(pose, r, b), np.array([r, b])))
    return out


def _fd_H(pose, m):
    return fd_jacobian(lambda mm: h_model(pose, mm), m, angle_rows=(1,))


@EXERCISE.test(points=2)
def H_matches_finite_differences(student):
    """landmark_jacobian equals central finite differences of h at 6 random configurations."""
    for pose, m, _ in _cases("ex02.H_fd", 6):
        got = student.landmark_jacobian(pose, m)
        expect_close(got, _fd_H(pose, m), what="H", atol=1e-6, rtol=1e-5,
                     inputs=dict(pose=pose, landmark=m), hint=H_HINT)


@EXERCISE.test(points=1)
def H_behind_the_robot(student):
    """landmark_jacobian is right for landmarks behind the robot, where the bearing is near +-pi."""
    for pose, m, _ in _cases("ex02.H_behind", 4, bearings=(np.pi - 1e-3, -np.pi + 1e-3, 3.0, -3.0)):
        got = student.landmark_jacobian(pose, m)
        expect_close(got, lmlib.landmark_jacobian(pose, m), what="H", atol=1e-9, rtol=1e-7,
                     inputs=dict(pose=pose, landmark=m), hint=H_HINT)
        expect_close(got, _fd_H(pose, m), what="H", atol=1e-6, rtol=1e-5,
                     inputs=dict(pose=pose, landmark=m), hint=H_HINT)


@EXERCISE.test(points=1, requires=("H_matches_finite_differences",), why=BAD_INPUT)
def H_rejects_landmark_at_sensor(student):
    """landmark_jacobian raises ValueError when the landmark sits on the sensor (r = 0)."""
    pose = np.array([1.5, -2.0, 0.3])
    expect_raises(lambda: student.landmark_jacobian(pose, pose[:2].copy()), "ValueError",
                  what="landmark_jacobian at r = 0", inputs=dict(pose=pose, landmark=pose[:2]),
                  hint="both rows divide by r or r^2: check r == 0 and raise ValueError")


@EXERCISE.test(points=2)
def inverse_jacobians_match_finite_differences(student):
    """G_x and G_z equal central finite differences of g at 6 random configurations."""
    for pose, _, z in _cases("ex02.G_fd", 6):
        got = unpack(student.inverse_jacobians(pose, z), 2, "inverse_jacobians",
                     inputs=dict(pose=pose, z=z))
        want_x = fd_jacobian(lambda p, z=z: g_model(p, z), pose)
        want_z = fd_jacobian(lambda zz, pose=pose: g_model(pose, zz), z)
        expect_close(got[0], want_x, what="G_x", atol=1e-6, rtol=1e-5,
                     inputs=dict(pose=pose, z=z), hint=G_HINT)
        expect_close(got[1], want_z, what="G_z", atol=1e-6, rtol=1e-5,
                     inputs=dict(pose=pose, z=z), hint=G_HINT)


@EXERCISE.test(points=1)
def inverse_jacobians_match_lmlib(student):
    """inverse_jacobians agrees with lmlib's to round-off, bearings on both sides of +-pi."""
    for pose, _, z in _cases("ex02.G_lmlib", 4, bearings=(np.pi - 1e-3, -np.pi + 1e-3, 0.0, 1.0)):
        got = unpack(student.inverse_jacobians(pose, z), 2, "inverse_jacobians",
                     inputs=dict(pose=pose, z=z))
        want_x, want_z = lmlib.inverse_jacobians(pose, z)
        expect_close(got[0], want_x, what="G_x", inputs=dict(pose=pose, z=z), hint=G_HINT)
        expect_close(got[1], want_z, what="G_z", inputs=dict(pose=pose, z=z), hint=G_HINT)


@EXERCISE.test(points=1, requires=("inverse_jacobians_match_finite_differences",), why=BAD_INPUT)
def inverse_jacobians_reject_bad_range(student):
    """inverse_jacobians raises ValueError for a range <= 0."""
    pose = np.array([0.0, 1.0, 0.5])
    for r in (0.0, -1.0):
        z = np.array([r, 0.2])
        expect_raises(lambda z=z: student.inverse_jacobians(pose, z), "ValueError",
                      what="inverse_jacobians with r <= 0", inputs=dict(pose=pose, z=z),
                      hint="a range is a distance and must be > 0")


def _symbolic_values(rng):
    pose = random_pose(rng)
    m = point_at(pose, rng.uniform(0.5, 10.0), rng.uniform(-np.pi, np.pi))
    return pose, m, _named(pose, m)


def _named(pose, m):
    """Values for the symbols by name, as plain floats (they are printed in messages)."""
    return {"x": float(pose[0]), "y": float(pose[1]), "theta": float(pose[2]),
            "m_x": float(m[0]), "m_y": float(m[1])}


def _evaluate(student, values):
    try:
        return student.evaluate_symbolic("derive_landmark_jacobian", values)
    except StudentError as err:
        if err.kind == "NotImplementedError":
            raise                       # the runner says "not implemented yet"
        raise Failure(f"derive_landmark_jacobian() could not be evaluated at {values}: "
                      f"{err.kind}: {err.message}\n  hint: return a sympy Matrix whose only "
                      "symbols are named x, y, theta, m_x, m_y") from None


@EXERCISE.test(points=2)
def symbolic_jacobian_values(student):
    """derive_landmark_jacobian() is a sympy Matrix that evaluates to H at 4 random points."""
    rng = seeded("ex02.symbolic")
    for _ in range(4):
        pose, m, values = _symbolic_values(rng)
        got = _evaluate(student, values)
        expect_close(got, _fd_H(pose, m), what="derive_landmark_jacobian() at the inputs",
                     atol=1e-6, rtol=1e-5, inputs=values,
                     hint="differentiate [r, bearing] with respect to (m_x, m_y), in that order "
                          "(Matrix.jacobian([m_x, m_y]))")


@EXERCISE.test(points=1)
def symbolic_jacobian_behind_the_robot(student):
    """The sympy Jacobian is right behind the robot too (atan2, not atan of a ratio)."""
    pose = np.array([2.0, -1.0, 0.25])
    for b in (np.pi - 0.2, -np.pi + 0.2):
        m = point_at(pose, 3.0, b)
        values = _named(pose, m)
        got = _evaluate(student, values)
        expect_close(got, _fd_H(pose, m), what="derive_landmark_jacobian()", atol=1e-6,
                     rtol=1e-5, inputs=values)
