"""The grid index and the gate radius that makes its pruning exact.

The radius is checked against a brute-force search: every landmark mean on a fine
polar grid around the sensor whose d^2 (computed here from scratch, not with lmlib)
passes the gate must lie inside the disc.  The index is checked against a
brute-force disc query after random inserts and moves.
"""

import math

import numpy as np
import pytest
from _helpers import random_spd

from lmlib import LESSON_R
from lmlib.spatial_index import SAFETY, GridIndex, _phi_max, gate_radius, max_eigenvalue


def d2_from_scratch(pose, z, means, Sigma, R):
    """d^2 of one measurement against many means sharing one covariance, straight from the definitions."""
    d = means - pose[:2]
    q = np.einsum("ni,ni->n", d, d)
    rhat = np.sqrt(q)
    beta = np.angle(np.exp(1j * (z[1] - (np.arctan2(d[:, 1], d[:, 0]) - pose[2]))))
    y = np.column_stack([z[0] - rhat, beta])
    H = np.zeros((len(means), 2, 2))
    H[:, 0, :] = d / rhat[:, None]
    H[:, 1, 0], H[:, 1, 1] = -d[:, 1] / q, d[:, 0] / q
    S = H @ Sigma @ np.swapaxes(H, 1, 2) + R
    return np.einsum("ni,ni->n", y, np.linalg.solve(S, y[..., None])[..., 0])


def polar_grid(pose, r_max, n_r=250, n_b=480):
    """Means on a polar grid about the sensor, ranges (0, r_max], bearings all round."""
    rr, bb = np.meshgrid(np.linspace(r_max / n_r, r_max, n_r),
                         np.linspace(-np.pi, np.pi, n_b, endpoint=False))
    ang = pose[2] + bb.ravel()
    return pose[:2] + rr.ravel()[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])


CASES = [  # (range r, Sigma, R, gate), Sigma scaled so that lambda_max is the bound used
    (8.0, 1.5**2 * np.eye(2), LESSON_R, 9.21),            # a fresh landmark of the lesson
    (1.0, 1.5**2 * np.eye(2), LESSON_R, 9.21),            # close: the disc reaches the sensor
    (0.3, 1.5**2 * np.eye(2), LESSON_R, 9.21),
    (6.0, np.diag([0.02, 0.3]), LESSON_R, 9.21),           # anisotropic, after updates
    (4.0, np.array([[0.4, 0.3], [0.3, 0.5]]), np.diag([0.05, 0.01]), 16.0),
    (3.0, 0.5 * np.eye(2), np.diag([0.1, 1.5]), 9.21),     # huge bearing noise: G R_bb >= 4
    (5.0, 0.2 * np.eye(2), np.array([[0.04, 0.01], [0.01, 0.004]]), 9.21),  # correlated R
]


@pytest.mark.parametrize("r, Sigma, R, gate", CASES)
@pytest.mark.parametrize("phi", [0.0, 1.2, -3.1, 3.1])
def test_every_mean_that_passes_the_gate_is_inside_the_disc(r, Sigma, R, gate, phi):
    pose = np.array([2.0, -1.0, 2.9])  # heading near pi: bearings wrap around +-pi
    z = np.array([r, phi])
    lam = float(np.linalg.eigvalsh(Sigma).max())
    rho = gate_radius(r, lam, gate, R)
    centre = pose[:2] + r * np.array([np.cos(pose[2] + phi), np.sin(pose[2] + phi)])
    means = polar_grid(pose, r + rho + 1.0)
    passing = d2_from_scratch(pose, z, means, Sigma, R) <= gate
    assert passing.sum() > 50  # the grid resolves the gate region
    dist = np.linalg.norm(means[passing] - centre, axis=1)
    assert dist.max() <= rho
    # not vacuous: the disc is at most about twice as wide as the region it must hold
    assert dist.max() >= 0.5 * rho


def test_radius_formula_on_a_hand_computed_case():
    # lambda = 2.25, R = diag(0.0225, 0.0012), G = 9.21, r = 8:
    # a = sqrt(9.21 * 2.2725) = 4.5749; t0 = 3.4251 lies right of t* = sqrt(9.21*2.25/(4-0.011052)),
    # so max phi = f(t0) = 9.21 (2.25 / t0 + 0.0012 t0) = 6.0880 and rho^2 = a^2 + 8 f(t0).
    G, lam, Rrr, Rbb, r = 9.21, 2.25, 0.0225, 0.0012, 8.0
    a = math.sqrt(G * (lam + Rrr))
    t0 = r - a
    assert t0 > math.sqrt(G * lam / (4 - G * Rbb))
    expected = math.sqrt(a * a + r * G * (lam / t0 + Rbb * t0))
    got = gate_radius(r, lam, G, np.diag([Rrr, Rbb]))
    assert got == pytest.approx(expected, rel=1e-5)  # SAFETY inflates by ~1e-6
    assert got >= expected


