"""lmlib.features: scan simulation, segmentation, circle fit and its covariance.

Independent routes: closed-form geometry for the ray casting, noise-free arcs of a known
circle for the fits, and Monte Carlo for the covariances.
"""

import numpy as np
import pytest

from lmlib import features as F
from lmlib.features import CircleFit, LaserScanner, PoleWorld, Scan

NO_WALLS = np.zeros((0, 2, 2))


def arc(centre, radius, a0, a1, n):
    t = np.linspace(a0, a1, n)
    return np.asarray(centre) + radius * np.column_stack([np.cos(t), np.sin(t)])


# ----------------------------------------------------------------------------- ray casting


def test_beam_through_a_pole_centre_stops_at_its_surface():
    world = PoleWorld(np.array([[5.0, 0.0]]), np.array([0.3]), NO_WALLS)
    t = F.true_ranges([0.0, 0.0, 0.0], world, [0.0])
    assert t[0] == pytest.approx(4.7, abs=1e-12)


def test_oblique_beam_meets_the_circle_at_the_law_of_cosines_distance():
    # Pole at distance d, beam at angle a off the centre line: t = d cos a - sqrt(rho^2 - d^2 sin^2 a).
    d, rho, a = 6.0, 0.5, 0.05
    world = PoleWorld(np.array([[d, 0.0]]), np.array([rho]), NO_WALLS)
    t = F.true_ranges([0.0, 0.0, 0.0], world, [a])
    assert t[0] == pytest.approx(d * np.cos(a) - np.sqrt(rho**2 - (d * np.sin(a)) ** 2), abs=1e-12)


def test_pose_heading_rotates_the_beams():
    world = PoleWorld(np.array([[0.0, 4.0]]), np.array([0.2]), NO_WALLS)
    t = F.true_ranges([0.0, 0.0, np.pi / 2], world, [0.0, 0.5])
    assert t[0] == pytest.approx(3.8, abs=1e-12)
    assert np.isinf(t[1])


def test_wall_range_is_the_distance_along_the_beam():
    walls = np.array([[[3.0, -10.0], [3.0, 10.0]]])
    world = PoleWorld(np.zeros((0, 2)), np.zeros(0), walls)
    phi = np.array([0.0, 0.3, -0.6])
    t = F.true_ranges([0.0, 0.0, 0.0], world, phi)
    np.testing.assert_allclose(t, 3.0 / np.cos(phi), rtol=1e-12)


def test_nearest_object_wins_and_a_pole_shadows_the_wall():
    walls = np.array([[[8.0, -10.0], [8.0, 10.0]]])
    world = PoleWorld(np.array([[4.0, 0.0]]), np.array([0.25]), walls)
    t = F.true_ranges([0.0, 0.0, 0.0], world, [0.0, 0.5])
    assert t[0] == pytest.approx(3.75, abs=1e-12)
    assert t[1] == pytest.approx(8.0 / np.cos(0.5), rel=1e-12)


def test_simulated_scan_noise_and_dropouts_have_the_stated_statistics():
    world = PoleWorld(np.zeros((0, 2)), np.zeros(0), np.array([[[4.0, -50.0], [4.0, 50.0]]]))
    sc = LaserScanner(n_beams=1001, fov=np.pi / 2, max_range=20.0, sigma_r=0.05, dropout=0.1)
    rng = np.random.default_rng(3)
    scans = [F.simulate_scan([0.0, 0.0, 0.0], world, sc, rng) for _ in range(20)]
    err = np.concatenate([s.ranges - 4.0 / np.cos(s.bearings) for s in scans])
    lost = np.isnan(err)
    assert lost.mean() == pytest.approx(0.1, abs=0.01)          # 20020 beams: sd 0.002
    assert np.std(err[~lost]) == pytest.approx(0.05, rel=0.03)
    assert abs(np.mean(err[~lost])) < 0.002


def test_beyond_max_range_returns_nothing():
    world = PoleWorld(np.array([[9.0, 0.0]]), np.array([0.3]), NO_WALLS)
    sc = LaserScanner(n_beams=3, fov=0.01, max_range=8.0, sigma_r=0.0, dropout=0.0)
    s = F.simulate_scan([0.0, 0.0, 0.0], world, sc, np.random.default_rng(0))
    assert np.all(np.isnan(s.ranges))


def test_the_same_seed_gives_the_same_scan():
    world = F.make_pole_world(seed=4)
    sc = LaserScanner()
    a = F.simulate_scan([10.0, 10.0, 0.3], world, sc, np.random.default_rng(9))
    b = F.simulate_scan([10.0, 10.0, 0.3], world, sc, np.random.default_rng(9))
    np.testing.assert_array_equal(a.ranges, b.ranges)


