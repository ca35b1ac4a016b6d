"""Tests of lmlib.calibration: calibration recovers known noise (bias, sigma, range bins,
tails, correlation) and shrugs off outliers; the consistency bands against Monte Carlo;
the report passes a consistent filter and fails an overconfident one."""

import numpy as np
import pytest

import lmlib
from lmlib.calibration import (
    association_floor,
    calibrate_noise,
    consistency_report,
    mean_band,
    median_band,
)
from lmlib.realistic import make_realistic_world

WHITE = np.diag([0.1**2, 0.01**2])


@pytest.fixture(scope="module")
def white():
    # Gaussian, white, constant noise: the lesson's model holds
    return make_realistic_world(1, n_scans=3000, noise=WHITE, rho=(0.0, 0.0),
                                tail_probability=0.0, n_walkers=0, clusters=(1,) * 10)


def shifted(world, bias):
    """The world's scans with ``bias`` added to every detection (range m, bearing rad)."""
    return [z + np.asarray(bias) if len(z) else z for z in world.measurements]


def test_recovers_sigma_and_no_bias_on_white_gaussian_noise(white):
    cal = calibrate_noise(white.poses, white.measurements, white.landmarks, white.ids)
    np.testing.assert_allclose(cal.sigma, [0.1, 0.01], rtol=0.04)
    assert abs(cal.bias[0]) < 0.005 and abs(cal.bias[1]) < 0.0005
    np.testing.assert_allclose(cal.noise.sigma_r, 0.1, rtol=0.1)
    assert np.all(cal.tail_fraction < 0.006)                 # 0.27 % expected
    np.testing.assert_allclose(cal.variance_ratio, 1.0, atol=0.1)
    np.testing.assert_allclose(cal.rho, 0.0, atol=0.05)
    np.testing.assert_allclose(cal.R, np.diag(cal.sigma**2))


def test_reports_a_bias_without_absorbing_it_into_sigma(white):
    cal = calibrate_noise(white.poses, shifted(white, [0.05, 0.004]), white.landmarks, white.ids)
    assert abs(cal.bias[0] - 0.05) < 0.005 and abs(cal.bias[1] - 0.004) < 0.0005
    np.testing.assert_allclose(cal.sigma, [0.1, 0.01], rtol=0.04)


def test_is_robust_to_five_percent_of_gross_outliers(white):
    rng = np.random.default_rng(0)
    scans = [z.copy() for z in white.measurements]
    for z in scans:
        bad = rng.random(len(z)) < 0.05
        z[bad, 0] += 1.5   # 15 sigma off
    cal = calibrate_noise(white.poses, scans, white.landmarks, white.ids)
    np.testing.assert_allclose(cal.sigma[0], 0.1, rtol=0.08)   # the std would be ~0.35 m
    assert 0.04 < cal.tail_fraction[0] < 0.07


def test_range_bins_recover_the_range_dependence():
    w = make_realistic_world(2, n_scans=4000, rho=(0.0, 0.0), tail_probability=0.0)
    cal = calibrate_noise(w.poses, w.measurements, w.landmarks, w.ids, n_bins=6)
    # each bin's robust sigma against the simulator's noise model at the bin's median range
    expected = w.noise.sigmas(cal.bin_ranges)[0]
    np.testing.assert_allclose(cal.bin_sigma[:, 0], expected, rtol=0.15)
    assert cal.noise.sigma_r[0] < 0.1 and cal.noise.sigma_r[-1] > 0.16


def test_measures_the_tails_and_correlation_of_the_realistic_camera():
    w = make_realistic_world(3, n_scans=3000)
    cal = calibrate_noise(w.poses, w.measurements, w.landmarks, w.ids)
    assert np.all((cal.tail_fraction > 0.025) & (cal.tail_fraction < 0.1))
    assert 0.85 < cal.rho[0] < 0.98 and 0.55 < cal.rho[1] < 0.85
    assert np.all(cal.variance_ratio > 1.5)   # heavy tails: variance well above robust sigma^2
    np.testing.assert_allclose(cal.variance_noise.sigma_r,
                               cal.noise.sigma_r * np.sqrt(cal.variance_ratio[0]))


def test_without_ids_the_nearest_landmark_labels_the_detections(white):
    a = calibrate_noise(white.poses, white.measurements, white.landmarks, white.ids)
    b = calibrate_noise(white.poses, white.measurements, white.landmarks)
    # lone landmarks 2 m apart or more: the nearest landmark is (almost always) the right one
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=0.03)


def test_bands_match_monte_carlo():
    rng = np.random.default_rng(4)
    for n in (5, 15, 40):
        x = rng.chisquare(2, size=(40_000, n))
        for stat, band in ((x.mean(axis=1), mean_band(n)), (np.median(x, axis=1), median_band(n))):
            inside = np.mean((stat >= band[0]) & (stat <= band[1]))
            assert inside == pytest.approx(0.95, abs=0.012), (n, band, inside)


