"""Every formula copy in the compiled kernel agrees with its one home, on many inputs.

numba cannot call the numpy homes, so :mod:`lmlib._compiled` holds scalar copies;
this table lists each copy with its home and checks them on random inputs (bit for
bit wherever both use the same C library calls).  The homes themselves are checked
against independent routes (sympy, finite differences, Cholesky) in the tests of
their modules; the last tests here check the two private homes the mappers added.
"""

import math

import numpy as np
import pytest
from _helpers import random_spd

import lmlib._compiled as C
from lmlib import spatial_index
from lmlib.angles import _wrap, wrap_angle
from lmlib.association import _innovation_terms, innovations
from lmlib.ekf import _update_floats, ekf_update
from lmlib.gating import _d2_2x2, mahalanobis2
from lmlib.jacobians import _H, landmark_jacobian
from lmlib.mapper import _d2_kernel
from lmlib.sensor import _inverse, inverse_range_bearing

RNG = np.random.default_rng(2024)
N = 3000


def _angles():
    a = RNG.uniform(-30, 30, N)
    a[:8] = [np.pi, -np.pi, 0.0, -1e-17, 1e-17, 3 * np.pi, -3 * np.pi, np.nextafter(np.pi, 0)]
    return a


def case_wrap():
    a = _angles()
    return [(C.wrap(x), _wrap(float(x))) for x in a] + [
        (C.wrap(x), float(wrap_angle(x))) for x in a[:200]]


def case_inverse():
    out = []
    for _ in range(N):
        x, y, th = RNG.uniform(-50, 50), RNG.uniform(-50, 50), RNG.uniform(-4, 4)
        r, phi = RNG.uniform(0.01, 30), RNG.uniform(-4, 4)
        out.append((C.inverse_model(x, y, th, r, phi), _inverse(x, y, th, r, phi)))
        if len(out) < 200:
            out.append((C.inverse_model(x, y, th, r, phi),
                        tuple(inverse_range_bearing([x, y, th], [r, phi]))))
    return out


def case_jacobian():
    out = []
    for _ in range(N):
        dx, dy = RNG.normal(0, 10, 2)
        out.append((C.landmark_jacobian(dx, dy), _H(float(dx), float(dy))))
        if len(out) < 200:
            out.append((C.landmark_jacobian(dx, dy),
                        tuple(landmark_jacobian([0, 0, 0], [dx, dy]).ravel())))
    return out


def case_d2_2x2():
    out = []
    for _ in range(N):
        S = random_spd(RNG, scale=10 ** RNG.uniform(-3, 1), cond=100)
        y = RNG.normal(0, 1, 2)
        args = (float(y[0]), float(y[1]), float(S[0, 0]), float(S[0, 1]), float(S[1, 1]))
        out.append((C.d2_2x2(*args), _d2_2x2(*args)))
    return out


def case_ekf_step():
    out = []
    for _ in range(N):
        pose = np.array([*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi)])
        mu = pose[:2] + RNG.uniform(-9, 9, 2)
        Sigma = random_spd(RNG, scale=10 ** RNG.uniform(-3, 0.5), cond=50)
        Sigma = 0.5 * (Sigma + Sigma.T)
        R = random_spd(RNG, scale=0.01, cond=20)
        z = np.array([RNG.uniform(0.5, 9), RNG.uniform(-np.pi, np.pi)])
        got = C.ekf_step(mu[0], mu[1], Sigma[0, 0], Sigma[0, 1], Sigma[1, 1], *pose, *z,
                         R[0, 0], 0.5 * (R[0, 1] + R[1, 0]), R[1, 1])
        m, S = _update_floats(mu, Sigma, pose, z, R)
        out.append((got, (m[0], m[1], S[0, 0], S[0, 1], S[1, 1])))
    return out


def case_max_eigenvalue():
    out = []
    for _ in range(N):
        S = random_spd(RNG, scale=10 ** RNG.uniform(-4, 1), cond=1000)
        out.append(((C.max_eigenvalue(S[0, 0], S[0, 1], S[1, 1]),),
                    (spatial_index.max_eigenvalue(S),)))
    return out