def test_simulate_scans_gives_the_scans_of_simulate_scan_bit_for_bit():
    world = F.make_pole_world(seed=4)
    sc = LaserScanner(dropout=0.1)
    for pose, n in [([10.0, 10.0, 0.3], 7), ([2.0, 3.0, -2.0], 1)]:
        rng_a, rng_b = np.random.default_rng(11), np.random.default_rng(11)
        one_by_one = [F.simulate_scan(pose, world, sc, rng_a) for _ in range(n)]
        batch = F.simulate_scans(pose, world, sc, rng_b, n)
        assert len(batch) == n
        for a, b in zip(one_by_one, batch):
            np.testing.assert_array_equal(a.bearings, b.bearings)
            np.testing.assert_array_equal(a.ranges, b.ranges)     # NaN where a is NaN
        assert rng_a.random() == rng_b.random()                   # the same draws consumed
    with pytest.raises(ValueError, match="n_scans"):
        F.simulate_scans([0, 0, 0], world, sc, np.random.default_rng(0), 0)
    with pytest.raises(TypeError, match="rng"):
        F.simulate_scans([0, 0, 0], world, sc, 0, 3)


# ----------------------------------------------------------------------------- segmentation


def _segment_scan_loop(scan, jump, min_points, max_gap):
    # The rule of segment_scan, return by return.
    p = scan.points()
    segments, current = [], []
    for i in np.flatnonzero(~np.isnan(scan.ranges)):
        if current and (i - current[-1] - 1 > max_gap or np.hypot(*(p[i] - p[current[-1]])) > jump):
            if len(current) >= min_points:
                segments.append(np.array(current))
            current = []
        current.append(int(i))
    if len(current) >= min_points:
        segments.append(np.array(current))
    return segments


def test_segment_scan_agrees_with_the_return_by_return_rule():
    world = F.make_pole_world(n_poles=30, seed=6)
    rng = np.random.default_rng(5)
    sc = LaserScanner(dropout=0.2)
    for _ in range(20):
        pose = np.array([rng.uniform(2, 18), rng.uniform(2, 18), rng.uniform(-np.pi, np.pi)])
        scan = F.simulate_scan(pose, world, sc, rng)
        for jump, min_points, max_gap in [(0.2, 3, 2), (0.1, 1, 0), (0.5, 6, 4)]:
            fast = F.segment_scan(scan, jump=jump, min_points=min_points, max_gap=max_gap)
            slow = _segment_scan_loop(scan, jump, min_points, max_gap)
            assert [s.tolist() for s in fast] == [s.tolist() for s in slow]


def test_segments_split_at_jumps_and_at_missing_returns():
    phi = np.linspace(-0.5, 0.5, 11)
    r = np.array([5, 5, 5, 5, 2, 2, 2, np.nan, 2, 2, 2], dtype=float)
    segs = F.segment_scan(Scan(phi, r), jump=0.5, min_points=3, max_gap=0)
    assert [s.tolist() for s in segs] == [[0, 1, 2, 3], [4, 5, 6], [8, 9, 10]]
    # One lost beam inside an object is bridged by default (the points are 0.4 m apart).
    segs = F.segment_scan(Scan(phi, r), jump=0.5, min_points=3)
    assert [s.tolist() for s in segs] == [[0, 1, 2, 3], [4, 5, 6, 8, 9, 10]]
    # ... but not when the points on either side are farther apart than the jump
    # (0.3 m also splits the 5 m returns, 0.5 m apart, into single points, dropped).
    segs = F.segment_scan(Scan(phi, r), jump=0.3, min_points=3)
    assert [s.tolist() for s in segs] == [[4, 5, 6], [8, 9, 10]]


def test_short_segments_are_dropped():
    phi = np.linspace(-0.5, 0.5, 6)
    r = np.array([5, 5, 2, 2, 2, 2], dtype=float)
    assert [s.tolist() for s in F.segment_scan(Scan(phi, r), jump=0.5, min_points=3)] == [[2, 3, 4, 5]]


def test_segmentation_rejects_bad_input():
    with pytest.raises(TypeError, match="scan"):
        F.segment_scan((np.zeros(3), np.ones(3)))
    with pytest.raises(ValueError, match="scan.ranges"):
        F.segment_scan(Scan(np.zeros(3), np.ones(4)))
    with pytest.raises(ValueError, match="jump"):
        F.segment_scan(Scan(np.zeros(3), np.ones(3)), jump=0)


# ----------------------------------------------------------------------------- circle fit


@pytest.mark.parametrize("centre, radius, span", [((4.0, 1.0), 0.2, 2.0), ((-3.0, 7.0), 1.5, 0.6),
                                                    ((0.5, -6.0), 0.08, 3.0)])
