r"""A landmark mapper for dense worlds: the lesson's mapper plus map management.

The lesson's mapper (:func:`lmlib.map_landmarks`) takes each measurement on its
own, sends it to the nearest landmark in :math:`d^2` if that passes the gate,
and otherwise starts a landmark with covariance :math:`\sigma_0^2\mathbf{I}`.
As the world gets dense this goes wrong in a few distinct ways, and each has
its own remedy here, switched on independently through :class:`MapperOptions`
so that its effect can be measured alone:

``association="assignment"`` -- exclusive association within a scan.
    One landmark produces at most one return per scan, so the measurements of
    a scan are assigned jointly: minimise
    :math:`\sum_{(j,i)\,\text{paired}} d^2_{ji} + \gamma\,\#\{\text{unpaired}\}`
    over one-to-one pairings with every paired :math:`d^2_{ji} \le \gamma`
    (:math:`\gamma` the gate), an optimal assignment problem
    :cite:`kuhn1955hungarian` solved by ``scipy.optimize.linear_sum_assignment``.
    An unpaired measurement starts a landmark, exactly as a measurement that
    misses the gate does in the lesson's mapper.

``association="jcbb"`` -- joint compatibility branch and bound :cite:`neira2001jcbb`.
    Searches for the largest set of one-to-one pairings whose *joint*
    innovation passes :math:`\chi^2_{2k}` (k pairings), ties broken by the
    smaller joint :math:`d^2`.  With known poses the landmarks are independent
    and so are the measurements, so the joint innovation covariance is block
    diagonal and the joint :math:`d^2` is the sum of the individual ones; in
    SLAM the pose error correlates them and the joint test sees more.

``jacobian_init=True`` -- a new landmark gets
    :math:`\boldsymbol{\Sigma}_{\text{init}} = \mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top`
    (:func:`lmlib.init_landmark`) instead of :math:`\sigma_0^2\mathbf{I}`.

``tentative=True`` -- a new landmark is *tentative* until it has been seen
    ``confirm_hits`` (M) times within its first ``confirm_chances`` (N)
    chances; one that uses up its N chances unconfirmed is pruned, and so is
    one still unconfirmed when the run ends.  A *chance* is a scan in which the
    landmark was re-observed, or in which its predicted measurement lies inside
    the sensor's range and field of view by a margin of three standard
    deviations of the predicted range and bearing (so that a landmark at the
    edge of the view is not charged with misses it never had).  Confirmed
    landmarks are never pruned: a missed detection costs them nothing.
    When a return could go to a confirmed or to a tentative landmark, the
    confirmed one has precedence (the association runs on confirmed landmarks
    first, then on tentative ones with the returns left over).
    This is what removes clutter (false alarms), which is almost never seen twice
    in the same place.

``merge=True`` -- after each scan, every landmark the scan touched is tested
    against its neighbours: if :math:`(\boldsymbol{\mu}_a-\boldsymbol{\mu}_b)^\top
    (\boldsymbol{\Sigma}_a+\boldsymbol{\Sigma}_b)^{-1}(\boldsymbol{\mu}_a-\boldsymbol{\mu}_b)
    \le` ``merge_gate`` the two are fused (:func:`lmlib.fuse_gaussians`).  Two
    landmarks that took two different measurements of one scan are two
    objects (a sensor returns one echo per object) and are never merged.  The
    fusion assumes the two estimates independent, true here because each
    absorbed different measurements from exactly known poses.  With
    ``tentative``, at least one of the two must be confirmed.

With the default options the mapper is the lesson's algorithm and gives the
same map as :func:`lmlib.map_landmarks`.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, fields

import numpy as np
from scipy import stats
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from ._validation import as_covariance
from .association import innovations
from .ekf import _update
from .spatial_index import _gate_radius

# The lesson's gate and initial standard deviation, restated rather than imported so
# that lmlib.mapper can import this module at load time (tests check the values agree
# with lmlib.mapper.LESSON_GATE and LESSON_SIGMA0).
_LESSON_GATE = 9.21
_LESSON_SIGMA0 = 1.5
_LESSON_MAX_RANGE = 8.0
_LESSON_FOV = float(np.deg2rad(140.0))

ASSOCIATIONS = ("nearest", "assignment", "jcbb")

# Landmark states.
_DEAD, _TENTATIVE, _CONFIRMED = -1, 0, 1

# Cost standing for "this pairing is forbidden" in the assignment problem; finite,
# because linear_sum_assignment rejects a matrix with no feasible full assignment.
_FORBIDDEN = 1e12


def _check_number(value, name, *, positive=True, integer=False):
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if integer and not isinstance(value, (numbers.Integral, np.integer)):
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not np.isfinite(value) or (positive and value <= 0):
        kind = "an integer >= 1" if integer else "a finite number > 0"
        raise ValueError(f"{name} must be {kind}, got {value!r}")


@dataclass(frozen=True)
class MapperOptions:
    """Configuration of :func:`map_landmarks_robust`; the defaults are the lesson's mapper.

    Attributes
    ----------
    gate : float > 0
        Threshold on the innovation's d^2 (default the lesson's 9.21).
    sigma0 : float > 0
        Standard deviation (metres) of a new landmark's constant covariance,
        used unless ``jacobian_init``.
    association : {"nearest", "assignment", "jcbb"}
        ``"nearest"``: each measurement in turn to its nearest landmark (the lesson's);
        ``"assignment"``: optimal one-to-one assignment within each scan;
        ``"jcbb"``: joint compatibility branch and bound within each scan.
    jcbb_confidence : float in (0, 1)
        Confidence of the joint chi-square test of ``"jcbb"``.
    jacobian_init : bool
        New landmarks get ``G_z R G_z^T`` instead of ``sigma0^2 I``.
    tentative : bool
        New landmarks must be confirmed by ``confirm_hits`` sightings within
        ``confirm_chances`` chances, or they are pruned.
    confirm_hits, confirm_chances : int >= 1
        M and N of the M-of-N confirmation (``confirm_hits <= confirm_chances``).
    merge : bool
        Fuse landmarks whose difference passes ``merge_gate``.
    merge_gate : float > 0
        Threshold on the d^2 of the difference of two estimates.  The default,
        chi-square(2) at 0.999 (13.82), is looser than the association gate:
        the test is repeated every scan a pair is in view, and a duplicate is
        usually born from a measurement in the tail of the noise, so its early
        estimate is off by more than its covariance says; co-observation, not
        the gate, is what keeps two close true landmarks apart.
    max_range, fov : float > 0
        The sensor's range (metres) and full field of view (radians), used to
        count a tentative landmark's chances.
    """

    gate: float = _LESSON_GATE
    sigma0: float = _LESSON_SIGMA0
    association: str = "nearest"
    jcbb_confidence: float = 0.99
    jacobian_init: bool = False
    tentative: bool = False
    confirm_hits: int = 3
    confirm_chances: int = 5
    merge: bool = False
    merge_gate: float = float(stats.chi2.ppf(0.999, 2))
    max_range: float = _LESSON_MAX_RANGE
    fov: float = _LESSON_FOV

    def __post_init__(self):
        for name in ("gate", "sigma0", "merge_gate", "max_range", "fov"):
            _check_number(getattr(self, name), f"options.{name}")
        if self.fov > 2 * np.pi:
            raise ValueError(f"options.fov is a full field of view in radians and must be "
                             f"<= 2 pi, got {self.fov!r}")
        for name in ("confirm_hits", "confirm_chances"):
            _check_number(getattr(self, name), f"options.{name}", integer=True)
        if self.confirm_hits > self.confirm_chances:
            raise ValueError(f"options.confirm_hits (M = {self.confirm_hits}) must not exceed "
                             f"options.confirm_chances (N = {self.confirm_chances})")
        if self.association not in ASSOCIATIONS:
            raise ValueError(f"options.association must be one of {ASSOCIATIONS}, "
                             f"got {self.association!r}")
        c = self.jcbb_confidence
        if isinstance(c, bool) or not isinstance(c, (numbers.Real, np.floating)) or not 0 < c < 1:
            raise ValueError(f"options.jcbb_confidence must lie strictly between 0 and 1, "
                             f"got {c!r}")
        for name in ("jacobian_init", "tentative", "merge"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"options.{name} must be True or False, "
                                 f"got {getattr(self, name)!r}")

    def describe(self) -> str:
        """The switches that differ from the lesson's mapper, e.g. ``"assignment+merge"``."""
        parts = [] if self.association == "nearest" else [self.association]
        parts += [f.name for f in fields(self) if f.name in ("jacobian_init", "tentative", "merge")
                  and getattr(self, f.name)]
        return "+".join(parts) or "lesson"


#: Every remedy switched on: exclusive assignment, Jacobian initialisation,
#: M-of-N confirmation with pruning, and merging.
ROBUST = MapperOptions(association="assignment", jacobian_init=True, tentative=True, merge=True)


class _State:
    """The map while it is being built: parallel arrays grown by doubling."""

    def __init__(self, capacity=256):
        self.n = 0
        self.means = np.empty((capacity, 2))
        self.covs = np.empty((capacity, 2, 2))
        self.counts = np.zeros(capacity, np.int64)
        self.hits = np.zeros(capacity, np.int64)
        self.chances = np.zeros(capacity, np.int64)
        self.status = np.full(capacity, _DEAD, np.int64)
        self.parent = np.arange(capacity)  # union-find: where a merged landmark went
        self.distinct: list[set] = []      # landmarks proven to be other objects

    def add(self, mu, Sigma, status) -> int:
        if self.n == len(self.means):
            grow = len(self.means)
            self.means = np.concatenate([self.means, np.empty((grow, 2))])
            self.covs = np.concatenate([self.covs, np.empty((grow, 2, 2))])
            for name in ("counts", "hits", "chances"):
                setattr(self, name, np.concatenate([getattr(self, name), np.zeros(grow, np.int64)]))
            self.status = np.concatenate([self.status, np.full(grow, _DEAD, np.int64)])
            self.parent = np.concatenate([self.parent, np.arange(grow, 2 * grow)])
        i = self.n
        self.means[i], self.covs[i] = mu, Sigma
        self.counts[i] = self.hits[i] = self.chances[i] = 1
        self.status[i] = status
        self.distinct.append(set())
        self.n += 1
        return i

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return int(i)

    def alive(self) -> np.ndarray:
        return np.flatnonzero(self.status[: self.n] != _DEAD)


def _initial_covariance(pose, z, R, options):
    if not options.jacobian_init:
        return options.sigma0**2 * np.eye(2)
    # G_z of the inverse model g(x, z) (lmlib.jacobians.inverse_jacobians, inlined
    # because the inputs are already checked); Sigma = G_z R G_z^T.
    c, s = np.cos(pose[2] + z[1]), np.sin(pose[2] + z[1])
    G_z = np.array([[c, -z[0] * s], [s, z[0] * c]])
    Sigma = G_z @ R @ G_z.T
    return 0.5 * (Sigma + Sigma.T)


def _inverse(pose, z):
    heading = pose[2] + z[1]
    return np.array([pose[0] + z[0] * np.cos(heading), pose[1] + z[0] * np.sin(heading)])


def _absorb(state, i, pose, z, R, opt, new_status, updated, created) -> int:
    """EKF-update landmark ``i`` with ``z``, or start a new landmark from ``z`` when ``i < 0``.

    Records the index in ``updated`` or ``created`` and returns it.
    """
    if i >= 0:
        state.means[i], state.covs[i], _, _ = _update(state.means[i], state.covs[i], pose, z, R)
        state.counts[i] += 1
        updated.append(i)
        return i
    i = state.add(_inverse(pose, z), _initial_covariance(pose, z, R, opt), new_status)
    created.append(i)
    return i


def _search_radius(state, alive, R, gate, max_r):
    """Radius around a measured point that holds every landmark that can pass the gate.

    To first order, d^2 is the Mahalanobis distance between the measured point
    g(x, z) and the landmark's mean under Sigma + G_z R G_z^T, so no landmark
    beyond sqrt(gate * (lambda_max(Sigma) + lambda_max(G_z R G_z^T))) can pass.
    Doubling that, plus a metre, covers the nonlinearity of h by a wide margin;
    tests compare the result with the lesson's search over the whole map.
    """
    lam_sigma = float(np.max(np.trace(state.covs[alive], axis1=1, axis2=2)))
    lam_meas = max(R[0, 0], max_r * max_r * R[1, 1]) + abs(R[0, 1]) * max_r
    return 2.0 * np.sqrt(gate * (lam_sigma + lam_meas)) + 1.0


def _assign(d2, gate):
    """Optimal one-to-one pairing of measurements (rows) with landmarks (columns).

    Cost of pairing j with i: d2[j, i] if it passes the gate, forbidden
    otherwise; cost of leaving j unpaired: the gate.  Returns, per row, the
    paired column or -1.
    """
    m, c = d2.shape
    cost = np.full((m, c + m), _FORBIDDEN)
    cost[:, :c] = np.where(d2 <= gate, d2, _FORBIDDEN)
    cost[np.arange(m), c + np.arange(m)] = gate
    rows, cols = linear_sum_assignment(cost)
    out = np.full(m, -1, np.int64)
    real = cols < c
    out[rows[real]] = cols[real]
    return out


def _jcbb(d2, gate, confidence, max_nodes=20000):
    """Joint compatibility branch and bound on a scan's d^2 table.

    Maximises the number of one-to-one pairings whose joint d^2 (here the sum
    of the individual ones: the joint innovation covariance is block diagonal
    with known poses) passes chi-square(2k) at ``confidence``; ties go to the
    smaller joint d^2.  Every pairing must also pass the individual ``gate``.
    The search stops after ``max_nodes`` nodes and returns the best found so far
    (a scan of the worlds used here needs far fewer).
    """
    m, c = d2.shape
    options = [np.flatnonzero(d2[j] <= gate)[np.argsort(d2[j][d2[j] <= gate], kind="stable")]
               for j in range(m)]
    limits = stats.chi2.ppf(confidence, 2 * np.arange(m + 1).clip(min=1))
    # How many of rows j.. could still be paired: the bound of the search.
    can_pair = np.cumsum([len(o) > 0 for o in options][::-1])[::-1].tolist() + [0]
    best = {"pairs": 0, "d2": 0.0, "h": [-1] * m}
    used = set()
    h = [-1] * m
    nodes = 0

    def search(j, pairs, total):
        nonlocal nodes
        nodes += 1
        if nodes > max_nodes:
            return
        if j == m:
            compatible = pairs == 0 or total <= limits[pairs]
            if compatible and (pairs > best["pairs"]
                               or (pairs == best["pairs"] and total < best["d2"])):
                best.update(pairs=pairs, d2=total, h=list(h))
            return
        if pairs + can_pair[j] < best["pairs"]:
            return
        for i in options[j]:
            if i in used:
                continue
            t = total + d2[j, i]
            # d^2 only grows as pairings are added, so a branch is dead once it exceeds
            # the loosest limit it could still reach (most pairings); this keeps the
            # search exact for the test on the final set of pairings.
            if t > limits[pairs + 1 + can_pair[j + 1]]:
                continue
            used.add(i)
            h[j] = int(i)
            search(j + 1, pairs + 1, t)
            used.discard(i)
            h[j] = -1
        # leave j unpaired, only if that can still beat or equal the best
        if pairs + can_pair[j + 1] >= best["pairs"]:
            search(j + 1, pairs, total)

    search(0, 0, 0.0)
    return np.array(best["h"], dtype=np.int64)


def _two_stage(d2, confirmed, gate, solve):
    """Assign returns to confirmed landmarks first, then the rest to tentative ones.

    Confirmed landmarks take precedence, as confirmed tracks do in tracking: a
    tentative landmark born from a false alarm next to a real landmark would
    otherwise compete for that landmark's returns, and, its covariance being
    the wider, often win them.
    """
    pick = np.full(d2.shape[0], -1, np.int64)
    conf_cols = np.flatnonzero(confirmed)
    tent_cols = np.flatnonzero(~confirmed)
    if len(conf_cols):
        p = solve(d2[:, conf_cols], gate)
        pick[p >= 0] = conf_cols[p[p >= 0]]
    rest = np.flatnonzero(pick < 0)
    if len(rest) and len(tent_cols):
        p = solve(d2[np.ix_(rest, tent_cols)], gate)
        pick[rest[p >= 0]] = tent_cols[p[p >= 0]]
    return pick


def _predicted_in_view(pose, means, covs, R, max_range, fov):
    """Whether each landmark's predicted measurement lies inside the view by 3 sigma."""
    dummy = np.array([1.0, 0.0])
    _, S, _ = innovations(pose, dummy, means, covs, R)
    d = means - pose[:2]
    r = np.hypot(d[:, 0], d[:, 1])
    b = np.arctan2(d[:, 1], d[:, 0]) - pose[2]
    b = (b + np.pi) % (2 * np.pi) - np.pi
    sr, sb = np.sqrt(S[:, 0, 0]), np.sqrt(S[:, 1, 1])
    return (r + 3 * sr <= max_range) & (np.abs(b) + 3 * sb <= fov / 2) & (r > 3 * sr)


def _merge_touched(state, touched, local, gate):
    """Fuse touched landmarks with statistically indistinguishable neighbours in ``local``."""
    from .fusion import fuse_gaussians

    for a in touched:
        if state.status[a] == _DEAD:
            continue
        while True:
            # Two tentative landmarks are never merged: a merge adds their sightings,
            # and false alarms that fall near each other would confirm one another.
            need_confirmed = state.status[a] != _CONFIRMED
            others = np.array([b for b in local if b != a and state.status[b] != _DEAD
                               and not (need_confirmed and state.status[b] != _CONFIRMED)
                               and b not in state.distinct[a]], dtype=np.int64)
            if len(others) == 0:
                break
            D = state.means[a] - state.means[others]
            P = state.covs[a] + state.covs[others]
            det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] * P[:, 1, 0]
            d2 = (P[:, 1, 1] * D[:, 0] ** 2 - 2 * P[:, 0, 1] * D[:, 0] * D[:, 1]
                  + P[:, 0, 0] * D[:, 1] ** 2) / det
            k = int(np.argmin(d2))
            if d2[k] > gate:
                break
            b = int(others[k])
            # the older landmark survives, so indices of established landmarks stay put
            keep, drop = (a, b) if a < b else (b, a)
            mu, Sigma = fuse_gaussians(state.means[keep], state.covs[keep],
                                       state.means[drop], state.covs[drop])
            state.means[keep], state.covs[keep] = mu, Sigma
            state.counts[keep] += state.counts[drop]
            state.hits[keep] += state.hits[drop]
            state.chances[keep] = max(state.chances[keep], state.chances[drop])
            state.status[keep] = max(state.status[keep], state.status[drop])
            state.status[drop] = _DEAD
            state.parent[drop] = keep
            state.distinct[keep] |= state.distinct[drop]
            for x in state.distinct[drop]:
                state.distinct[x].add(keep)
            if drop == a:
                a = keep


