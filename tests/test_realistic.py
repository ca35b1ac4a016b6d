"""Tests of lmlib.realistic: each statistic the simulator promises, measured by Monte Carlo
with fixed seeds against the figures measured on real data (issue 23), within stated bands."""

import numpy as np
import pytest

import lmlib
from lmlib.realistic import (
    REALISTIC_CLUSTERS,
    TAIL_PROBABILITY,
    TAIL_SCALE,
    ar1,
    bad_states,
    make_realistic_world,
    robust_factor,
    tail_fraction,
)

MAD = 1.4826


@pytest.fixture(scope="module")
def worlds():
    return [make_realistic_world(seed, n_scans=3000) for seed in (11, 12, 13)]


def residuals(w):
    """z - h(pose, true landmark) of every landmark detection, from the public model."""
    out, ranges, pairs = [], [], []
    for k, (pose, z, ids) in enumerate(zip(w.poses, w.measurements, w.ids)):
        for zz, i in zip(z, ids):
            if i >= 0:
                r, b = lmlib.range_bearing(pose, w.landmarks[i])
                out.append([zz[0] - r, lmlib.wrap_angle(zz[1] - b)])
                ranges.append(zz[0])
                pairs.append((k, i))
    return np.array(out), np.array(ranges), pairs


def test_ar1_has_unit_variance_and_the_lag_one_correlation():
    a = ar1(np.random.default_rng(0), 0.95, 400, 2000)
    assert abs(a.var() - 1.0) < 0.03   # 800k values, correlated: about +-0.01
    lag1 = np.mean(a[1:] * a[:-1]) / np.mean(a * a)
    assert abs(lag1 - 0.95) < 0.005
    # stationary from the first step, not only after a transient
    assert abs(a[0].var() - 1.0) < 0.1 and abs(a[1].var() - 1.0) < 0.1


def test_bad_states_have_the_stationary_fraction_and_episode_length():
    s = bad_states(np.random.default_rng(1), 0.12, 25.0, 2000, 500)
    assert abs(s.mean() - 0.12) < 0.01
    # mean length of a bad episode: bad steps over entries into the bad state
    entries = np.sum(s[1:] & ~s[:-1])
    assert abs(s[1:].sum() / entries - 25.0) < 1.5


def test_tail_fraction_and_robust_factor_match_a_monte_carlo_mixture():
    rng = np.random.default_rng(2)
    n = 2_000_000
    e = rng.standard_normal(n) * np.where(rng.random(n) < TAIL_PROBABILITY, TAIL_SCALE, 1.0)
    robust = MAD * np.median(np.abs(e))
    assert robust == pytest.approx(robust_factor(), rel=3e-3)
    assert np.mean(np.abs(e) > 3 * robust) == pytest.approx(tail_fraction(), abs=1e-3)
    # the calibration target: about 5 % beyond 3 robust sigma (0.27 % if Gaussian)
    assert tail_fraction() == pytest.approx(0.05, abs=1e-4)
    assert tail_fraction(0.0) == pytest.approx(0.0027, abs=1e-4)


def test_range_noise_grows_from_8_cm_to_20_cm(worlds):
    e, r, _ = zip(*[residuals(w) for w in worlds])
    e, r = np.concatenate(e), np.concatenate(r)
    near, far = r < 2.0, r > 4.0
    assert near.sum() > 1000 and far.sum() > 1000
    assert MAD * np.median(np.abs(e[near, 0])) == pytest.approx(0.08, rel=0.15)
    assert MAD * np.median(np.abs(e[far, 0])) == pytest.approx(0.2, rel=0.15)
    assert MAD * np.median(np.abs(e[:, 1])) == pytest.approx(0.0088, rel=0.1)


def test_heavy_tails_about_5_percent_beyond_3_sigma(worlds):
    fractions = []
    for w in worlds:
        e, r, _ = residuals(w)
        s_r, s_b = w.noise.sigmas(r)
        u = e / np.column_stack([s_r, s_b])
        fractions.append(np.mean(np.abs(u) > 3 * MAD * np.median(np.abs(u), axis=0), axis=0))
    f = np.mean(fractions, axis=0)
    assert np.all((f > 0.03) & (f < 0.08)), f  # real data: 4 to 10 %; Gaussian: 0.27 %