def test_noise_free_arcs_give_back_their_circle(centre, radius, span):
    P = arc(centre, radius, 1.0, 1.0 + span, 12)
    c, rho = F.fit_circle_algebraic(P)
    np.testing.assert_allclose(c, centre, atol=1e-9)
    assert rho == pytest.approx(radius, abs=1e-9)
    fit = F.fit_circle(P, sigma_r=0.01)
    np.testing.assert_allclose(fit.centre, centre, atol=1e-10)
    assert fit.radius == pytest.approx(radius, abs=1e-10)
    assert fit.rms < 1e-10


def test_geometric_fit_beats_the_algebraic_fit_on_a_short_noisy_arc():
    # Kasa's fit shrinks the radius of short arcs; the geometric fit does not (on average).
    rng = np.random.default_rng(1)
    true_c, true_r = np.array([5.0, 0.0]), 0.25
    alg, geo = [], []
    for _ in range(300):
        P = arc(true_c, true_r, np.pi - 0.8, np.pi + 0.8, 15) + 0.01 * rng.standard_normal((15, 2))
        alg.append(F.fit_circle_algebraic(P)[1])
        geo.append(F.fit_circle(P).radius)
    assert abs(np.mean(geo) - true_r) < 0.5 * abs(np.mean(alg) - true_r)


@pytest.mark.parametrize("sigma_r", [0.01, None])
def test_fit_circles_agrees_with_fit_circle_segment_by_segment(sigma_r):
    # The vectorised fit against the scalar one, on short noisy arcs of several circles.
    rng = np.random.default_rng(3)
    P = np.array([arc(rng.uniform(2, 7, 2), rng.uniform(0.08, 0.5), a0, a0 + rng.uniform(0.6, 2.5), 9)
                  + 0.01 * rng.standard_normal((9, 2)) for a0 in rng.uniform(-np.pi, np.pi, 60)])
    fits = F.fit_circles(P, sigma_r=sigma_r, origin=(0.3, -0.2))
    assert len(fits) == len(P)
    for p, got in zip(P, fits):
        want = F.fit_circle(p, sigma_r=sigma_r, origin=(0.3, -0.2))
        assert isinstance(got, CircleFit) and got.n_points == want.n_points == 9
        np.testing.assert_allclose(got.centre, want.centre, rtol=0, atol=1e-12)
        assert got.radius == pytest.approx(want.radius, abs=1e-12)
        np.testing.assert_allclose(got.cov, want.cov, rtol=1e-8, atol=1e-9 * np.abs(want.cov).max())
        assert got.rms == pytest.approx(want.rms, rel=1e-6, abs=1e-15)


def test_fit_circles_rejects_what_fit_circle_rejects():
    line = np.column_stack([np.linspace(1, 2, 8), np.linspace(0, 1, 8)])
    with pytest.raises(ValueError, match="collinear"):
        F.fit_circles(np.array([arc((4.0, 0.0), 0.2, 2.5, 3.5, 8), line]), sigma_r=0.01)
    with pytest.raises(ValueError, match="points"):
        F.fit_circles(np.zeros((2, 2, 2)), sigma_r=0.01)
    with pytest.raises(ValueError, match="points"):
        F.fit_circles(arc((4.0, 0.0), 0.2, 2.5, 3.5, 8), sigma_r=0.01)       # one segment, not a stack
    assert F.fit_circles(np.zeros((0, 5, 2)), sigma_r=0.01) == []


def test_fit_covariance_matches_monte_carlo_of_range_noise():
    # A pole seen by a scanner at the origin: noise along each beam only.
    world = PoleWorld(np.array([[4.0, 0.7]]), np.array([0.2]), NO_WALLS)
    sc = LaserScanner(n_beams=721, fov=np.pi, max_range=8.0, sigma_r=0.02, dropout=0.0)
    phi = sc.bearings()
    t = F.true_ranges([0.0, 0.0, 0.0], world, phi)
    hit = np.isfinite(t)
    rng = np.random.default_rng(7)
    betas, preds = [], []
    for _ in range(3000):
        r = t[hit] + sc.sigma_r * rng.standard_normal(hit.sum())
        P = np.column_stack([r * np.cos(phi[hit]), r * np.sin(phi[hit])])
        fit = F.fit_circle(P, sigma_r=sc.sigma_r)
        betas.append([*fit.centre, fit.radius])
        preds.append(fit.cov)
    empirical = np.cov(np.array(betas).T)
    predicted = np.mean(preds, axis=0)
    # 3000 draws: a variance is estimated to about 2.6 %; 12 % leaves room for the
    # first-order (linearisation) error of the prediction on a 24-point arc.
    np.testing.assert_allclose(np.diag(predicted), np.diag(empirical), rtol=0.12)
    corr = empirical[0, 2] / np.sqrt(empirical[0, 0] * empirical[2, 2])
    corr_pred = predicted[0, 2] / np.sqrt(predicted[0, 0] * predicted[2, 2])
    assert corr_pred == pytest.approx(corr, abs=0.05)
    # The centre lies behind the arc: along the line of sight the range and the radius
    # trade off, so c_x (mostly the range) and rho are strongly positively correlated.
    assert corr > 0.5


