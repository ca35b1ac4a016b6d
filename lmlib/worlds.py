"""Simulated worlds: true landmarks, a known path, and noisy range-bearing scans.

Two generators:

* :func:`simulate_lesson_world` rebuilds the lesson's own world (5 landmarks, a
  140-pose arc) and draws its noise in the same order and the same way as the
  lesson's lab, so that :func:`lmlib.map_landmarks` reproduces the lab's map.
* :func:`make_world` makes worlds of any size for tests, chapters and benchmarks:
  N landmarks at a chosen density, several path shapes, missed detections and
  clutter, all from one seed.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from ._validation import ArgumentTypeError, as_covariance
from .angles import wrap_angle

#: The lesson's sensor noise: 0.15 m in range, 2 degrees in bearing.
LESSON_R = np.diag([0.15**2, np.deg2rad(2.0) ** 2])
#: The lesson's sensor range, metres.
LESSON_MAX_RANGE = 8.0
#: The lesson's field of view (full width), radians: +/- 70 degrees.
LESSON_FOV = np.deg2rad(140.0)
#: The lesson's five true landmarks, metres.
LESSON_LANDMARKS = np.array([[5.0, 4.0], [12.0, 1.0], [10.0, 8.0], [2.0, 9.0], [15.0, 6.0]])

PATHS = ("arc", "lawnmower", "random_walk")


@dataclass(frozen=True, eq=False)  # holds arrays: compare by identity
class World:
    """A simulated mapping run.

    Attributes
    ----------
    poses : ndarray, shape (K, 3)
        The known path ``(x, y, theta)``.
    landmarks : ndarray, shape (N, 2)
        True landmark positions (unknown to the mapper).
    measurements : list of ndarray
        K arrays of shape (M_k, 2): the noisy ``(r, bearing)`` of each scan.
    ids : list of ndarray of int
        K arrays of shape (M_k,): the true landmark index of each measurement,
        -1 for clutter (a false alarm).
    R : ndarray, shape (2, 2)
        Measurement noise covariance used to draw the noise.
    max_range : float
        Sensor range, metres.
    fov : float
        Full field of view, radians.
    """

    poses: np.ndarray
    landmarks: np.ndarray
    measurements: list
    ids: list
    R: np.ndarray
    max_range: float
    fov: float

    @property
    def n_measurements(self) -> int:
        return int(sum(len(m) for m in self.measurements))

    def observable(self) -> np.ndarray:
        """Indices of the true landmarks seen at least once."""
        seen = np.concatenate([i for i in self.ids if len(i)] or [np.zeros(0, int)])
        return np.unique(seen[seen >= 0])


def lesson_arc(n_poses: int = 140, v: float = 0.15, w: float = 0.02, dt: float = 1.0):
    """The lesson's path: unicycle integration from the origin, heading 0.

    Each step moves ``v dt`` along the current heading, then turns by ``w dt``.
    Returns an array of shape (n_poses, 3); the start pose itself is not included.
    """
    poses = np.empty((n_poses, 3))
    x = y = th = 0.0
    for k in range(n_poses):
        x += v * np.cos(th) * dt
        y += v * np.sin(th) * dt
        th = float(wrap_angle(th + w * dt))
        poses[k] = x, y, th
    return poses


def simulate_lesson_world(seed: int = 4) -> World:
    """The lesson's world, with noise drawn exactly as the lesson's lab draws it.

    For each pose in order, and each true landmark in order, the landmark is
    observed if it is within 8 m and within +/- 70 degrees of the heading; its
    noise is one ``rng.multivariate_normal(0, R)`` draw from
    ``numpy.random.default_rng(seed)``.  Note that landmark (2, 9) is never in
    view on this path, so only 4 of the 5 landmarks can be mapped.
    """
    rng = np.random.default_rng(seed)
    poses = lesson_arc()
    measurements, ids = [], []
    for pose in poses:
        dx = LESSON_LANDMARKS[:, 0] - pose[0]
        dy = LESSON_LANDMARKS[:, 1] - pose[1]
        r = np.sqrt(dx * dx + dy * dy)
        bearing = wrap_angle(np.arctan2(dy, dx) - pose[2])
        scan, scan_ids = [], []
        for i in range(len(LESSON_LANDMARKS)):
            if r[i] > LESSON_MAX_RANGE or abs(bearing[i]) > LESSON_FOV / 2:
                continue
            z = np.array([r[i], bearing[i]]) + rng.multivariate_normal(np.zeros(2), LESSON_R)
            z[1] = wrap_angle(z[1])
            scan.append(z)
            scan_ids.append(i)
        measurements.append(np.array(scan).reshape(-1, 2))
        ids.append(np.array(scan_ids, dtype=np.int64))
    return World(poses, LESSON_LANDMARKS.copy(), measurements, ids, LESSON_R.copy(),
                 LESSON_MAX_RANGE, LESSON_FOV)


def _lawnmower(side: float, lane_spacing: float, step: float) -> np.ndarray:
    """Back-and-forth lanes across a square, a pose every ``step`` metres along the path."""
    lanes = np.arange(lane_spacing / 2, side, lane_spacing)
    pts = []
    for j, y in enumerate(lanes):
        xs = np.arange(0.0, side + 1e-9, step)
        if j % 2:
            xs = xs[::-1]
        pts.append(np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, np.pi if j % 2 else 0.0)]))
        if j + 1 < len(lanes):  # the turn: up to the next lane, facing +y
            ys = np.arange(y + step, lanes[j + 1], step)
            pts.append(np.column_stack([np.full_like(ys, xs[-1]), ys, np.full_like(ys, np.pi / 2)]))
    return np.vstack(pts)


def _arc(side: float, step: float) -> np.ndarray:
    """Most of a circle of radius 0.35 side around the square's centre, counter-clockwise."""
    radius = 0.35 * side
    n = max(int(1.75 * np.pi * radius / step), 2)
    t = np.arange(n) * step / radius
    return np.column_stack([side / 2 + radius * np.cos(t - np.pi / 2),
                            side / 2 + radius * np.sin(t - np.pi / 2), wrap_angle(t)])


