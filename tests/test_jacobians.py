"""H, G_x and G_z against central finite differences and against sympy."""

import numpy as np
import pytest
import sympy as sp
from _helpers import landmark_in_view, random_pose

from lmlib import (
    inverse_jacobians,
    inverse_range_bearing,
    landmark_jacobian,
    range_bearing,
    wrap_angle,
)


def central_difference(f, x0, eps=1e-6, wrap_rows=()):
    """Jacobian of f at x0 by central differences; rows in wrap_rows are angles."""
    x0 = np.asarray(x0, dtype=float)
    cols = []
    for j in range(len(x0)):
        d = np.zeros_like(x0)
        d[j] = eps
        diff = f(x0 + d) - f(x0 - d)
        for i in wrap_rows:
            diff[i] = wrap_angle(diff[i])
        cols.append(diff / (2 * eps))
    return np.column_stack(cols)


@pytest.fixture(scope="module")
def symbolic():
    x, y, th, mx, my, r, phi = sp.symbols("x y theta m_x m_y r phi", real=True)
    h = sp.Matrix([sp.sqrt((mx - x) ** 2 + (my - y) ** 2), sp.atan2(my - y, mx - x) - th])
    g = sp.Matrix([x + r * sp.cos(th + phi), y + r * sp.sin(th + phi)])
    H = sp.lambdify((x, y, th, mx, my), h.jacobian([mx, my]), "numpy")
    Gx = sp.lambdify((x, y, th, r, phi), g.jacobian([x, y, th]), "numpy")
    Gz = sp.lambdify((x, y, th, r, phi), g.jacobian([r, phi]), "numpy")
    return H, Gx, Gz


def test_H_matches_finite_differences(rng):
    for _ in range(100):
        pose = random_pose(rng)
        m = landmark_in_view(rng, pose, r_min=0.5)
        fd = central_difference(lambda mm, pose=pose: range_bearing(pose, mm), m, wrap_rows=(1,))
        np.testing.assert_allclose(landmark_jacobian(pose, m), fd, rtol=1e-6, atol=1e-8)


def test_H_matches_sympy(rng, symbolic):
    H_sym, _, _ = symbolic
    for _ in range(100):
        pose = random_pose(rng)
        m = rng.uniform(-10, 10, 2)
        np.testing.assert_allclose(landmark_jacobian(pose, m), H_sym(*pose, *m),
                                   rtol=1e-12, atol=1e-14)


def test_inverse_jacobians_match_finite_differences(rng):
    for _ in range(100):
        pose = random_pose(rng)
        z = np.array([rng.uniform(0.5, 8.0), rng.uniform(-np.pi, np.pi)])
        G_x, G_z = inverse_jacobians(pose, z)
        assert G_x.shape == (2, 3) and G_z.shape == (2, 2)
        np.testing.assert_allclose(
            G_x, central_difference(lambda p, z=z: inverse_range_bearing(p, z), pose), atol=1e-7)
        np.testing.assert_allclose(
            G_z, central_difference(lambda zz, pose=pose: inverse_range_bearing(pose, zz), z), atol=1e-7)


def test_inverse_jacobians_match_sympy(rng, symbolic):
    _, Gx_sym, Gz_sym = symbolic
    for _ in range(100):
        pose = random_pose(rng)
        z = np.array([rng.uniform(0.1, 8.0), rng.uniform(-np.pi, np.pi)])
        G_x, G_z = inverse_jacobians(pose, z)
        np.testing.assert_allclose(G_x, Gx_sym(*pose, *z), atol=1e-12)
        np.testing.assert_allclose(G_z, Gz_sym(*pose, *z), atol=1e-12)


def test_H_inverts_G_z(rng):
    # h(g(z)) = z, so H evaluated at g(z) times G_z is the identity (chain rule).
    for _ in range(50):
        pose = random_pose(rng)
        z = np.array([rng.uniform(0.5, 8.0), rng.uniform(-1.2, 1.2)])
        m = inverse_range_bearing(pose, z)
        _, G_z = inverse_jacobians(pose, z)
        np.testing.assert_allclose(landmark_jacobian(pose, m) @ G_z, np.eye(2), atol=1e-10)


def test_H_is_singular_at_the_sensor():
    with pytest.raises(ValueError, match="r = 0"):
        landmark_jacobian([1.0, 2.0, 0.3], [1.0, 2.0])


@pytest.mark.parametrize("z", [[0.0, 0.2], [2.0, np.inf], [[2.0, 0.1]]])
def test_inverse_jacobians_reject_bad_z(z):
    with pytest.raises(ValueError, match=r"\bz\b"):
        inverse_jacobians([0.0, 0.0, 0.0], z)