def test_estimated_noise_fit_covariance_matches_monte_carlo_of_isotropic_noise():
    rng = np.random.default_rng(11)
    betas, preds = [], []
    for _ in range(3000):
        P = arc((1.0, 2.0), 0.5, 0.0, 2.5, 20) + 0.01 * rng.standard_normal((20, 2))
        fit = F.fit_circle(P)
        betas.append([*fit.centre, fit.radius])
        preds.append(fit.cov)
    np.testing.assert_allclose(np.diag(np.mean(preds, axis=0)), np.diag(np.cov(np.array(betas).T)), rtol=0.1)


def test_measurement_covariance_matches_monte_carlo_of_the_centre():
    rng = np.random.default_rng(5)
    zs, Rs = [], []
    for _ in range(3000):
        P = arc((3.0, 3.0), 0.3, np.pi + np.pi / 4 - 1.0, np.pi + np.pi / 4 + 1.0, 18)
        P = P + 0.01 * rng.standard_normal(P.shape)
        z, R = F.fit_measurement(F.fit_circle(P))
        zs.append(z)
        Rs.append(R)
    np.testing.assert_allclose(np.mean(Rs, axis=0), np.cov(np.array(zs).T), rtol=0.12, atol=1e-7)
    assert np.mean(zs, axis=0)[0] == pytest.approx(np.hypot(3, 3), abs=0.005)


def test_fit_rejects_degenerate_and_bad_input():
    with pytest.raises(ValueError, match="collinear"):
        F.fit_circle_algebraic(np.column_stack([np.arange(5.0), 2 * np.arange(5.0)]))
    with pytest.raises(ValueError, match="at least 3"):
        F.fit_circle_algebraic(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="at least 4"):
        F.fit_circle(arc((0, 0), 1, 0, 1, 3))
    with pytest.raises(ValueError, match="points"):
        F.fit_circle(np.zeros((5, 3)))
    with pytest.raises(TypeError, match="sigma_r"):
        F.fit_circle(arc((0, 0), 1, 0, 1, 5), sigma_r="0.1")
    with pytest.raises(TypeError, match="fit"):
        F.fit_measurement((np.zeros(2), 1.0))


def _pole_beams(centre, radius, origin, n_beams=361):
    """Noise-free scan points of one pole from a sensor at origin, and each beam's incidence."""
    world = PoleWorld(np.array([centre]), np.array([radius]), NO_WALLS)
    phi = LaserScanner(n_beams=n_beams).bearings()
    t = F.true_ranges([*origin, 0.0], world, phi)
    hit = np.isfinite(t)
    b = np.column_stack([np.cos(phi[hit]), np.sin(phi[hit])])
    P = np.asarray(origin) + t[hit, None] * b
    normal = (P - centre) / radius                   # outward normal at each hit
    return P, np.arccos(np.clip(-np.sum(b * normal, axis=1), -1.0, 1.0))


@pytest.mark.parametrize("centre, radius", [((4.3, 0.5), 0.2), ((1.3, -1.0), 0.08), ((1.5, 6.0), 0.4)])
def test_fit_pole_gives_back_a_noise_free_pole_and_keeps_the_non_grazing_beams(centre, radius):
    origin = (0.3, -0.2)
    P, incidence = _pole_beams(centre, radius, origin)
    fit = F.fit_pole(P, sigma_r=0.01, origin=origin)
    np.testing.assert_allclose(fit.centre, centre, atol=1e-9)
    assert fit.radius == pytest.approx(radius, abs=1e-9)
    assert fit.rms < 1e-9
    # The kept beams, counted from the hit geometry (outward normals), not from the fit.
    assert fit.n_points == np.sum(incidence < F.MAX_INCIDENCE) < len(P)
    (batch,) = F.fit_poles(P[None], sigma_r=0.01, origin=origin)
    np.testing.assert_array_equal(batch.centre, fit.centre)


def test_fit_pole_covariance_matches_monte_carlo_of_range_noise():
    # A well-sampled pole: 2,000 scans, each centre error against the fit's own covariance.
    world = PoleWorld(np.array([[2.0, 0.3]]), np.array([0.2]), NO_WALLS)
    sc = LaserScanner(sigma_r=0.01, dropout=0.0)
    scans = F.simulate_scans([0.0, 0.0, 0.0], world, sc, np.random.default_rng(17), 2000)
    P = np.array([s.points()[~np.isnan(s.ranges)] for s in scans])
    fits = F.fit_poles(P, sigma_r=sc.sigma_r)
    err = np.array([f.centre for f in fits]) - [2.0, 0.3]
    predicted = np.mean([f.cov[:2, :2] for f in fits], axis=0)
    # 2,000 draws: a variance to about 3 %, so 10 % leaves room for the linearisation.
    np.testing.assert_allclose(np.diag(predicted), np.var(err, axis=0), rtol=0.1)