def _random_walk(side: float, step: float, n_poses: int, rng) -> np.ndarray:
    """A heading random walk that turns back toward the centre when it nears the border."""
    poses = np.empty((n_poses, 3))
    x, y, th = side / 2, side / 2, rng.uniform(-np.pi, np.pi)
    for k in range(n_poses):
        if not (0.05 * side < x < 0.95 * side and 0.05 * side < y < 0.95 * side):
            th = np.arctan2(side / 2 - y, side / 2 - x)
        th = float(wrap_angle(th + rng.normal(0.0, 0.3)))
        x, y = x + step * np.cos(th), y + step * np.sin(th)
        poses[k] = x, y, th
    return poses


#: From this many landmarks on, ``make_world`` draws its scans with the vectorised
#: generator by default (smaller worlds keep the per-pose generator, and so stay
#: bit-identical to the worlds the book and the tests were written with).
VECTORISED_FROM = 20_000


def _real(value, name, *, low=None, high=None, low_open=False):
    """A real number in range: TypeError for a non-number (or a bool), ValueError outside it."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ArgumentTypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    ok = bool(np.isfinite(v))
    if low is not None:
        ok = ok and (v > low if low_open else v >= low)
    if high is not None:
        ok = ok and v <= high
    if not ok:
        want = (f"in {'(' if low_open else '['}{low:g}, {high:g}]" if high is not None
                else f"{'>' if low_open else '>='} {low:g}")
        raise ValueError(f"{name} must be a finite number {want}, got {value!r}")
    return v


def _integer(value, name, *, minimum=1):
    """An integer >= minimum: TypeError for a non-integer (or a bool), ValueError below."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        raise ArgumentTypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def make_world(n_landmarks: int = 200, density: float = 0.01, path: str = "lawnmower", *,
               seed: int = 0, R=None, max_range: float = LESSON_MAX_RANGE,
               fov: float = LESSON_FOV, detection_prob: float = 1.0,
               clutter_rate: float = 0.0, step: float = 1.0, lane_spacing: float | None = None,
               n_poses: int | None = None, vectorised: bool | None = None) -> World:
    """A random world: landmarks uniform in a square, a path through it, noisy scans.

    Parameters
    ----------
    n_landmarks : int >= 1
        Number of true landmarks.
    density : float > 0
        Landmarks per square metre; the square's side is ``sqrt(n_landmarks / density)``.
    path : {"arc", "lawnmower", "random_walk"}
        Shape of the known path. ``"lawnmower"`` covers the whole square.
    seed : int
        Seed of ``numpy.random.default_rng``: landmarks, path and noise all follow from it.
    R : array_like, shape (2, 2), optional
        Measurement noise covariance; default the lesson's.
    max_range, fov : float
        Sensor range (metres) and full field of view (radians).
    detection_prob : float in (0, 1]
        Probability that a landmark in view is detected in a scan.
    clutter_rate : float >= 0
        Mean number of false alarms per scan (Poisson), uniform in range and bearing
        over the field of view; their id is -1.
    step : float > 0
        Distance between consecutive poses, metres.
    lane_spacing : float, optional
        Distance between lawnmower lanes; default ``max_range``.
    n_poses : int, optional
        Length of a random walk; default enough to travel twice the square's perimeter.
    vectorised : bool, optional
        Draw all scans at once (seconds for 10^5 landmarks) instead of pose by pose
        (about 40 s).  The two draw their random numbers in a different order, so
        the same seed gives two different worlds of the same law.  Default: from
        :data:`VECTORISED_FROM` landmarks on, so that smaller worlds are the ones
        the book was written with.

    Raises
    ------
    TypeError
        When a number is given as something else (a string, a bool) or ``path`` is not a string.
    ValueError
        When a number is out of its range or ``path`` is unknown.
    """
    n = _integer(n_landmarks, "n_landmarks")
    rho = _real(density, "density", low=0.0, low_open=True)
    if not isinstance(path, str):
        raise ArgumentTypeError(f"path must be a string, one of {PATHS}, got {path!r}")
    if path not in PATHS:
        raise ValueError(f"path must be one of {PATHS}, got {path!r}")
    if isinstance(seed, bool) or not isinstance(seed, (numbers.Integral, np.integer)):
        raise ArgumentTypeError(f"seed must be an integer, got {type(seed).__name__} {seed!r}")
    R_ = LESSON_R.copy() if R is None else as_covariance(R, "R", 2)
    max_range = _real(max_range, "max_range", low=0.0, low_open=True)
    fov = _real(fov, "fov", low=0.0, low_open=True, high=2 * np.pi)
    detection_prob = _real(detection_prob, "detection_prob", low=0.0, low_open=True, high=1.0)
    clutter_rate = _real(clutter_rate, "clutter_rate", low=0.0)
    step = _real(step, "step", low=0.0, low_open=True)
    if lane_spacing is not None:
        lane_spacing = _real(lane_spacing, "lane_spacing", low=0.0, low_open=True)
    if n_poses is not None:
        n_poses = _integer(n_poses, "n_poses")
    if vectorised is None:
        vectorised = n >= VECTORISED_FROM
    elif not isinstance(vectorised, (bool, np.bool_)):
        raise ArgumentTypeError(f"vectorised must be True, False or None, got {vectorised!r}")

    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n / rho))
    landmarks = rng.uniform(0.0, side, size=(n, 2))
    if path == "lawnmower":
        spacing = max_range if lane_spacing is None else lane_spacing
        poses = _lawnmower(side, spacing, step)
    elif path == "arc":
        poses = _arc(side, step)
    else:
        k = int(8 * side / step) if n_poses is None else n_poses
        poses = _random_walk(side, step, k, rng)

    from scipy.spatial import cKDTree  # here, not at the top: it costs every kernel ~0.1 s

    tree = cKDTree(landmarks)
    chol = np.linalg.cholesky(R_)
    if vectorised:
        measurements, ids = _scans_vectorised(poses, landmarks, tree, chol, rng, max_range, fov,
                                              detection_prob, clutter_rate)
        return World(poses, landmarks, measurements, ids, R_, max_range, fov)
    measurements, ids = [], []
    for pose, near in zip(poses, tree.query_ball_point(poses[:, :2], max_range)):
        near = np.sort(np.asarray(near, dtype=np.int64))
        d = landmarks[near] - pose[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        bearing = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - pose[2]) if len(near) else np.zeros(0)
        keep = (np.abs(bearing) <= fov / 2) & (r > 0)
        if detection_prob < 1.0:
            keep &= rng.random(len(near)) < detection_prob
        z = np.column_stack([r[keep], bearing[keep]])
        z = z + rng.standard_normal(z.shape) @ chol.T
        scan_ids = near[keep]
        n_clutter = rng.poisson(clutter_rate) if clutter_rate > 0 else 0
        if n_clutter:
            fake = np.column_stack([rng.uniform(0.5, max_range, n_clutter),
                                    rng.uniform(-fov / 2, fov / 2, n_clutter)])
            z = np.vstack([z, fake])
            scan_ids = np.concatenate([scan_ids, np.full(n_clutter, -1, dtype=np.int64)])
            order = rng.permutation(len(z))  # false alarms arrive anywhere in the scan
            z, scan_ids = z[order], scan_ids[order]
        # Noise can push a range at or below 0 for a landmark almost at the sensor; a real
        # sensor reports no such return, so drop it.
        valid = z[:, 0] > 0
        z[:, 1] = wrap_angle(z[:, 1])
        measurements.append(z[valid].reshape(-1, 2))
        ids.append(scan_ids[valid].astype(np.int64))
    return World(poses, landmarks, measurements, ids, R_, max_range, fov)


