r"""A simulator whose noise breaks the lesson's model the way a real camera does.

:func:`lmlib.make_world` draws white, Gaussian noise with one constant
:math:`\mathbf{R}`.  The detections of a real landmark-mapping data set (the UTIAS
MRCLAM data (Leung, Halpern, Barfoot and Liu,
IJRR 2011), barcoded landmarks seen by a monocular
camera, poses from a motion-capture system) differ in four measured ways, and
:func:`make_realistic_world` reproduces each, seeded and vectorised over the
landmark-and-sensor pairs:

1. **Correlated in time.**  The error of one landmark seen by one sensor is an
   AR(1) process in the scan index :math:`t` (scans :math:`\Delta t` = 0.24 s apart),
   one per component:

   .. math:: a_t = \rho\, a_{t-1} + \sqrt{1-\rho^2}\,w_t, \qquad w_t \sim \mathcal{N}(0, 1),

   stationary with unit variance, :math:`\rho_r = 0.95` in range and
   :math:`\rho_\varphi = 0.7` in bearing (lag-one correlation of consecutive
   residuals).  The process runs whether or not the landmark is detected.
2. **Heavy tails.**  Each pair is in a *bad* state (partial occlusion, blur) with
   stationary probability :math:`p` and then its error is scaled by :math:`c`; the
   state is a two-state Markov chain whose bad episodes last
   :math:`1/q` scans on average (:math:`q` the probability of leaving).  The
   marginal error is the Gaussian scale mixture
   :math:`(1-p)\,\mathcal{N}(0, \sigma_c^2) + p\,\mathcal{N}(0, c^2\sigma_c^2)`, and
   because the scale changes rarely the lag-one correlation stays close to
   :math:`\rho`.  With :data:`TAIL_SCALE` :math:`c = 4` and :data:`TAIL_PROBABILITY`
   :math:`p`, about 5 % of errors lie beyond three *robust* standard deviations
   (:math:`1.4826\times` the median absolute error), against 0.27 % for a Gaussian.
3. **Range-dependent.**  The robust standard deviations are a noise model
   (:mod:`lmlib.noise`) of the true range: by default :data:`REALISTIC_NOISE`,
   0.08 m up to 2 m rising linearly to 0.2 m from 4 m in range, 0.0088 rad in
   bearing.  The core :math:`\sigma_c` of the mixture is that robust value divided
   by :func:`robust_factor` (the robust standard deviation of the unit mixture),
   so the robust figure of the simulated errors is the stated one.
4. **Clustered landmarks and moving objects.**  Landmarks stand in clusters
   whose members are 0.18 m apart; walkers (people, other robots) move through
   the arena at walking pace and are detected like landmarks, with id -1
   (clutter, to :func:`lmlib.map_metrics`).

Every random draw comes from one ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from ._validation import ArgumentTypeError
from .angles import wrap_angle
from .noise import NoiseModel, TabulatedNoise, as_noise
from .worlds import World, _integer, _real

#: Robust standard deviations of the real camera: 0.08 m up to 2 m, 0.2 m from 4 m
#: (linear in between), 0.0088 rad in bearing at every range.
REALISTIC_NOISE = TabulatedNoise(np.array([2.0, 4.0]), np.array([0.08, 0.2]),
                                 np.array([0.0088, 0.0088]))
#: The camera's full field of view, radians (68 degrees).
REALISTIC_FOV = math.radians(68.0)
#: The camera's detection range, metres.
REALISTIC_MAX_RANGE = 6.0
#: Time between scans, seconds.
REALISTIC_DT = 0.24
#: Lag-one correlation of consecutive errors (range, bearing) at REALISTIC_DT.
REALISTIC_RHO = (0.95, 0.7)
#: Landmarks per cluster: six pairs 0.18 m apart and three lone landmarks (15).
REALISTIC_CLUSTERS = (2, 2, 2, 2, 2, 2, 1, 1, 1)
#: Scale of the error in a pair's bad state (c).
TAIL_SCALE = 4.0
#: Stationary probability of the bad state (p): with c = 4, 5.0 % of errors beyond
#: three robust standard deviations (solved with :func:`tail_fraction`).
TAIL_PROBABILITY = 0.1226
#: Mean length of a bad episode, scans (1/q).
TAIL_EPISODE = 25.0


def _phi(x):
    from scipy.special import ndtr  # the normal CDF

    return ndtr(x)


def robust_factor(p=TAIL_PROBABILITY, c=TAIL_SCALE) -> float:
    r"""The robust standard deviation :math:`1.4826\,\mathrm{MAD}` of the unit scale mixture.

    The median :math:`u` of :math:`|e|` for
    :math:`e \sim (1-p)\mathcal{N}(0, 1) + p\,\mathcal{N}(0, c^2)` solves
    :math:`(1-p)(2\Phi(u)-1) + p(2\Phi(u/c)-1) = 1/2`; the factor is :math:`1.4826\,u`
    (1 for p = 0).  Solved by bisection to 1e-13.
    """
    lo, hi = 0.0, 10.0
    for _ in range(60):
        u = 0.5 * (lo + hi)
        if (1 - p) * (2 * _phi(u) - 1) + p * (2 * _phi(u / c) - 1) < 0.5:
            lo = u
        else:
            hi = u
    return 1.4826 * 0.5 * (lo + hi)


def tail_fraction(p=TAIL_PROBABILITY, c=TAIL_SCALE, k=3.0) -> float:
    r"""Probability that a mixture error lies beyond k robust standard deviations.

    .. math:: P = 2(1-p)\,(1-\Phi(t)) + 2p\,(1 - \Phi(t/c)), \qquad t = k\,f(p, c),

    with :math:`f` the :func:`robust_factor`.  0.0027 for p = 0, k = 3.
    """
    t = k * robust_factor(p, c)
    return float(2 * (1 - p) * (1 - _phi(t)) + 2 * p * (1 - _phi(t / c)))


def ar1(rng, rho, n_steps, n_pairs) -> np.ndarray:
    r"""Unit-variance stationary AR(1) sequences, one column per pair.

    :math:`a_0 \sim \mathcal{N}(0, 1)`, :math:`a_t = \rho a_{t-1} + \sqrt{1-\rho^2} w_t`.

    Returns
    -------
    ndarray, shape (n_steps, n_pairs)
    """
    w = rng.standard_normal((n_steps, n_pairs))
    if n_steps == 0:
        return w
    from scipy.signal import lfilter

    # a_t - rho a_{t-1} = s w_t for t >= 1, started at the stationary a_0 = w_0
    s = math.sqrt(1.0 - rho * rho)
    a = np.empty_like(w)
    a[0] = w[0]
    if n_steps > 1:
        a[1:] = lfilter([s], [1.0, -rho], w[1:], axis=0, zi=(rho * w[0])[None, :])[0]
    return a


def bad_states(rng, p, episode, n_steps, n_pairs) -> np.ndarray:
    r"""A two-state Markov chain per pair: True in the bad state.

    Leaves the bad state with probability :math:`q = 1/\text{episode}` per step and
    enters it with :math:`pq/(1-p)`, so that its stationary probability is p; the
    first state is drawn from the stationary law.

    Returns
    -------
    ndarray of bool, shape (n_steps, n_pairs)
    """
    q = 1.0 / episode
    enter = p * q / (1.0 - p)
    u = rng.random((n_steps, n_pairs))
    out = np.empty((n_steps, n_pairs), bool)
    state = u[0] < p if n_steps else np.zeros(n_pairs, bool)
    for t in range(n_steps):  # a loop over time, vectorised over the pairs
        if t:
            state = np.where(state, u[t] >= q, u[t] < enter)
        out[t] = state
    return out


def cluster_landmarks(rng, clusters, spacing, arena, margin=1.0) -> np.ndarray:
    """Clusters of landmarks whose neighbours are ``spacing`` metres apart.

    A cluster of k landmarks is a regular k-gon (a pair, a triangle, ...) whose
    sides are ``spacing``, randomly rotated; a cluster of one is a lone landmark.
    Cluster centres are uniform in the arena, at least ``margin`` from its border
    and 2 m from each other (re-drawn until so).

    Parameters
    ----------
    clusters : sequence of int >= 1
        Number of landmarks in each cluster.

    Returns
    -------
    ndarray, shape (sum(clusters), 2)
    """
    w, h = arena
    centres = []
    for _ in range(100_000):
        if len(centres) == len(clusters):
            break
        c = rng.uniform([margin, margin], [w - margin, h - margin])
        if all(np.hypot(*(c - o)) >= 2.0 for o in centres):
            centres.append(c)
    else:
        raise ValueError(f"cannot place {len(clusters)} clusters 2 m apart in an arena of "
                         f"{w:g} m x {h:g} m")
    pts = []
    for c, k in zip(centres, clusters):
        # circumradius of a regular k-gon with side s: s / (2 sin(pi/k)); a pair: s / 2
        radius = spacing / (2 * math.sin(math.pi / k)) if k > 1 else 0.0
        ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(k) / k
        pts.append(c + radius * np.column_stack([np.cos(ang), np.sin(ang)]))
    return np.vstack(pts)


def random_path(rng, arena, n_steps, step, turn_sd=0.15, margin=0.7) -> np.ndarray:
    """A heading random walk that turns toward the arena's centre near the border.

    Returns
    -------
    ndarray, shape (n_steps, 3)
        Poses ``(x, y, theta)``.
    """
    w, h = arena
    out = np.empty((n_steps, 3))
    x, y, th = w / 2, h / 2, rng.uniform(-np.pi, np.pi)
    turns = rng.normal(0.0, turn_sd, n_steps)
    for k in range(n_steps):
        if not (margin < x < w - margin and margin < y < h - margin):
            th = math.atan2(h / 2 - y, w / 2 - x)
        th = float(wrap_angle(th + turns[k]))
        x, y = x + step * math.cos(th), y + step * math.sin(th)
        out[k] = x, y, th
    return out


@dataclass(frozen=True, eq=False)
class RealisticWorld(World):
    """A :class:`lmlib.World` from :func:`make_realistic_world`, with what made its noise.

    ``R`` (inherited) is the constant covariance of the pooled robust standard
    deviations (what a practitioner calibrating one constant R would find).

    Attributes
    ----------
    noise : NoiseModel
        The robust standard deviations the errors were drawn with.
    dt : float
        Time between scans, seconds.
    rho : tuple of float
        Lag-one correlations (range, bearing) of a pair's error.
    walkers : ndarray, shape (K, W, 2)
        Position of each walker at each scan, metres.
    walker_ids : list of ndarray of int
        Per scan, shape (M_k,): the walker each measurement came from, -1 otherwise.
    errors : list of ndarray
        Per scan, shape (M_k, 2): the error added to each measurement (range, bearing).
    """

    noise: NoiseModel = None
    dt: float = REALISTIC_DT
    rho: tuple = REALISTIC_RHO
    walkers: np.ndarray = None
    walker_ids: list = None
    errors: list = None


def make_realistic_world(seed: int = 0, *, n_scans: int = 2500,
                         clusters: tuple = REALISTIC_CLUSTERS, spacing: float = 0.18,
                         arena: tuple = (15.0, 8.0), speed: float = 0.25,
                         dt: float = REALISTIC_DT, noise=REALISTIC_NOISE,
                         rho: tuple = REALISTIC_RHO, tail_probability: float = TAIL_PROBABILITY,
                         tail_scale: float = TAIL_SCALE, tail_episode: float = TAIL_EPISODE,
                         n_walkers: int = 2, walker_speed: float = 0.5,
                         detection_prob: float = 0.9, max_range: float = REALISTIC_MAX_RANGE,
                         fov: float = REALISTIC_FOV) -> RealisticWorld:
    r"""A mapping run whose noise has the real camera's four departures from the lesson's.

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng``; everything follows from it.
    n_scans : int >= 1
        Number of poses (scans), ``dt`` seconds apart.
    clusters : sequence of int >= 1
        Landmarks in each cluster (default :data:`REALISTIC_CLUSTERS`: 15 landmarks,
        six pairs and three lone ones).
    spacing : float > 0
        Distance between neighbours in a cluster, metres.
    arena : (float, float)
        Width and height of the arena, metres.
    speed : float > 0
        Robot speed, m/s.
    dt : float > 0
        Time between scans, seconds.
    noise : NoiseModel or array_like (2, 2)
        Robust standard deviations of the errors as functions of the true range
        (a constant matrix gives constant ones).
    rho : (float, float) in [0, 1)
        Lag-one correlations of range and bearing errors between consecutive scans.
    tail_probability : float in [0, 1)
        Stationary probability of a pair's bad state (0: Gaussian errors).
    tail_scale : float >= 1
        Error scale in the bad state.
    tail_episode : float >= 1
        Mean length of a bad episode, scans.
    n_walkers : int >= 0
        Moving objects detected as clutter.
    walker_speed : float >= 0
        Their speed, m/s.
    detection_prob : float in (0, 1]
        Probability that a landmark or walker in view is detected in a scan.
    max_range, fov : float > 0
        Sensor range (metres) and full field of view (radians).

    Returns
    -------
    RealisticWorld
        ``ids`` are true landmark indices, -1 for walkers.
    """
    if isinstance(seed, bool) or not isinstance(seed, (numbers.Integral, np.integer)):
        raise ArgumentTypeError(f"seed must be an integer, got {type(seed).__name__} {seed!r}")
    K = _integer(n_scans, "n_scans")
    if not isinstance(clusters, (tuple, list)) or len(clusters) == 0:
        raise ArgumentTypeError(f"clusters must be a non-empty sequence of cluster sizes, "
                                f"got {clusters!r}")
    clusters = tuple(_integer(k, f"clusters[{i}]") for i, k in enumerate(clusters))
    spacing = _real(spacing, "spacing", low=0.0, low_open=True)
    if not (isinstance(arena, (tuple, list)) and len(arena) == 2):
        raise ArgumentTypeError(f"arena must be a (width, height) pair, got {arena!r}")
    arena = (_real(arena[0], "arena[0]", low=2.0), _real(arena[1], "arena[1]", low=2.0))
    speed = _real(speed, "speed", low=0.0, low_open=True)
    dt = _real(dt, "dt", low=0.0, low_open=True)
    model = as_noise(noise, "noise")
    if not (isinstance(rho, (tuple, list)) and len(rho) == 2):
        raise ArgumentTypeError(f"rho must be a (range, bearing) pair, got {rho!r}")
    rho = tuple(_real(r, f"rho[{i}]", low=0.0) for i, r in enumerate(rho))
    if max(rho) >= 1.0:
        raise ValueError(f"rho must lie in [0, 1), got {rho!r}")
    p = _real(tail_probability, "tail_probability", low=0.0, high=0.999)
    c = _real(tail_scale, "tail_scale", low=1.0)
    episode = _real(tail_episode, "tail_episode", low=1.0)
    n_walkers = _integer(n_walkers, "n_walkers", minimum=0)
    walker_speed = _real(walker_speed, "walker_speed", low=0.0)
    detection_prob = _real(detection_prob, "detection_prob", low=0.0, low_open=True, high=1.0)
    max_range = _real(max_range, "max_range", low=0.0, low_open=True)
    fov = _real(fov, "fov", low=0.0, low_open=True, high=2 * np.pi)

    rng = np.random.default_rng(seed)
    landmarks = cluster_landmarks(rng, clusters, spacing, arena)
    poses = random_path(rng, arena, K, speed * dt)
    walkers = np.stack([random_path(rng, arena, K, walker_speed * dt, turn_sd=0.3)[:, :2]
                        for _ in range(n_walkers)], axis=1) if n_walkers else np.zeros((K, 0, 2))
    L, W = len(landmarks), n_walkers
    P = L + W  # landmark-and-sensor pairs (walkers too: their detections are errors too)

    # True range and bearing of every pair at every scan: shape (K, P).
    targets = np.concatenate([np.broadcast_to(landmarks, (K, L, 2)), walkers], axis=1)
    d = targets - poses[:, None, :2]
    r_true = np.hypot(d[..., 0], d[..., 1])
    b_true = wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - poses[:, None, 2])
    seen = (r_true <= max_range) & (np.abs(b_true) <= fov / 2) & (r_true > 0.1)
    seen &= rng.random((K, P)) < detection_prob

    # The error: core sigma x (c in the bad state) x unit AR(1), per component.
    unit = np.stack([ar1(rng, rho[0], K, P), ar1(rng, rho[1], K, P)], axis=-1)
    scale = np.where(bad_states(rng, p, episode, K, P), c, 1.0) if p > 0 else np.ones((K, P))
    f = robust_factor(p, c) if p > 0 else 1.0
    if isinstance(model, NoiseModel):
        s_r, s_b = model.sigmas(r_true)
    else:
        s_r = np.full((K, P), math.sqrt(model[0, 0]))
        s_b = np.full((K, P), math.sqrt(model[1, 1]))
    err = unit * (scale / f)[..., None] * np.stack([s_r, s_b], axis=-1)
    z = np.stack([r_true + err[..., 0], b_true + err[..., 1]], axis=-1)
    seen &= z[..., 0] > 0  # no return at or below range 0

    source = np.broadcast_to(np.arange(P), (K, P))
    kk, jj = np.nonzero(seen)  # row-major: scan by scan, pairs in order
    z_all, e_all, src = z[kk, jj], err[kk, jj], source[kk, jj]
    z_all[:, 1] = wrap_angle(z_all[:, 1])
    cuts = np.cumsum(np.bincount(kk, minlength=K))[:-1]
    measurements = [a.reshape(-1, 2) for a in np.split(z_all, cuts)]
    errors = [a.reshape(-1, 2) for a in np.split(e_all, cuts)]
    srcs = np.split(src, cuts)
    ids = [np.where(s < L, s, -1).astype(np.int64) for s in srcs]
    walker_ids = [np.where(s >= L, s - L, -1).astype(np.int64) for s in srcs]

    # The constant R a practitioner would calibrate: 1.4826 x the median absolute error
    # of the landmarks' detections, pooled over all ranges.
    e_lm = e_all[src < L]
    if len(e_lm):
        R = np.diag(np.square(1.4826 * np.median(np.abs(e_lm), axis=0)))
    else:
        R = np.diag([s_r.mean() ** 2, s_b.mean() ** 2])
    return RealisticWorld(poses, landmarks, measurements, ids, R, max_range, fov,
                          noise=model, dt=dt, rho=rho, walkers=walkers,
                          walker_ids=walker_ids, errors=errors)