def test_fit_pole_estimated_noise_has_the_student_t_covariance():
    # Estimated noise: cov = s^2 nu / (nu - 2) (J^T J)^-1, s^2 = sum e^2 / nu over the kept
    # beams' range residuals. Against the fit with sigma_r given (cov = sigma_r^2 (J^T J)^-1):
    # the same centre, and every entry scaled by s^2 nu / (nu - 2) / sigma_r^2.
    world = PoleWorld(np.array([[3.0, 0.0]]), np.array([0.25]), NO_WALLS)
    scan = F.simulate_scan([0.0, 0.0, 0.1], world, LaserScanner(dropout=0.0), np.random.default_rng(2))
    P = scan.points()[~np.isnan(scan.ranges)]
    known = F.fit_pole(P, sigma_r=0.01)
    est = F.fit_pole(P)
    np.testing.assert_allclose(est.centre, known.centre, atol=1e-12)
    nu = est.n_points - 3
    s2 = est.rms**2 * est.n_points / nu
    np.testing.assert_allclose(est.cov, known.cov * s2 * nu / (nu - 2) / 0.01**2, rtol=1e-9)


def test_fit_poles_agrees_with_fit_pole_scan_by_scan():
    # The vectorised fit iterates every segment until the slowest has converged; fit_pole
    # stops each at its own step below 1e-10 m, so they agree to that tolerance.
    world = PoleWorld(np.array([[3.0, -0.4]]), np.array([0.2]), NO_WALLS)
    scans = F.simulate_scans([0.0, 0.0, 0.1], world, LaserScanner(dropout=0.0),
                             np.random.default_rng(21), 40)
    P = np.array([s.points()[~np.isnan(s.ranges)] for s in scans])
    for sigma_r in (0.01, None):
        for p, got in zip(P, F.fit_poles(P, sigma_r=sigma_r)):
            want = F.fit_pole(p, sigma_r=sigma_r)
            assert got.n_points == want.n_points
            np.testing.assert_allclose(got.centre, want.centre, rtol=0, atol=1e-9)
            np.testing.assert_allclose(got.cov, want.cov, rtol=1e-6, atol=0)


def test_fit_pole_rejects_bad_input():
    P, _ = _pole_beams((3.0, 0.0), 0.2, (0.0, 0.0))
    for bad in (0.0, np.pi / 2, -0.1):
        with pytest.raises(ValueError, match="max_incidence"):
            F.fit_pole(P, sigma_r=0.01, max_incidence=bad)
    with pytest.raises(ValueError, match="fewer than 6 beams"):
        F.fit_pole(P[:5])                            # noise estimated from too few beams
    with pytest.raises(TypeError, match="sigma_r"):
        F.fit_pole(P, sigma_r="0.01")
    with pytest.raises(ValueError, match="points"):
        F.fit_pole(np.zeros((5, 3)))
    assert F.fit_poles(np.zeros((0, 6, 2)), sigma_r=0.01) == []


# ----------------------------------------------------------------------------- extraction


def test_is_pole_rejects_walls_and_concave_arcs():
    straight = np.column_stack([np.full(20, 3.0), np.linspace(-1, 1, 20)])
    with pytest.raises(ValueError, match="collinear"):
        F.fit_circle(straight)
    wall = straight + [[0.02 * np.random.default_rng(k).standard_normal(), 0.0] for k in range(20)]
    fit = F.fit_circle(wall)                          # a rough wall: a circle of metres
    assert fit.radius > 1.0 and not F.is_pole(fit, wall)
    inside = arc((0.0, 0.0), 0.3, -0.5, 0.5, 10) + [3.0, 0.0]   # bulges away from the sensor
    assert not F.is_pole(F.fit_circle(inside, sigma_r=0.01), inside)
    outside = arc((3.3, 0.0), 0.3, np.pi - 1.2, np.pi + 1.2, 10)
    assert F.is_pole(F.fit_circle(outside, sigma_r=0.01), outside)


