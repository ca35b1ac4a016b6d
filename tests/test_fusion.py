import numpy as np
import pytest
from _helpers import random_spd

from lmlib import chi2_gate, difference_d2, fuse_gaussians


def test_fusion_equals_information_form(rng):
    for _ in range(100):
        a, b = rng.standard_normal(2), rng.standard_normal(2)
        Pa, Pb = random_spd(rng, cond=100), random_spd(rng, cond=100)
        info = np.linalg.inv(Pa) + np.linalg.inv(Pb)
        cov = np.linalg.inv(info)
        mean = cov @ (np.linalg.inv(Pa) @ a + np.linalg.inv(Pb) @ b)
        mu, Sigma = fuse_gaussians(a, Pa, b, Pb)
        np.testing.assert_allclose(mu, mean, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(Sigma, cov, rtol=1e-8, atol=1e-12)
        np.testing.assert_array_equal(Sigma, Sigma.T)


def test_fusion_is_symmetric_in_its_arguments(rng):
    a, b = rng.standard_normal(2), rng.standard_normal(2)
    Pa, Pb = random_spd(rng), random_spd(rng)
    for x, y in zip(fuse_gaussians(a, Pa, b, Pb), fuse_gaussians(b, Pb, a, Pa)):
        np.testing.assert_allclose(x, y, atol=1e-12)


def test_difference_d2_is_chi_square_for_one_landmark(rng):
    # Two independent noisy estimates of the same point: d^2 ~ chi-square(2).
    Pa, Pb = random_spd(rng, scale=0.1), random_spd(rng, scale=0.3)
    d2 = np.array([difference_d2(rng.multivariate_normal([1, 2], Pa), Pa,
                                 rng.multivariate_normal([1, 2], Pb), Pb) for _ in range(20_000)])
    assert np.mean(d2 <= chi2_gate(0.95)) == pytest.approx(0.95, abs=0.006)


def test_bad_input():
    with pytest.raises(ValueError, match="Sigma_b"):
        fuse_gaussians([0, 0], np.eye(2), [1, 1], [[1, 0], [0, -1]])
    with pytest.raises(ValueError, match="mu_a"):
        difference_d2([0, np.nan], np.eye(2), [1, 1], np.eye(2))