def case_max_eigenvalue_fast():
    # the map loop's bound: sqrt(h^2 + b^2) for the hypot, a few ulps from the home,
    # far inside the radius's SAFETY of 1e-6; huge entries take the hypot
    out = []
    for k in range(N):
        S = random_spd(RNG, scale=10 ** RNG.uniform(-4, 1), cond=10 ** RNG.uniform(0, 6))
        if k < 20:
            S = S * 1e160  # the squares overflow
        out.append(((C.max_eigenvalue_fast(S[0, 0], S[0, 1], S[1, 1]),),
                    (spatial_index.max_eigenvalue(S),)))
    return out


def case_inverse_all():
    # every g(x, z) of the run's one pass is inverse_model's, bit for bit
    P = RNG.uniform(-50, 50, (40, 3))
    pose_of = RNG.integers(0, 40, N)
    Z = np.column_stack([RNG.uniform(0.01, 30, N), RNG.uniform(-4, 4, N)])
    G = np.empty((N, 2))
    C.inverse_all(P, Z, pose_of, G)
    return [((G[k],), _inverse(*P[pose_of[k]], *Z[k])) for k in range(N)]


def case_radii_all():
    # both radii of the run's one pass are gate_radius's home values, bit for bit, for
    # one R (the constant case, its terms hoisted) and for one R per measurement
    Z = np.column_stack([RNG.uniform(0.05, 50, N), RNG.uniform(-4, 4, N)])
    R00, R11 = 10 ** RNG.uniform(-5, 0, N), 10 ** RNG.uniform(-6, 0, N)
    lam_w, lam_s, gate = 2.25, 0.01, 9.21
    out = []
    for r_step in (0, 1):
        G = np.empty((N, 4))
        C.radii_all(Z, R00, R11, r_step, lam_w, lam_s, gate, G)
        for k in range(N):
            kr = k * r_step
            out.append(((G[k, 2], G[k, 3]),
                        (spatial_index._gate_radius(Z[k, 0], lam_w, gate, R00[kr], R11[kr]),
                         spatial_index._gate_radius(Z[k, 0], lam_s, gate, R00[kr], R11[kr]))))
    return out


def case_gate_radius():
    out = []
    for _ in range(N):
        r, lam = RNG.uniform(0.05, 50), 10 ** RNG.uniform(-5, 1)
        gate, R_rr, R_bb = RNG.uniform(0.5, 60), 10 ** RNG.uniform(-5, 0), 10 ** RNG.uniform(-6, 0)
        out.append(((C.gate_radius(r, lam, gate, R_rr, R_bb),),
                    (spatial_index._gate_radius(r, lam, gate, R_rr, R_bb),)))
    return out


# copy, home, how close: 0 = bit for bit; otherwise a relative tolerance
TABLE = [
    ("wrap", case_wrap, 0),
    ("inverse_model", case_inverse, 0),
    ("landmark_jacobian", case_jacobian, 0),
    ("d2_2x2", case_d2_2x2, 0),
    ("ekf_step", case_ekf_step, 0),
    ("gate_radius", case_gate_radius, 0),
    # math.hypot (CPython's own) and the C library's hypot may differ in the last bit;
    # the eigenvalue feeds only the radius, which carries a relative SAFETY of 1e-6
    ("max_eigenvalue", case_max_eigenvalue, 4e-16),
    ("max_eigenvalue_fast", case_max_eigenvalue_fast, 1e-15),
    ("inverse_all", case_inverse_all, 0),
    ("radii_all", case_radii_all, 0),
]


@pytest.mark.parametrize("name, make, rtol", TABLE, ids=[t[0] for t in TABLE])
def test_every_compiled_copy_agrees_with_its_home(name, make, rtol):
    pairs = make()
    assert len(pairs) >= N
    got = np.array([np.ravel(g) for g, _ in pairs], dtype=float)
    want = np.array([np.ravel(w) for _, w in pairs], dtype=float)
    if rtol == 0:
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_allclose(got, want, rtol=rtol, atol=0)