def test_extraction_finds_each_visible_pole_once_and_no_wall():
    world = F.make_pole_world(n_poles=25, seed=2)
    sc = LaserScanner()
    rng = np.random.default_rng(8)
    pose = np.array([10.0, 10.0, 0.4])
    found, errs = 0, []
    for _ in range(10):
        feats = F.extract_features(F.simulate_scan(pose, world, sc, rng), sigma_r=sc.sigma_r)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        world_pts = pose[:2] + feats.z[:, :1] * np.column_stack([np.cos(pose[2] + feats.z[:, 1]),
                                                                  np.sin(pose[2] + feats.z[:, 1])])
        d = np.linalg.norm(world_pts[:, None, :] - world.centres[None], axis=2)
        nearest = d.argmin(axis=1)
        assert np.all(d.min(axis=1) < 0.5)           # every feature is near a real pole
        assert len(set(nearest.tolist())) == len(nearest)   # none found twice
        for k, fit in zip(nearest, feats.fits):
            truth = np.array([[c, s], [-s, c]]) @ (world.centres[k] - pose[:2])
            w = np.linalg.solve(np.linalg.cholesky(fit.cov[:2, :2]), fit.centre - truth)
            assert w @ w < 23.0                      # chi2_2 at 1 - 1e-5: no wall, no ghost
            errs.append(w)
        found += len(feats.fits)
    assert found >= 30
    # The whitened centre errors w = L^-1 (c - truth) have a chi-square(2) d^2 = w.w if the
    # first-order covariance is honest. Its bulk is (median 1.386); short arcs of far or
    # small poles give heavier tails than the Gaussian (the module docstring says so), so
    # the share beyond the 95 % point is allowed up to 10 %, not 5 %.
    d2 = np.array([w @ w for w in errs])
    assert np.median(d2) == pytest.approx(1.386, rel=0.2)
    assert np.mean(d2 > 5.991) < 0.10


def test_extraction_skips_only_segments_no_pole_fit_would_pass():
    # extract_features does not fit segments too wide to be a pole; fitting every segment and
    # testing it with is_pole must give the same features.
    world = F.make_pole_world(n_poles=20, seed=5)
    sc = LaserScanner()
    rng = np.random.default_rng(12)
    skipped = 0
    for _ in range(25):
        pose = np.array([rng.uniform(2, 18), rng.uniform(2, 18), rng.uniform(-np.pi, np.pi)])
        scan = F.simulate_scan(pose, world, sc, rng)
        pts = scan.points()
        expected = []
        for idx in F.segment_scan(scan, jump=0.2, min_points=6):
            try:
                fit = F.fit_pole(pts[idx], sigma_r=sc.sigma_r)
            except ValueError:
                continue
            if F.is_pole(fit, pts[idx]):
                expected.append(fit)
            if np.ptp(pts[idx], axis=0).max() > 2.5:
                skipped += 1
        got = F.extract_features(scan, sigma_r=sc.sigma_r)
        assert len(got.fits) == len(expected)
        for a, b in zip(got.fits, expected):
            np.testing.assert_array_equal(a.centre, b.centre)
            np.testing.assert_array_equal(a.cov, b.cov)
        z = np.array([F.fit_measurement(f)[0] for f in expected]).reshape(-1, 2)
        np.testing.assert_array_equal(got.z, z)
    assert skipped >= 5                   # walls were there to be skipped
    with pytest.raises(ValueError, match="radius_range"):
        F.extract_features(Scan(np.linspace(-1, 1, 5), np.full(5, np.nan)), radius_range=(0.5, 0.1))


def test_empty_scan_gives_no_features():
    feats = F.extract_features(Scan(np.linspace(-1, 1, 5), np.full(5, np.nan)))
    assert feats.z.shape == (0, 2) and feats.R.shape == (0, 2, 2) and feats.fits == []


def test_make_pole_world_is_seeded_and_respects_the_gap():
    a, b = F.make_pole_world(seed=3), F.make_pole_world(seed=3)
    np.testing.assert_array_equal(a.centres, b.centres)
    d = np.linalg.norm(a.centres[:, None] - a.centres[None], axis=2) + np.eye(len(a.radii)) * 99
    assert np.all(d > a.radii[:, None] + a.radii[None] + 1.0)
    with pytest.raises(ValueError, match="cannot place"):
        F.make_pole_world(n_poles=500, size=5.0)
    with pytest.raises(TypeError, match="seed"):
        F.make_pole_world(seed=1.5)


def test_scanner_and_world_validation():
    world = F.make_pole_world(seed=1)
    with pytest.raises(TypeError, match="scanner"):
        F.simulate_scan([0, 0, 0], world, {"n_beams": 3}, np.random.default_rng(0))
    with pytest.raises(ValueError, match="dropout"):
        F.simulate_scan([0, 0, 0], world, LaserScanner(dropout=1.0), np.random.default_rng(0))
    with pytest.raises(TypeError, match="rng"):
        F.simulate_scan([0, 0, 0], world, LaserScanner(), 0)
    with pytest.raises(ValueError, match="world.radii"):
        F.true_ranges([0, 0, 0], PoleWorld(np.zeros((1, 2)), np.array([-1.0]), NO_WALLS), [0.0])
    assert isinstance(F.fit_circle(arc((0, 0), 1, 0, 2, 6)), CircleFit)