def _scans_vectorised(poses, landmarks, tree, chol, rng, max_range, fov, detection_prob,
                      clutter_rate):
    """Every scan of :func:`make_world` at once: the same law, other random draws."""
    K = len(poses)
    near = tree.query_ball_point(poses[:, :2], max_range, return_sorted=True)
    lens = np.fromiter((len(x) for x in near), dtype=np.int64, count=K)
    lm = (np.concatenate([np.asarray(x, dtype=np.int64) for x in near]) if lens.sum()
          else np.zeros(0, dtype=np.int64))
    pose_of = np.repeat(np.arange(K), lens)
    d = landmarks[lm] - poses[pose_of, :2]
    r = np.hypot(d[:, 0], d[:, 1])
    bearing = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - poses[pose_of, 2]) if len(lm) else r
    keep = (np.abs(bearing) <= fov / 2) & (r > 0)
    if detection_prob < 1.0:
        keep &= rng.random(len(lm)) < detection_prob
    z = np.column_stack([r[keep], bearing[keep]])
    z = z + rng.standard_normal(z.shape) @ chol.T
    scan_ids, pose_of = lm[keep], pose_of[keep]
    if clutter_rate > 0:
        n_clutter = rng.poisson(clutter_rate, K)
        total = int(n_clutter.sum())
        fake = np.column_stack([rng.uniform(0.5, max_range, total),
                                rng.uniform(-fov / 2, fov / 2, total)])
        z = np.vstack([z, fake])
        scan_ids = np.concatenate([scan_ids, np.full(total, -1, dtype=np.int64)])
        pose_of = np.concatenate([pose_of, np.repeat(np.arange(K), n_clutter)])
        # within each scan, a random order: false alarms arrive anywhere in the scan
        order = np.lexsort((rng.random(len(z)), pose_of))
    else:
        order = np.argsort(pose_of, kind="stable")
    z, scan_ids, pose_of = z[order], scan_ids[order], pose_of[order]
    valid = z[:, 0] > 0  # as in the per-pose generator: no return at or below range 0
    z, scan_ids, pose_of = z[valid], scan_ids[valid], pose_of[valid]
    z[:, 1] = wrap_angle(z[:, 1])
    cuts = np.cumsum(np.bincount(pose_of, minlength=K))[:-1]
    return ([a.reshape(-1, 2) for a in np.split(z, cuts)],
            [a.astype(np.int64) for a in np.split(scan_ids, cuts)])