def test_the_report_passes_a_consistent_filter_and_fails_an_overconfident_one(white):
    ok = consistency_report(white.poses, white.measurements, white.landmarks, white.ids, WHITE)
    assert ok.nis_mean.inside and ok.nees_median.inside and ok.consistent
    assert ok.nis_gate_failures.value == pytest.approx(0.01, abs=0.004)
    assert len(ok.nis) == sum(int(np.sum(i >= 0)) for i in white.ids) - len(ok.nees)
    bad = consistency_report(white.poses, white.measurements, white.landmarks, white.ids,
                             WHITE / 4)   # sigmas halved
    assert not bad.nis_mean.inside and bad.nis_mean.value > bad.nis_mean.high
    assert not bad.consistent


def test_the_true_association_is_inconsistent_on_the_realistic_camera():
    # the finding: even with the true association, NIS and NEES fail their bands
    w = make_realistic_world(5, n_scans=2500)
    cal = calibrate_noise(w.poses, w.measurements, w.landmarks, w.ids)
    rep = consistency_report(w.poses, w.measurements, w.landmarks, w.ids, cal.noise)
    assert rep.nis_mean.value > rep.nis_mean.high
    assert rep.nis_gate_failures.value > 0.05      # real data: 10 to 15 % fail the 9.21 gate
    assert rep.nees_median.value > rep.nees_median.high


def test_estimates_of_a_mapper_can_be_tested(white):
    m = lmlib.map_landmarks_robust(white.poses, white.measurements, WHITE, lmlib.sensor_options(
        WHITE, white.fov, white.max_range))
    from lmlib.calibration import map_nees

    nees = map_nees(m, white)
    nearest = white.landmarks[np.argmin(np.hypot(*(white.landmarks - m.means[0]).T))]
    rep = consistency_report(white.poses, white.measurements, white.landmarks, white.ids, WHITE,
                             means=m.means[:1], covs=m.covs[:1], truth=nearest[None])
    assert len(nees) == 10 and len(rep.nees) == 1
    # the one estimate's NEES, by hand
    e = m.means[0] - nearest
    assert rep.nees[0] == pytest.approx(e @ np.linalg.solve(m.covs[0], e), rel=1e-10)


def test_association_floor_counts_nearest_neighbour_mistakes():
    pose = np.zeros((1, 3))
    landmarks = np.array([[3.0, 0.0], [3.0, 0.1], [0.0, 5.0]])
    # a detection of landmark 1 that lies nearer landmark 0, and a clean one of landmark 2
    z = np.array([[3.0, 0.0], [5.0, np.pi / 2]])
    assert association_floor(pose, [z], landmarks, [np.array([1, 2])], WHITE) == 0.5
    assert association_floor(pose, [z], landmarks, [np.array([0, 2])], WHITE) == 0.0


def test_bad_input_is_named(white):
    with pytest.raises(ValueError, match="ids"):
        calibrate_noise(white.poses, white.measurements, white.landmarks, white.ids[:-1])
    with pytest.raises(ValueError, match="landmarks"):
        calibrate_noise(white.poses, white.measurements, np.zeros((0, 2)), white.ids)
    with pytest.raises(ValueError, match="bin_edges"):
        calibrate_noise(white.poses, white.measurements, white.landmarks, white.ids,
                        bin_edges=[3.0, 1.0])
    with pytest.raises(ValueError, match="min_per_bin"):
        calibrate_noise(white.poses[:2], white.measurements[:2], white.landmarks, white.ids[:2],
                        min_per_bin=1000)
    with pytest.raises(TypeError, match="ids"):
        calibrate_noise(white.poses, white.measurements, white.landmarks, "abc")


def test_lag_one_pairs_only_consecutive_scans_of_one_landmark():
    from lmlib.calibration import _lag_one

    # landmark 0 seen in pairs of consecutive scans, the two of a pair equal; across the
    # gaps the values jump.  Only the pairs count: correlation exactly 1.
    scans = np.array([0, 1, 5, 6, 10, 11, 15, 16])
    u = np.array([1.0, 1.0, -1.0, -1.0, 2.0, 2.0, -2.0, -2.0])
    u = np.column_stack([u, -u])
    np.testing.assert_allclose(_lag_one(u, scans, np.zeros(8, np.int64)), [1.0, 1.0])
    # two landmarks are never paired with each other, even in consecutive scans (landmark
    # 1 is first seen in scan 17, right after landmark 0's last sighting, with another value)
    both = _lag_one(np.vstack([u, -u[::-1]]), np.concatenate([scans, scans + 17]),
                    np.repeat([0, 1], 8))
    np.testing.assert_allclose(both, [1.0, 1.0])