# ----------------------------------------------------------------------------- feature NEES

# The chapter's poles (radii 8 to 25 cm) at the ranges where the extractor still gets six
# points or more (1 to 7 m), seen by the chapter's scanner (sigma_r = 1 cm). Each cell draws
# N_HEADINGS sensor headings (the beams fall differently on the pole each time) and
# N_SCANS scans per heading.
NEES_RADII = (0.08, 0.15, 0.25)
NEES_RANGES = (1.0, 3.0, 5.0, 7.0)
N_HEADINGS, N_SCANS = 10, 40
CHI2_2_AT_99 = 9.210340371976184          # -2 ln(0.01): chi-square(2) at 0.99, closed form


def _fit_each(P, sigma_r) -> list:
    """fit_poles on a stack of segments, or fit_pole on each (None where it is refused)."""
    try:
        return F.fit_poles(P, sigma_r=sigma_r)
    except ValueError:
        out = []
        for p in P:
            try:
                out.append(F.fit_pole(p, sigma_r=sigma_r))
            except ValueError:
                out.append(None)
        return out


def _feature_nees(sigma_known: bool, seed: int, sigma_r: float = 0.01) -> tuple:
    """d^2 of every extracted centre against the truth, with the fit's own covariance.

    The route is independent of the covariance formula: the truth is the pole's centre, and
    only fits that extract_features would keep (six points or more, fit_pole succeeds,
    is_pole) are counted. Returns d^2 and each fit's degrees of freedom (kept beams - 3).
    The scans of one heading are fitted at once by fit_poles (a third of the time of
    fit_pole scan by scan), which agrees with fit_pole to its convergence tolerance
    (test_fit_poles_agrees_with_fit_pole_scan_by_scan; d^2 to 1e-7 relative here, the
    same fits kept); where one scan of the batch is refused, each is fitted alone.
    """
    rng = np.random.default_rng(seed)
    sc = LaserScanner(sigma_r=sigma_r, dropout=0.0)   # no dropouts: the same beams every scan
    d2, nu = [], []
    for radius in NEES_RADII:
        for d in NEES_RANGES:
            world = PoleWorld(np.array([[d, 0.0]]), np.array([radius]), NO_WALLS)
            for theta in rng.uniform(-0.3, 0.3, N_HEADINGS):
                truth = d * np.array([np.cos(theta), -np.sin(theta)])    # sensor frame
                scans = F.simulate_scans([0.0, 0.0, theta], world, sc, rng, N_SCANS)
                P = np.array([s.points()[~np.isnan(s.ranges)] for s in scans])
                if P.shape[1] < 6:
                    continue
                for p, fit in zip(P, _fit_each(P, sc.sigma_r if sigma_known else None)):
                    if fit is not None and F.is_pole(fit, p):
                        e = fit.centre - truth
                        d2.append(e @ np.linalg.solve(fit.cov[:2, :2], e))
                        nu.append(fit.n_points - 3)
    return np.array(d2), np.array(nu, dtype=float)


def _f_gate(nu, p=0.99):
    """The d^2 gate holding a share p of a Student-t-scaled feature with nu degrees of freedom.

    d^2 (nu - 2) / (2 nu) follows F(2, nu), whose CDF is 1 - (1 + 2x/nu)^(-nu/2) (closed
    form), so its p quantile is nu/2 ((1 - p)^(-2/nu) - 1).
    """
    return 2.0 * nu / 2.0 * ((1.0 - p) ** (-2.0 / nu) - 1.0) * (nu - 2.0) / nu


def _assert_nees_honest(d2, gate=CHI2_2_AT_99):
    """Mean d^2 within 2 +- 0.1 and 99 +- 0.5 % inside the 99 % gate (issue 24's bands)."""
    n = len(d2)
    # Monte Carlo standard errors: chi-square(2) has variance 4, so the mean of n draws has
    # standard error 2 / sqrt(n) (0.034 at n = 3,500); a share p has sqrt(p (1 - p) / n)
    # (0.17 % at p = 0.99). The bands are about 3 standard errors wide at that n.
    se_mean, se_share = 2.0 / np.sqrt(n), np.sqrt(0.99 * 0.01 / n)
    assert abs(np.mean(d2) - 2.0) < max(0.1, 3 * se_mean)
    assert abs(np.mean(d2 < gate) - 0.99) < max(0.005, 3 * se_share)


def test_the_nees_bands_accept_chi_square_and_reject_a_covariance_10_percent_small():
    # The check below must be able to pass (honest d^2 are chi-square(2)) and to fail.
    rng = np.random.default_rng(3)
    d2 = rng.chisquare(2, 3500)
    _assert_nees_honest(d2)
    with pytest.raises(AssertionError):
        _assert_nees_honest(1.1 * d2)                 # R 10 % too small: mean 2.2