def test_the_compiled_d2_is_the_mappers_d2_up_to_atan2():
    # the one documented difference: atan2 (C library) against np.arctan2, which differ in
    # the last bit on some inputs; where the two agree, the d^2 agree bit for bit
    n_same = n_equal = 0
    for _ in range(300):
        pose = np.array([*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi)])
        means = pose[:2] + RNG.uniform(-10, 10, (20, 2))
        means[0] = pose[:2]
        covs = np.array([random_spd(RNG, scale=10 ** RNG.uniform(-3, 0.5), cond=50)
                         for _ in range(20)])
        covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
        R = random_spd(RNG, scale=0.01, cond=20)
        z = np.array([RNG.uniform(0.5, 9), RNG.uniform(-np.pi, np.pi)])
        want = _d2_kernel(pose, z, means, covs, R)
        R01 = 0.5 * (R[0, 1] + R[1, 0])
        got = np.array([C.d2(*pose, *z, *m, c[0, 0], c[0, 1], c[1, 1], R[0, 0], R01, R[1, 1])
                        for m, c in zip(means, covs)])
        assert np.isinf(got[0]) and np.isinf(want[0])
        np.testing.assert_allclose(got[1:], want[1:], rtol=1e-12)
        d = means[1:] - pose[:2]
        same = np.arctan2(d[:, 1], d[:, 0]) == np.array([math.atan2(b, a) for a, b in d])
        n_same += int(same.sum())
        n_equal += int(np.sum(got[1:][same] == want[1:][same]))
    assert n_same > 0.5 * 300 * 19 and n_equal == n_same


def test_the_safety_margin_is_the_same():
    assert C._SAFETY == spatial_index.SAFETY
    from lmlib import mapper
    assert C._Q_MIN == mapper._Q_MIN == mapper.MIN_RANGE**2
    from lmlib import ekf
    assert C._WIDE_PRIOR == ekf.WIDE_PRIOR


def test_math_cos_and_np_cos_agree_bit_for_bit():
    # the inverse model's home takes math.cos for floats and np.cos for arrays
    a = RNG.uniform(-40, 40, 20000)
    np.testing.assert_array_equal(np.cos(a), [math.cos(x) for x in a])
    np.testing.assert_array_equal(np.sin(a), [math.sin(x) for x in a])


def test_the_closed_form_d2_agrees_with_cholesky():
    for _ in range(500):
        S = random_spd(RNG, scale=10 ** RNG.uniform(-3, 1), cond=100)
        S = 0.5 * (S + S.T)
        y = RNG.normal(0, 1, 2)
        assert _d2_2x2(y[0], y[1], S[0, 0], S[0, 1], S[1, 1]) == pytest.approx(
            mahalanobis2(y, S), rel=1e-10)


def test_the_float_update_agrees_with_ekf_update():
    for _ in range(500):
        pose = np.array([*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi)])
        mu = pose[:2] + RNG.uniform(-9, 9, 2)
        Sigma = random_spd(RNG, scale=10 ** RNG.uniform(-3, 0.5), cond=50)
        Sigma = 0.5 * (Sigma + Sigma.T)
        R = np.diag([0.15**2, np.deg2rad(2.0) ** 2])
        z = np.array([RNG.uniform(0.5, 9), RNG.uniform(-np.pi, np.pi)])
        m1, S1 = _update_floats(mu, Sigma, pose, z, R)
        m2, S2, _, _ = ekf_update(mu, Sigma, pose, z, R)
        np.testing.assert_allclose(m1, m2, rtol=0, atol=1e-9 * (1 + np.abs(m2).max()))
        np.testing.assert_allclose(S1, S2, rtol=1e-7, atol=1e-12)