@pytest.mark.parametrize("seed", range(40))
def test_phi_max_closed_form_matches_a_dense_search(seed):
    rng = np.random.default_rng(seed)
    G = rng.uniform(1.0, 30.0)
    lam = 10 ** rng.uniform(-3, 1)
    Rbb = 10 ** rng.uniform(-5, 0)
    t0 = max(0.0, rng.uniform(-2.0, 6.0))
    t1 = t0 + 10 ** rng.uniform(-2, 1.5)
    t = np.linspace(max(t0, 1e-12), t1, 200001)
    phi = np.minimum(4 * t, G * (lam / t + Rbb * t))
    closed = _phi_max(t0, t1, lam, G, Rbb)
    assert closed >= phi.max() * (1 - 1e-12)
    assert closed <= phi.max() * (1 + 1e-4)


def test_max_eigenvalue_closed_form(rng):
    for _ in range(200):
        S = random_spd(rng, scale=10 ** rng.uniform(-4, 2), cond=1e4)
        assert max_eigenvalue(S) == pytest.approx(np.linalg.eigvalsh(S).max(), rel=1e-12)


def test_safety_is_small():
    assert 0 < SAFETY <= 1e-5


@pytest.mark.parametrize("bad, match", [
    (dict(r=0.0), "r must be a finite number > 0"),
    (dict(lam=-1.0), "lam must be a finite number > 0"),
    (dict(gate=float("nan")), "gate must be a finite number > 0"),
    (dict(R=np.eye(3)), r"R must have shape \(2, 2\)"),
    (dict(R=np.diag([1.0, -1.0])), "R must be positive-definite"),
])
def test_gate_radius_rejects_bad_input(bad, match):
    args = dict(r=5.0, lam=1.0, gate=9.21, R=LESSON_R) | bad
    with pytest.raises(ValueError, match=match):
        gate_radius(**args)


# --- the index ---------------------------------------------------------------------------

def brute(points, centre, radius):
    d = points - centre
    return np.nonzero(np.einsum("ni,ni->n", d, d) <= radius * radius)[0]


@pytest.mark.parametrize("cell", [0.5, 3.0, 50.0])
def test_queries_match_brute_force_after_inserts_and_moves(cell):
    rng = np.random.default_rng(7)
    index = GridIndex(cell)
    pts = []
    for step in range(3000):
        if not pts or rng.random() < 0.4:
            p = rng.uniform(-40, 40, 2)
            if step % 97 == 0:  # exactly on cell borders, including negative ones
                p = np.round(p / cell) * cell
            assert index.insert(p) == len(pts)
            pts.append(p)
        else:
            i = int(rng.integers(len(pts)))
            p = pts[i] + rng.normal(0, cell, 2)  # small moves and cell changes
            index.move(i, p)
            pts[i] = p
        if step % 10 == 0:
            c, rad = rng.uniform(-45, 45, 2), rng.choice([0.0, 0.7, 4.0, 30.0, 200.0])
            got = index.query_disc(c, rad)
            np.testing.assert_array_equal(got, brute(np.array(pts), c, rad))
            assert got.dtype == np.int64
            cells = index._query_cells(float(c[0]), float(c[1]), float(rad))  # the mapper's
            assert np.all(np.diff(cells) > 0) and set(got) <= set(cells.tolist())
    np.testing.assert_array_equal(index.points, np.array(pts))
    assert len(index) == len(pts)


def test_query_on_an_empty_index_and_a_point_on_the_circle():
    index = GridIndex(1.0)
    assert index.query_disc([0.0, 0.0], 5.0).tolist() == []
    index.insert([3.0, 4.0])
    assert index.query_disc([0.0, 0.0], 5.0).tolist() == [0]  # closed disc
    assert index.query_disc([0.0, 0.0], 4.999).tolist() == []


def test_index_rejects_bad_input():
    with pytest.raises(ValueError, match="cell_size must be a finite number > 0"):
        GridIndex(0.0)
    index = GridIndex(1.0)
    with pytest.raises(ValueError, match=r"point must have shape \(2,\)"):
        index.insert([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="point must contain only finite numbers"):
        index.insert([1.0, float("inf")])
    index.insert([0.0, 0.0])
    with pytest.raises(ValueError, match="i must be the id of a stored point"):
        index.move(1, [0.0, 0.0])
    with pytest.raises(ValueError, match="radius must be a finite number >= 0"):
        index.query_disc([0.0, 0.0], -1.0)
    with pytest.raises(ValueError, match="radius must be a number >= 0"):
        index.query_disc([0.0, 0.0], "3")