def test_the_f_gate_holds_99_percent_of_student_t_scaled_d2():
    # Draws of an honest estimated-noise d^2 = 2 F(2, nu) (nu - 2) / nu, with numpy's F
    # sampler as the independent route: mean 2, 99 % inside the F gate, about 97 % inside
    # chi-square's at nu = 5; the chi-square gate must fail the bands, the F gate pass them.
    rng = np.random.default_rng(4)
    nu = rng.integers(3, 60, 20000).astype(float)
    d2 = 2.0 * rng.f(2.0, nu) * (nu - 2.0) / nu
    _assert_nees_honest(d2, _f_gate(nu))
    with pytest.raises(AssertionError):
        _assert_nees_honest(d2)
    five = 2.0 * rng.f(2.0, 5.0, 20000) * 3.0 / 5.0
    assert np.mean(five < CHI2_2_AT_99) == pytest.approx(0.97, abs=0.005)


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="issue 24 item 6 is open for a known sigma_r: the "
                   "range-space fit's centre error is skewed along the line of sight, so its "
                   "tails are heavier than any Gaussian covariance says (mean NEES 2.13 and "
                   "2.07, 97.4 and 97.3 % inside the 99 % gate over the chapter's poles at 1 "
                   "and 3 cm; see the skew test below)")
@pytest.mark.parametrize("sigma_r, at_least", [(0.01, 3000), (0.03, 1500)])
def test_feature_covariance_is_honest_over_the_chapters_poles_with_sigma_known(sigma_r, at_least):
    # At 3 cm fewer fits pass (1,642 of 3,073 at this seed): on small poles too few beams
    # stay within the grazing cut, or is_pole finds the centre too poorly determined.
    d2, _ = _feature_nees(True, seed=24, sigma_r=sigma_r)
    assert len(d2) > at_least
    _assert_nees_honest(d2)


def test_feature_covariance_is_honest_over_the_chapters_poles_with_sigma_estimated():
    # With the noise estimated from nu = kept beams - 3 residuals, an honest d^2 is
    # 2 F(2, nu) (nu - 2) / nu, not chi-square(2): its mean is 2 (fit_poles scales the
    # covariance by nu / (nu - 2)), but for the short arcs of far poles (nu of 3 to 10)
    # fewer than 99 % fall inside chi-square's 9.21 however honest the covariance is.
    # So the target is the mean and the share inside the F(2, nu) gate (see fit_poles).
    d2, nu = _feature_nees(False, seed=24)
    assert len(d2) > 3000
    _assert_nees_honest(d2, _f_gate(nu))


def test_the_known_noise_tails_come_from_the_skew_of_the_ml_centre_not_its_covariance():
    # The diagnosis in fit_poles's docstring, on a well-sampled pole (25 cm at 3 m, 17 beams
    # within MAX_INCIDENCE): the beams are chosen once from the noise-free geometry (the
    # outward normals), so no selection depends on the noise, and fit_poles is given only
    # those beams (a cut of 89.9 degrees keeps them all). Its covariance then has the right
    # second moments (the standard deviations match 10,000 scans to 3 %: the Monte Carlo's
    # own error is 0.7 %), yet fewer than 98.5 % of the d^2 fall inside chi-square's 99 %
    # gate (standard error 0.1 %), because the error along the line of sight is skewed
    # (sample skewness above 0.3, standard error 0.025), which a Gaussian cannot describe.
    # A linear estimate (first order in the noise) has no skew and 99 % inside: the test
    # fails on it, and would fail on a remedy that made the centre's error Gaussian.
    centre, radius = np.array([3.0, 0.15]), 0.25
    P0, incidence = _pole_beams(centre, radius, (0.0, 0.0))
    keep = incidence < F.MAX_INCIDENCE
    assert keep.sum() == 17
    beams = P0[keep] / np.hypot(*P0[keep].T)[:, None]
    ranges = np.hypot(*P0[keep].T) + 0.01 * np.random.default_rng(24).standard_normal((10000, 17))
    fits = F.fit_poles(ranges[..., None] * beams, sigma_r=0.01, max_incidence=np.deg2rad(89.9))
    assert {f.n_points for f in fits} == {17}
    e = np.array([f.centre for f in fits]) - centre
    cov = np.array([f.cov[:2, :2] for f in fits])
    np.testing.assert_allclose(np.std(e, axis=0), np.sqrt(np.diag(cov.mean(axis=0))), rtol=0.03)
    d2 = np.einsum("ki,kij,kj->k", e, np.linalg.inv(cov), e)
    assert np.mean(d2 < CHI2_2_AT_99) < 0.985
    los = e @ centre / np.hypot(*centre)
    skew = np.mean((los - los.mean()) ** 3) / np.std(los) ** 3
    assert skew > 0.3
