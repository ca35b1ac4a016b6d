import numpy as np
import pytest
from _helpers import random_spd

from lmlib import chi2_gate, mahalanobis2


@pytest.mark.parametrize("confidence, dof, expected", [
    # Two degrees of freedom have the closed form -2 ln(1 - p).
    (0.99, 2, -2 * np.log(0.01)),
    (0.95, 2, -2 * np.log(0.05)),
    (0.5, 2, -2 * np.log(0.5)),
    # Tabulated quantiles (any statistics table).
    (0.95, 1, 3.841458820694124),
    (0.99, 1, 6.634896601021214),
    (0.95, 3, 7.814727903251178),
])
def test_chi2_gate_known_quantiles(confidence, dof, expected):
    assert chi2_gate(confidence, dof) == pytest.approx(expected, rel=1e-10)


def test_chi2_gate_lesson_value():
    assert chi2_gate(0.99) == pytest.approx(9.2103, abs=1e-4)


@pytest.mark.parametrize("confidence", [0.0, 1.0, -0.1, 1.5, np.nan, "0.99", None, True])
def test_chi2_gate_rejects_bad_confidence(confidence):
    with pytest.raises(ValueError, match="confidence"):
        chi2_gate(confidence)


@pytest.mark.parametrize("dof", [0, -1, 2.5, "2"])
def test_chi2_gate_rejects_bad_dof(dof):
    with pytest.raises(ValueError, match="dof"):
        chi2_gate(0.99, dof)


def test_mahalanobis2_equals_explicit_inverse(rng):
    for _ in range(100):
        S = random_spd(rng, cond=1e4)
        y = rng.standard_normal(2)
        assert mahalanobis2(y, S) == pytest.approx(y @ np.linalg.inv(S) @ y, rel=1e-9)


def test_mahalanobis2_of_identity_is_squared_norm():
    assert mahalanobis2([3.0, 4.0], np.eye(2)) == pytest.approx(25.0)


def test_mahalanobis2_batches(rng):
    Y = rng.standard_normal((20, 2))
    S = np.stack([random_spd(rng) for _ in range(20)])
    d2 = mahalanobis2(Y, S)
    assert d2.shape == (20,)
    for k in range(20):
        assert d2[k] == pytest.approx(mahalanobis2(Y[k], S[k]), rel=1e-12)
    shared = mahalanobis2(Y, S[0])
    assert shared[3] == pytest.approx(mahalanobis2(Y[3], S[0]), rel=1e-12)


def test_mahalanobis2_is_chi_square_for_gaussian_innovations(rng):
    S = random_spd(rng, cond=50)
    Y = rng.multivariate_normal(np.zeros(2), S, size=200_000)
    d2 = mahalanobis2(Y, S)
    # chi-square(2): mean 2, P(d2 <= 9.21) = 0.99
    assert d2.mean() == pytest.approx(2.0, abs=0.02)
    assert np.mean(d2 <= chi2_gate(0.99)) == pytest.approx(0.99, abs=0.0015)


@pytest.mark.parametrize("y, S, name", [
    ([1.0, 2.0], [[1.0, 0.0], [0.0, -1.0]], "S"),
    ([1.0, 2.0], [[1.0, 0.3], [0.0, 1.0]], "S"),
    ([1.0, 2.0], np.eye(3), "S"),
    ([1.0, np.nan], np.eye(2), "y"),
    ([[[1.0, 2.0]]], np.eye(2), "y"),
])
def test_mahalanobis2_bad_input(y, S, name):
    with pytest.raises(ValueError, match=name):
        mahalanobis2(y, S)