def map_landmarks_robust(poses, measurements, R, options=None):
    r"""Build a landmark map from known poses and scans, with optional map management.

    Parameters
    ----------
    poses : array_like, shape (K, 3)
        Known robot poses ``(x, y, theta)`` (metres, metres, radians), one per scan.
    measurements : list of array_like
        ``K`` arrays of shape (M_k, 2): the ``(r, bearing)`` of each scan.
    R : array_like, shape (2, 2)
        Measurement noise covariance.
    options : MapperOptions, optional
        Which remedies to use; ``None`` means ``MapperOptions()``, the lesson's
        algorithm (same map as :func:`lmlib.map_landmarks`).  :data:`ROBUST`
        switches all of them on.

    Returns
    -------
    LandmarkMap
        The landmarks kept at the end (with ``tentative``, confirmed ones only).
        ``associations[k][j]`` is the index of the landmark measurement j of
        scan k ended up in (after merges), or -1 if that landmark was pruned.
    """
    from .mapper import LandmarkMap, check_scans

    if options is None:
        options = MapperOptions()
    if not isinstance(options, MapperOptions):
        raise ValueError(f"options must be a MapperOptions, got {type(options).__name__}")
    P, scans = check_scans(poses, measurements)
    R_ = as_covariance(R, "R", 2)
    opt = options
    state = _State()
    raw = []  # per scan: internal index of the landmark each measurement went to
    new_status = _TENTATIVE if opt.tentative else _CONFIRMED
    M, N = opt.confirm_hits, opt.confirm_chances

    for pose, scan in zip(P, scans):
        alive = state.alive()
        # Landmarks near the pose: every one that can pass the gate with a measurement
        # of this scan, and (with tentative) every one this scan could have seen.
        reach = float(scan[:, 0].max()) if len(scan) else 0.0
        if opt.tentative:
            reach = max(reach, opt.max_range)
        if len(alive) and reach > 0:
            radius = _search_radius(state, alive, R_, opt.gate, reach)
            # The proven gate radius of lmlib.spatial_index: a landmark that can pass the
            # gate with measurement j lies within r_j + rho(r_j) of the pose, so taking the
            # larger of the two distances keeps the search exact, not just first-order safe.
            lam = float(np.max(np.trace(state.covs[alive], axis1=1, axis2=2)))  # >= lambda_max
            proven = max((zr + _gate_radius(zr, lam, opt.gate, R_[0, 0], R_[1, 1])
                          for zr in scan[:, 0]), default=0.0)
            tree = cKDTree(state.means[alive])
            near = tree.query_ball_point(pose[:2], max(reach + radius, proven))
            cand = np.sort(alive[np.asarray(near, dtype=np.int64)])
        else:
            cand = np.zeros(0, np.int64)
        chosen = np.empty(len(scan), np.int64)
        updated = []
        created = []

        if opt.association == "nearest":
            # The lesson's order: each measurement sees the map as the previous one left it,
            # including landmarks started earlier in the same scan.
            for j, z in enumerate(scan):
                best, best_d2 = -1, np.inf
                if len(cand):
                    _, _, d2 = innovations(pose, z, state.means[cand], state.covs[cand], R_)
                    if opt.tentative:
                        # confirmed landmarks first: a tentative one gets the return only
                        # if no confirmed landmark passes the gate
                        conf = (state.status[cand] == _CONFIRMED) & (d2 <= opt.gate)
                        if conf.any():
                            d2 = np.where(conf, d2, np.inf)
                    b = int(np.argmin(d2))
                    best, best_d2 = int(cand[b]), float(d2[b])
                passed = best >= 0 and best_d2 <= opt.gate
                chosen[j] = _absorb(state, best if passed else -1, pose, z, R_, opt, new_status,
                                    updated, created)
                if not passed:
                    cand = np.append(cand, chosen[j])
        else:
            if len(cand) and len(scan):
                d2 = np.stack([innovations(pose, z, state.means[cand], state.covs[cand], R_)[2]
                               for z in scan])
                solve = _assign if opt.association == "assignment" else (
                    lambda t, g: _jcbb(t, g, opt.jcbb_confidence))
                if opt.tentative:
                    pick = _two_stage(d2, state.status[cand] == _CONFIRMED, opt.gate, solve)
                else:
                    pick = solve(d2, opt.gate)
            else:
                pick = np.full(len(scan), -1, np.int64)
            for j, z in enumerate(scan):
                target = int(cand[pick[j]]) if pick[j] >= 0 else -1
                chosen[j] = _absorb(state, target, pose, z, R_, opt, new_status, updated, created)
        raw.append(chosen)

        # Landmarks that each took a different measurement of this scan are different
        # objects; remember it so that merging never fuses them.
        if opt.merge:
            seen = sorted(set(updated) | set(created))
            if len(seen) > 1:
                pts = state.means[seen]
                # Only pairs close enough for the merge test to pass need recording:
                # d^2 >= |D|^2 / (tr Sigma_a + tr Sigma_b), doubled for later drift.
                spread = float(np.max(np.trace(state.covs[seen], axis1=1, axis2=2)))
                close = cKDTree(pts).query_pairs(2.0 * np.sqrt(2.0 * opt.merge_gate * spread))
                for a, b in close:
                    state.distinct[seen[a]].add(seen[b])
                    state.distinct[seen[b]].add(seen[a])

        if opt.tentative:
            old = cand[(state.status[cand] == _TENTATIVE)]
            old = old[~np.isin(old, created)]
            if len(old):
                hit = np.isin(old, updated)
                view = _predicted_in_view(pose, state.means[old], state.covs[old], R_,
                                          opt.max_range, opt.fov)
                state.chances[old] += (hit | view).astype(np.int64)
                state.hits[old] += hit.astype(np.int64)

        if opt.merge:
            touched = sorted(set(updated) | set(created))
            local = np.unique(np.concatenate([cand, np.asarray(created, np.int64)]))
            _merge_touched(state, touched, local.tolist(), opt.merge_gate)

        if opt.tentative:
            idx = np.arange(state.n)
            tent = idx[state.status[: state.n] == _TENTATIVE]
            confirmed = tent[state.hits[tent] >= M]
            state.status[confirmed] = _CONFIRMED
            expired = tent[(state.hits[tent] < M) & (state.chances[tent] >= N)]
            state.status[expired] = _DEAD

    # Unconfirmed at the end of the run: not enough evidence to keep.
    if opt.tentative:
        state.status[: state.n][state.status[: state.n] == _TENTATIVE] = _DEAD
    keep = np.flatnonzero(state.status[: state.n] == _CONFIRMED)
    new_index = np.full(state.n, -1, np.int64)
    new_index[keep] = np.arange(len(keep))
    root = np.array([state.find(i) for i in range(state.n)], dtype=np.int64)
    final = new_index[root] if state.n else root
    associations = [final[c] if len(c) else np.zeros(0, np.int64) for c in raw]
    return LandmarkMap(state.means[keep].copy(), state.covs[keep].copy(),
                       state.counts[keep].copy(), associations)