def test_innovations_terms_are_H_sigma_H_transpose():
    # an independent route to S: the matrix product with the public Jacobian
    for _ in range(100):
        pose = np.array([*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi)])
        means = pose[:2] + RNG.uniform(-10, 10, (5, 2))
        covs = np.array([random_spd(RNG, scale=1.0, cond=30) for _ in range(5)])
        covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
        R = random_spd(RNG, scale=0.01, cond=20)
        R = 0.5 * (R + R.T)
        z = np.array([RNG.uniform(0.5, 9), RNG.uniform(-np.pi, np.pi)])
        y, S, d2 = innovations(pose, z, means, covs, R)
        for i in range(5):
            H = landmark_jacobian(pose, means[i])
            np.testing.assert_allclose(S[i], H @ covs[i] @ H.T + R, rtol=1e-12, atol=1e-15)
            assert d2[i] == pytest.approx(mahalanobis2(y[i], S[i]), rel=1e-9)
        terms = _innovation_terms(pose, z, means, covs, R)
        np.testing.assert_array_equal(_d2_2x2(*terms[:5]), d2)


def test_the_range_pre_test_never_rejects_what_the_full_d2_accepts():
    # d2_within returns d2's value bit for bit, or inf only where d2 is above the gate.
    # Half the cases put y_b at the minimiser S_rb y_r / S_rr (d^2 = y_r^2 / S_rr, the
    # pre-test's own bound) with y_r^2 / S_rr within 1e-8 of the gate on either side.
    rejected = kept_at_edge = 0
    for k in range(4000):
        pose = np.array([*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi)])
        mu = pose[:2] + RNG.uniform(-8, 8, 2)
        Sig = random_spd(RNG, scale=10 ** RNG.uniform(-4, 0.5), cond=10 ** RNG.uniform(0, 4))
        Sig = 0.5 * (Sig + Sig.T)
        R = random_spd(RNG, scale=10 ** RNG.uniform(-4, -1), cond=10)
        R01 = 0.5 * (R[0, 1] + R[1, 0])
        gate = RNG.uniform(1.0, 40.0)
        H = landmark_jacobian(pose, mu)
        S = H @ Sig @ H.T + R
        d = mu - pose[:2]
        if k % 2:
            t = gate * (1 + RNG.choice([-1e-8, 1e-8, -1e-12, 1e-12, 0.0]))
            y_r = RNG.choice([-1, 1]) * math.sqrt(t * S[0, 0])
            y_b = S[0, 1] / S[0, 0] * y_r
        else:
            y_r, y_b = RNG.normal(0, 3, 2) * np.sqrt(np.diag(S))
        z = np.array([math.hypot(*d) + y_r, math.atan2(d[1], d[0]) - pose[2] + y_b])
        args = (*pose, *z, *mu, Sig[0, 0], Sig[0, 1], Sig[1, 1], R[0, 0], R01, R[1, 1])
        full = C.d2(*args)
        pre, yb = C.d2_within(*args, gate)
        if math.isinf(pre):
            rejected += 1
            assert full > gate, (k, full, gate)
        else:
            assert pre == full
            assert yb == C.wrap(z[1] - math.atan2(d[1], d[0]) + pose[2])
            kept_at_edge += k % 2 and full > gate
    assert rejected > 200 and kept_at_edge > 100  # it rejects, and keeps a margin


def test_the_update_given_the_bearing_innovation_is_the_update():
    for _ in range(500):
        pose = np.array([*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi)])
        mu = pose[:2] + RNG.uniform(-8, 8, 2)
        Sig = random_spd(RNG, scale=10 ** RNG.uniform(-3, 0.5), cond=100)
        R = random_spd(RNG, scale=0.01, cond=10)
        z = np.array([RNG.uniform(0.5, 9), RNG.uniform(-np.pi, np.pi)])
        R01 = 0.5 * (R[0, 1] + R[1, 0])
        args = (*mu, Sig[0, 0], Sig[0, 1], Sig[1, 1])
        _, yb = C.d2_within(*pose, *z, *args, R[0, 0], R01, R[1, 1], np.inf)
        assert (C.ekf_step_given(*args, *pose[:2], z[0], yb, R[0, 0], R01, R[1, 1])
                == C.ekf_step(*args, *pose, *z, R[0, 0], R01, R[1, 1]))