def test_consecutive_errors_correlate_as_measured(worlds):
    a, b = [], []
    for w in worlds:
        e, _, pairs = residuals(w)
        index = {p: j for j, p in enumerate(pairs)}
        for j, (k, i) in enumerate(pairs):
            prev = index.get((k - 1, i))
            if prev is not None:
                a.append(e[prev])
                b.append(e[j])
    a, b = np.array(a), np.array(b)
    assert len(a) > 3000
    rho = [np.corrcoef(a[:, c], b[:, c])[0, 1] for c in range(2)]
    assert 0.88 < rho[0] < 0.98, rho   # target 0.95 in range
    assert 0.6 < rho[1] < 0.8, rho     # target 0.7 in bearing


def test_landmarks_stand_in_clusters_18_cm_apart():
    w = make_realistic_world(3, n_scans=10)
    d = np.hypot(*(w.landmarks[:, None] - w.landmarks[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    nn = d.min(axis=1)
    paired = sum(k for k in REALISTIC_CLUSTERS if k > 1)
    assert np.sum(np.isclose(nn, 0.18, atol=1e-9)) == paired
    assert np.all(nn[~np.isclose(nn, 0.18, atol=1e-9)] >= 1.5)
    assert len(w.landmarks) == sum(REALISTIC_CLUSTERS) == 15


def test_walkers_move_and_are_detected_as_clutter():
    w = make_realistic_world(4, n_scans=2000, n_walkers=3, walker_speed=0.6)
    step = np.hypot(*np.diff(w.walkers, axis=0).transpose(2, 0, 1))
    np.testing.assert_allclose(step, 0.6 * w.dt, rtol=1e-9)
    ids, walker = np.concatenate(w.ids), np.concatenate(w.walker_ids)
    assert np.all((ids == -1) == (walker >= 0))
    assert set(np.unique(walker[walker >= 0])) == {0, 1, 2}
    # a walker's detection is at the walker's position
    k = next(k for k, a in enumerate(w.walker_ids) if np.any(a >= 0))
    j = int(np.flatnonzero(w.walker_ids[k] >= 0)[0])
    r, b = lmlib.range_bearing(w.poses[k], w.walkers[k, w.walker_ids[k][j]])
    assert abs(w.measurements[k][j, 0] - r) < 1.5 and abs(w.measurements[k][j, 1] - b) < 0.1


def test_seeded_and_deterministic():
    a, b, c = (make_realistic_world(s, n_scans=300) for s in (5, 5, 6))
    assert all(np.array_equal(x, y) for x, y in zip(a.measurements, b.measurements))
    assert not np.array_equal(np.concatenate(a.measurements), np.concatenate(c.measurements))
    assert isinstance(a, lmlib.World) and a.fov == pytest.approx(np.radians(68))


def test_gaussian_white_constant_settings_give_the_lessons_noise():
    w = make_realistic_world(7, n_scans=3000, noise=np.diag([0.1**2, 0.01**2]), rho=(0.0, 0.0),
                             tail_probability=0.0, n_walkers=0)
    e, _, _ = residuals(w)
    assert np.std(e[:, 0]) == pytest.approx(0.1, rel=0.05)
    assert np.mean(np.abs(e[:, 0]) > 0.3) < 0.006


@pytest.mark.parametrize("kwargs, word", [
    ({"n_scans": 0}, "n_scans"), ({"rho": (1.0, 0.5)}, "rho"), ({"rho": 0.9}, "rho"),
    ({"clusters": ()}, "clusters"), ({"tail_scale": 0.5}, "tail_scale"), ({"seed": 1.5}, "seed"),
    ({"noise": np.ones((2, 2))}, "noise"), ({"fov": 7.0}, "fov"),
])
def test_bad_arguments_are_named(kwargs, word):
    with pytest.raises((ValueError, TypeError), match=word):
        make_realistic_world(**kwargs)
